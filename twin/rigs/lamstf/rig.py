"""LAMSTF's rig: ``LamstfRig``, its settings (the design's two faces, omega/zeta and P/R),
the kernel's inputs, the operating point and the linear models for analysis.

The map of the rig (frame, axes, signs, sensors, modes) is ``twin.rigs.lamstf``'s docstring; the
tick kernel is ``kernel``, the magnetic model and the design ``model``, the catalog ``catalog``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import replace

import numpy as np

from twin.analysis import continuous_closed_loop, sampled_closed_loop, sampled_poles
from twin.catalog import SettingSpec
from twin.commands import Settings
from twin.errors import ConflictError
from twin.external import EXTERNAL_MODE, ExternalSpec
from twin.rig import ControllerModel, FaultScenario, OperatingPoint, Rig, as_built
from twin.rigs.lamstf.catalog import (
    CONTACT_M,
    GAIN_UNITS,
    INFO,
    OMEGA_RANGE_RAD_S,
    P_DEFAULT_LIMIT_A,
    SENSOR_RANGE_M,
    SUPPORT_Z_M,
    ZETA_RANGE,
)
from twin.rigs.lamstf.kernel import (
    COIL_AT_LIMIT,
    COIL_OK,
    COIL_OPEN,
    K_ANY_COIL,
    K_COIL,
    K_DELAY,
    K_DT,
    K_EXTERNAL,
    K_IMAX,
    K_MODE,
    K_NOISE,
    K_SENSORS_FAILED,
    MODE_DIGITAL,
    MODE_EXTERNAL,
    N_AXES,
    N_COILS,
    N_SCALARS,
    N_SENSORS,
    R_A,
    R_B,
    R_C,
    R_D,
    R_SETPOINT,
    S_HELD_I,
    S_HELD_S,
    S_LAST_MODE,
    S_LEAD,
    S_PLANT,
    R,
    S,
    _advance,
    pose_from_readings,
    sensor_jacobian,
    sensor_readings,
)
from twin.rigs.lamstf.model import (
    AXES,
    COMPONENTS,
    N_PLANT,
    PLANT_STATE,
    LamstfParams,
    X,
    b_tilde,
    bias_currents,
    coil_matrix,
    design_gains,
    designed_omega_zeta,
    lead_controller,
    plant_constants,
    plant_jacobian,
    plant_rhs,
)

NO_COMMAND = np.zeros(N_COILS)
"""The external command passed outside mode external (unused there)."""
AGREEMENT_RTOL = 1e-6
"""P/R and omega/zeta given together must agree to this relative tolerance."""


class LamstfRig(Rig):
    """LAMSTF's cylinder, sensors and decoupled controller: modes digital, analog, off, external."""

    info = INFO
    state_names = S.names
    plant_state_names = PLANT_STATE
    input_names = tuple(f"i{k}" for k in range(1, 6))
    external = ExternalSpec(
        sensors=tuple(f"measured/s{k}" for k in range(1, 6)),
        actuators=tuple(
            SettingSpec(f"current/coil{k}", "A", -P_DEFAULT_LIMIT_A, P_DEFAULT_LIMIT_A, 0.0,
                        f"coil {k}'s amplifier demand, Table A3's sign (then within +-params.current_limit_a, 0.43 ms after the sample)")
            for k in range(1, 6)
        ),
        fallback_mode="digital",
        description="the five shadow-sensor readings (m, as digital reads them: noise, the lost ones held) in, the five coil currents (A) out",
        # Open-loop unstable (Table 1: poles at +-58.8 rad/s): digital's last output held for 20 ms
        # let the pitch drift 4.6 mrad before digital caught it; for 50 ms the element was lost.
        timeout_s=0.02,
    )
    equilibrium_tolerance = 1e-7

    def __init__(self, params: LamstfParams | None = None) -> None:
        self.params = params or LamstfParams()
        """The rig as designed (the paper's): B-tilde, the bias currents and the gains derive from it."""
        self._bias = bias_currents(self.params)
        self._to_currents = np.linalg.inv(b_tilde(self.params))

    def plant(self, settings: Settings) -> LamstfParams:
        """The plant as built: ``params`` with the calibrated params of ``settings`` (active)."""
        par = settings.active_params
        return as_built(self.params, {"mass_kg": par["mass_kg"], "magnetization_a_m": par["magnetization_a_m"],
                                      "table_scales": tuple(par[f"table_scale_{name}"] for name in COMPONENTS)})

    # ------------------------------------------------------------------------------ settings
    def complete_settings(self, settings: Settings, changed: frozenset[str], check: bool = True) -> Settings:
        """Per axis, the gains that were not set follow the ones that were: P and R from omega and
        zeta (eqs. 30-34), or omega and zeta from P and R (eqs. 28-29). Both pairs set for one axis
        must agree; P and R must give omega and zeta inside their ranges."""
        if settings.mode == "off":
            return settings
        key = self.info.mode(settings.mode).settings_key
        gains = dict(settings.gains[key])
        for k, axis in enumerate(AXES):
            names = {n: f"{n}_{axis}" for n in ("omega", "zeta", "p", "r")}
            design_set = any(f"gains.{names[n]}" in changed for n in ("omega", "zeta"))
            gains_set = any(f"gains.{names[n]}" in changed for n in ("p", "r"))
            p_design, r_design = (float(v[k]) for v in design_gains(self.params, gains[names["omega"]], gains[names["zeta"]]))
            if gains_set and design_set:
                for n, designed in (("p", p_design), ("r", r_design)):
                    given = gains[names[n]]
                    if check and not math.isclose(given, designed, rel_tol=AGREEMENT_RTOL):
                        unit = GAIN_UNITS[names[n]].unit
                        raise ConflictError(
                            f"gains.{names[n]}",
                            f"{given:.6g} {unit} disagrees with omega_{axis} = {gains[names['omega']]:g} rad/s, "
                            f"zeta_{axis} = {gains[names['zeta']]:g}, which give {designed:.6g} {unit} (eqs. 30-34); "
                            "set either pair, or both in agreement",
                        )
            elif gains_set:
                omega, zeta = (float(v[k]) for v in designed_omega_zeta(self.params, np.full(5, gains[names["p"]]), np.full(5, gains[names["r"]])))
                problem = self._design_range_problem(axis, omega, zeta)
                if problem:
                    if check:
                        raise ConflictError(f"gains.{names[problem[0]]}", f"{gains[names[problem[0]]]:.6g} {GAIN_UNITS[names[problem[0]]].unit} {problem[1]}")
                    continue
                gains[names["omega"]], gains[names["zeta"]] = omega, zeta
            else:
                gains[names["p"]], gains[names["r"]] = p_design, r_design
        table = {**settings.gains, **{m.name: gains for m in self.info.modes if m.settings_key == key}}
        return replace(settings, gains=table)

    def _design_range_problem(self, axis: str, omega: float, zeta: float) -> tuple[str, str] | None:
        """(which gain to blame, why) when P and R give no design inside the ranges; None if fine."""
        (lo_w, hi_w), (lo_z, hi_z) = OMEGA_RANGE_RAD_S, ZETA_RANGE
        if not math.isfinite(omega) or not lo_w <= omega <= hi_w:
            found = "no oscillatory design (P does not overcome the bias stiffness)" if not math.isfinite(omega) else f"omega = {omega:.4g} rad/s"
            return "p", f"gives {found}; omega_{axis} must be in [{lo_w:g}, {hi_w:g}] rad/s (eqs. 28-29)"
        if not lo_z <= zeta <= hi_z:
            return "r", f"gives zeta = {zeta:.4g}; zeta_{axis} must be in [{lo_z:g}, {hi_z:g}] (eqs. 28-29)"
        return None

    def _gains(self, settings: Settings) -> tuple[np.ndarray, np.ndarray, float]:
        """(P, R per axis, roll-off rad/s) of the shared design."""
        g = settings.gains[self.info.mode("analog").settings_key]
        return np.array([g[f"p_{a}"] for a in AXES]), np.array([g[f"r_{a}"] for a in AXES]), float(g["roll_off"])

    def _setpoint(self, settings: Settings) -> np.ndarray:
        sp = settings.setpoints["analog"]
        return np.array([sp[a] for a in AXES])

    def prepare(self, settings: Settings) -> tuple[np.ndarray, np.ndarray]:
        """(scalars, controller table) for the kernel, once per settings."""
        par = settings.active_params
        mode = float(self.info.mode_names.index(settings.mode))
        dt = self.info.dt_s
        scalars = np.zeros(N_SCALARS)
        scalars[K_MODE], scalars[K_DT], scalars[K_DELAY] = mode, dt, par["computational_delay_s"]
        scalars[K_NOISE], scalars[K_IMAX] = par["sensor_noise_std_m"] * par["sensor_noise"], par["current_limit_a"]
        inject = settings.injected  # an open coil carries no current even if its amplifier is also stuck
        scalars[K_SENSORS_FAILED] = sum(1 << (k - 1) for k in range(1, 6) if inject(f"sensor_{k}_dropout") or inject(f"sensor_{k}_saturated"))
        for k in range(1, 6):
            scalars[K_COIL + k - 1] = COIL_OPEN if inject(f"coil_{k}_open") else COIL_AT_LIMIT if inject(f"coil_{k}_stuck_at_limit") else COIL_OK
        scalars[K_ANY_COIL] = float(np.any(scalars[K_COIL:K_COIL + N_COILS] != COIL_OK))
        scalars[K_EXTERNAL] = settings.mode == "external"
        position, rate, roll_off = self._gains(settings)
        table = np.zeros((len(R), N_AXES))
        table[R_SETPOINT] = self._setpoint(settings)
        # eq. (35) per axis: x' = -wr x + e, out = wr (P - R wr) x + R wr e; digital: its ZOH.
        table[R_C] = roll_off * (position - rate * roll_off)
        table[R_D] = rate * roll_off
        if mode in (MODE_DIGITAL, MODE_EXTERNAL):
            table[R_A] = math.exp(-roll_off * dt)
            table[R_B] = (1.0 - table[R_A]) / roll_off
        else:
            table[R_A] = -roll_off
            table[R_B] = 1.0
        return scalars, table

    # ------------------------------------------------------------------------------- running
    def _lead_at_rest(self, settings: Settings, pose: np.ndarray) -> np.ndarray:
        """Lead states at rest for a constant pose (bumpless start): x = e / omega_r (the DC
        state of eq. 35, and of its ZOH discretization)."""
        _, _, roll_off = self._gains(settings)
        return (pose - self._setpoint(settings)) / roll_off

    def _full_state(self, x: np.ndarray, settings: Settings, currents: np.ndarray) -> np.ndarray:
        state = np.zeros(len(S))
        state[S_PLANT:S_PLANT + N_PLANT] = x
        state[S_LEAD:S_LEAD + N_AXES] = self._lead_at_rest(settings, x[:N_AXES])
        state[S_HELD_I:S_HELD_I + N_COILS] = currents
        readings = np.empty(N_SENSORS)
        sensor_readings(x[:N_AXES], readings)
        state[S_HELD_S:S_HELD_S + N_SENSORS] = readings
        state[S_LAST_MODE] = self.info.mode_names.index(settings.mode)
        return state

    def initial_state(self, settings: Settings) -> np.ndarray:
        """At rest on the support, the amplifiers at zero, the controller at rest on that reading."""
        x = np.zeros(N_PLANT)
        x[X.z] = SUPPORT_Z_M
        return self._full_state(x, settings, np.zeros(5))

    def on_mode_change(self, state: np.ndarray, settings: Settings) -> tuple[np.ndarray, Settings]:
        """The plant carries on; the controller starts at rest on the last readings (bumpless).
        Between digital and external the lead networks carry on too (external runs them as a
        shadow): nothing changes but who drives the coils."""
        lockstep = (self.info.mode_names.index("digital"), self.info.mode_names.index("external"))
        if settings.mode in ("digital", "external") and state[S_LAST_MODE] in lockstep:
            return state, settings
        state = state.copy()
        pose = np.empty(N_AXES)
        pose_from_readings(state[S_HELD_S:S_HELD_S + N_SENSORS], pose)
        state[S_LEAD:S_LEAD + N_AXES] = self._lead_at_rest(settings, pose)
        return state, settings

    def advance(self, state, settings, disturbance, n_ticks, rng, ideal=False, command=None):
        scalars, table = self.prepared(settings)
        noise, out = self.tick_buffers(n_ticks, 5, rng, ideal)
        if ideal:
            scalars = scalars.copy()
            scalars[K_NOISE] = 0.0
        new_state = state.copy()
        coils, constants = _plant_arrays(self.plant(settings))
        _advance(new_state, n_ticks, scalars, table, self._to_currents, self._bias, coils, constants,
                 np.asarray(disturbance, dtype=float), noise, out, NO_COMMAND if command is None else np.asarray(command, dtype=float))
        return new_state, out

    def fault_scenarios(self) -> dict[str, FaultScenario]:
        quiet = {"params.sensor_noise": False}

        def pulse(name: str, value: float, duration_s: float = 0.1) -> tuple[dict, ...]:
            return ({"t": 0.5, "disturbance": {name: value, "duration_s": duration_s}},)

        return {
            # 2 mN m of pitch: 65 mrad static, 1.3 mm at the vertical sensors' 20 mm arm
            "sensor_1_lost": FaultScenario(quiet, pulse("torque/theta_y", 2e-3), 1.0),
            "sensor_2_lost": FaultScenario(quiet, pulse("torque/theta_y", -2e-3), 1.0),
            "sensor_3_lost": FaultScenario(quiet, pulse("torque/theta_z", 2e-3), 1.0),
            "sensor_4_lost": FaultScenario(quiet, pulse("torque/theta_z", -2e-3), 1.0),
            "sensor_5_lost": FaultScenario(quiet, pulse("force/x", 0.5), 1.0),  # 4 mm static
            "element_lost": FaultScenario(quiet, pulse("force/y", 0.5, 0.3), 1.5),
        }

    # ------------------------------------------------------------------------------ analysis
    def analysis_indices(self, settings: Settings) -> tuple[list[int], list[int]]:
        plant = list(range(S_PLANT, S_PLANT + N_PLANT))
        full = plant + list(range(S_LEAD, S_LEAD + N_AXES))
        if settings.mode in ("digital", "external") and settings.active_params["computational_delay_s"] > 0.0:
            full += list(range(S_HELD_I, S_HELD_I + N_COILS))  # the output held over the delay
        return plant, full

    def operating_point(self, settings: Settings) -> OperatingPoint:
        """The levitated equilibrium the PD holds: with a setpoint off the suspension point the
        bias gradients pull the element a little off it (no integral action)."""
        if settings.mode == "off":
            raise ConflictError("operating_point", "mode off: the amplifiers are off and the element rests on its support; analyse digital or analog")
        if settings.mode == EXTERNAL_MODE:
            raise self.external.no_operating_point()
        position, _, _ = self._gains(settings)
        setpoint = self._setpoint(settings)

        to_currents = -self._to_currents * position  # d(currents)/d(pose): the lead's DC gain is P

        def currents(q: np.ndarray) -> np.ndarray:
            return self._bias + to_currents @ (q - setpoint)

        q, plant = setpoint.copy(), self.plant(settings)
        for _ in range(20):  # Newton on the accelerations, with the plant's exact Jacobian
            x = np.concatenate([q, np.zeros(5)])
            residual = plant_rhs(plant, x, currents(q))[5:]
            if np.max(np.abs(residual)) < 1e-12:
                break
            a, b = plant_jacobian(plant, x, currents(q))
            q = q - np.linalg.solve(a[5:, :5] + b[5:] @ to_currents, residual)
        return OperatingPoint(np.concatenate([q, np.zeros(5)]), currents(q))

    def operating_limits(self, point: OperatingPoint, settings: Settings) -> list[str]:
        problems = []
        limit = settings.active_params["current_limit_a"]
        for k, current in enumerate(point.inputs, start=1):
            if abs(current) > limit:
                problems.append(f"amplifier range: coil {k} needs {current:.3f} A, beyond +-{limit:g} A")
        readings = np.empty(N_SENSORS)
        sensor_readings(point.state[:N_AXES], readings)
        for k, reading in enumerate(readings, start=1):
            if abs(reading) > SENSOR_RANGE_M:
                problems.append(f"sensor range: shadow sensor {k} would read {reading * 1e3:.3f} mm, beyond +-1 mm")
        if point.state[X.z] <= SUPPORT_Z_M + CONTACT_M:
            problems.append("support: the element would rest on it")
        return problems

    def steady_state(self, point: OperatingPoint, settings: Settings) -> np.ndarray:
        return self._full_state(point.state, settings, point.inputs)

    def plant_rhs(self, x, u, settings):
        return plant_rhs(self.plant(settings), x, u)

    def plant_jacobian(self, x, u, settings):
        return plant_jacobian(self.plant(settings), x, u)

    def controller_model(self, settings: Settings, point: OperatingPoint) -> ControllerModel:
        """The lead networks of eq. (35) as one linear system, from the five shadow-sensor
        readings (what the controller reads, and mode external hands out: ``measured`` is their
        geometry about ``point``) through the exact inverse of that geometry to the pose, to the
        coil currents. The loop is the pose-in one of ``lead_controller``: G^-1 G = I."""
        position, rate, roll_off = self._gains(settings)
        pose_in = lead_controller(self.params, position, rate, roll_off)
        geometry = sensor_jacobian(point.state[:N_AXES])
        to_pose = np.linalg.inv(geometry)
        measured = np.hstack([geometry, np.zeros((N_SENSORS, N_PLANT - N_AXES))])
        return replace(pose_in, b=pose_in.b @ to_pose, d=pose_in.d @ to_pose, measured=measured)

    def sampled_controller(self, settings: Settings, point: OperatingPoint) -> ControllerModel:
        """digital: the ZOH discretization at 1 kHz with the computational delay; analog: the
        continuous model (the twin integrates it with the plant: its tick is the loop's matrix
        exponential)."""
        model = self.controller_model(settings, point)
        if settings.mode == "analog":
            return model
        return model.discretized(self.info.dt_s, settings.active_params["computational_delay_s"])

    def analysis_extras(self, settings: Settings) -> dict:
        """The design per axis (omega, zeta, P, R), and the closed loop as Table 4 lists it
        (natural frequency, damping) for the continuous loop with the lead networks and for the
        digital implementation with its delay, whichever mode is analysed."""
        if settings.mode in ("off", "external"):
            return {}
        g = settings.gains["analog"]
        design = {a: {n: g[f"{n}_{a}"] for n in ("omega", "zeta", "p", "r")} for a in AXES}
        point = self.operating_point(settings)
        a, b = self.plant_jacobian(point.state, point.inputs, settings)
        analog = self.controller_model(settings, point)
        digital = analog.discretized(self.info.dt_s, settings.active_params["computational_delay_s"])
        continuous = np.linalg.eigvals(continuous_closed_loop(a, b, analog))
        sampled = sampled_poles(sampled_closed_loop(a, b, digital), self.info.dt_s)
        return {
            "design": design,
            "roll_off_rad_s": g["roll_off"],
            "analog_frequency_damping": frequency_damping(continuous),
            "digital_frequency_damping": frequency_damping(sampled),
        }




@functools.lru_cache(maxsize=16)
def _plant_arrays(plant: LamstfParams) -> tuple[np.ndarray, np.ndarray]:
    """The kernel's (coil matrix, plant constants) of the plant as built."""
    return coil_matrix(plant.table_scales), plant_constants(plant)


def frequency_damping(poles: np.ndarray) -> list[list[float]]:
    """(natural frequency |s| in rad/s, damping -Re s / |s|) per pole pair, as Table 4 lists them
    (one row per conjugate pair, each real pole on its own), by frequency."""
    rows = sorted((abs(s), -s.real / abs(s)) for s in np.asarray(poles, complex) if s.imag >= -1e-9 and abs(s) > 0)
    return [[float(f), float(z)] for f, z in rows]


