"""The balls rig: ``BallsRig`` (settings, running, analysis) and the equilibria of the paper's
eqs. (3) and (4) that its settings and analysis derive."""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import replace

import numpy as np
from scipy.optimize import brentq, fsolve

from twin.blocks import lowpass_alpha
from twin.catalog import SettingSpec
from twin.commands import Settings
from twin.errors import ConflictError
from twin.external import EXTERNAL_MODE, ExternalSpec
from twin.rig import ControllerModel, FaultScenario, OperatingPoint, Rig, as_built
from twin.rigs.balls.catalog import CALIBRATED, INDIRECT, INFO, BallsParams
from twin.rigs.balls.kernel import (
    ACTUATORS,
    COIL_AT_LIMIT,
    COIL_OK,
    COIL_OPEN,
    CONTACT_M,
    K_ALPHA,
    K_COIL,
    K_DT,
    K_EXTERNAL,
    K_GAINS,
    K_IMAX,
    K_MODE,
    K_NOISE,
    K_OFF_EQUILIBRIUM,
    K_SENSOR1,
    K_SENSOR2,
    K_SP1,
    K_SP2,
    N_CONTROLLER,
    N_GAINS,
    P_STAND,
    PLANT,
    SENSOR_DROPOUT,
    SENSOR_OK,
    SENSOR_SATURATED,
    S,
    _advance,
    accelerations,
    controller_tick,
    pd_current,
    pm_target_force,
)

NO_COMMAND = np.zeros(len(ACTUATORS))
"""The external command passed outside mode external (unused there)."""
REFERENCE_TOLERANCE_M = 5e-6
"""Free references within this of the equilibrium's Z~10 (m) count as it: half a unit of the last
digit Table 2 prints (0.01 mm), so that row alpha's printed 17.41 mm (the equilibrium is
17.4103 mm) raises no alarm, while gamma's 17.44 mm (112 um off) and beta's (441 um) do."""
REFERENCE_TOLERANCE_A = 5e-3
"""The same for I0, A: half of Table 2's 0.01 A (alpha's 0.40 A against 0.39987 A raises no
alarm; gamma's 0.40 A is 5.2 mA off the 0.3948 A its 35.80 mm needs, beta's 27 mA)."""


def free_references(settings: Settings) -> bool:
    """Whether indirect's Z~10 and I0 are set by the user (``gains.free_references`` on)."""
    return bool(settings.gains["indirect"].get("free_references", 0.0))


class BallsRig(Rig):
    """The EM - PM - target rig of the paper, modes ``single`` and ``indirect``."""

    info = INFO
    state_names = S.names
    plant_state_names = ("z1", "z2", "v1", "v2")
    input_names = ("current",)
    external = ExternalSpec(
        sensors=("measured/z1", "measured/z2"),
        actuators=(SettingSpec("current/coil", "A", 0.0, 1.0, 0.0, "the amplifier's demand: the coil current (0..params.current_limit_a, then clamped)"),),
        fallback_mode="single",
        description="the two laser readings (m; measured/z2 is NaN: the target is not on the rig in external) in, the coil current (A) out",
        # The PM is open-loop unstable: a current held at its last value for 50 ms let it drift
        # 2.6 mm before the PD caught it again, for 200 ms it dropped (tests/test_external.py).
        timeout_s=0.02,
    )
    substeps = 2
    """Plant RK4 steps per 1 ms tick: 0.5 ms steps, |lambda| h < 0.05 for the fastest pole."""
    equilibrium_tolerance = 1e-6
    """m/s^2: 1e-7 of g."""

    def __init__(self, params: BallsParams | None = None) -> None:
        self.params = params or BallsParams()
        """The rig as designed (the paper's): the controller's references derive from it."""

    def plant(self, settings: Settings) -> BallsParams:
        """The plant as built: ``params`` with the calibrated params of ``settings`` (active)."""
        par = settings.active_params
        return as_built(self.params, {name: par[name] for name in CALIBRATED})

    # ------------------------------------------------------------------------------ settings
    def complete_settings(self, settings: Settings, changed: frozenset[str], check: bool = True) -> Settings:
        """Indirect: the PM reference and I0 follow the target's setpoint (the equilibrium of
        eq. 4), refused (409) in indirect mode where that equilibrium is not physical with the
        params as they are now and as they will be after the next reset (a switch to indirect
        with such params is refused too). With ``gains.free_references`` on, both keep the values
        set (each checked against its own range) and nothing is derived."""
        sp = settings.setpoints["indirect"]
        if free_references(settings):
            return settings
        try:
            z1, current = indirect_equilibrium(self.params, sp["z2"])
        except ValueError as error:
            if not check:
                return settings
            raise ConflictError("setpoint.z2", str(error)) from None
        if check and "reset" not in changed and settings.mode == "indirect":
            for params in (settings.active_params, settings.params):
                problems = self._indirect_limits(z1, sp["z2"], current, params)
                if problems:  # name the param that made it so, if a param did
                    field = next((f for f, _ in problems if f in changed), problems[0][0])
                    texts = "; ".join(text for _, text in problems)
                    raise ConflictError(field, f"no physical equilibrium holds the target at {sp['z2'] * 1e3:.3f} mm: {texts}")
        setpoints = {**settings.setpoints, "indirect": {**sp, "z1": z1}}
        gains = {**settings.gains, "indirect": {**settings.gains["indirect"], "i0": current}}
        return replace(settings, setpoints=setpoints, gains=gains)

    def references_off_equilibrium(self, settings: Settings) -> bool:
        """Whether indirect's references are free and not the equilibrium for ``setpoint.z2``
        (the alarm ``references_not_equilibrium``): Z~10 or I0 off that equilibrium by more than
        ``REFERENCE_TOLERANCE_M`` or ``REFERENCE_TOLERANCE_A``, or no equilibrium at all."""
        if not free_references(settings):
            return False
        sp, gains = settings.setpoints["indirect"], settings.gains["indirect"]
        try:
            z1, current = indirect_equilibrium(self.params, sp["z2"])
        except ValueError:
            return True
        return abs(sp["z1"] - z1) > REFERENCE_TOLERANCE_M or abs(gains["i0"] - current) > REFERENCE_TOLERANCE_A

    def _indirect_limits(self, z1: float, z2: float, current: float, params: Mapping[str, float]) -> list[tuple[str, str]]:
        """(field responsible, problem) for each limit the indirect equilibrium breaks."""
        p = self.params
        problems = []
        travel = INDIRECT.setpoints[0]
        if not travel.minimum <= z1 <= travel.maximum:
            problems.append(("setpoint.z2", f"the PM would sit at {z1 * 1e3:.3f} mm, outside its travel {travel.minimum * 1e3:g}..{travel.maximum * 1e3:g} mm"))
        if not 0.0 <= current <= params["current_limit_a"]:
            problems.append(("params.current_limit_a", f"it needs {current:.4f} A, outside the amplifier's 0..{params['current_limit_a']:g} A"))
        if z2 >= params["target_stand_z_m"] - CONTACT_M:
            problems.append(("params.target_stand_z_m", f"the target's stand at {params['target_stand_z_m'] * 1e3:.3f} mm is above it"))
        if z2 - z1 <= p.r1_m + p.r2_m:
            problems.append(("setpoint.z2", "the balls would overlap"))
        return problems

    def prepare(self, settings: Settings) -> tuple[np.ndarray, np.ndarray]:
        """(plant constants, controller vector) for the kernel, once per settings."""
        k = plant_constants(self.plant(settings))
        k[P_STAND] = settings.active_params["target_stand_z_m"]
        mode = self.info.mode_names.index(settings.mode)
        gains, sp, par = settings.gain, settings.setpoint, settings.active_params
        dt = self.info.dt_s
        c = np.zeros(N_CONTROLLER)
        c[K_MODE], c[K_DT], c[K_ALPHA] = mode, dt, lowpass_alpha(par["velocity_filter_hz"], dt)
        c[K_EXTERNAL] = settings.mode == "external"
        c[K_OFF_EQUILIBRIUM] = settings.mode == "indirect" and self.references_off_equilibrium(settings)
        c[K_SP1], c[K_SP2] = sp["z1"], sp.get("z2", 0.0)
        c[K_NOISE], c[K_IMAX] = par["sensor_noise_std_m"] * par["sensor_noise"], par["current_limit_a"]
        c[K_GAINS:K_GAINS + N_GAINS] = [gains["i0"], gains["k1"], gains["k2"], gains.get("k3", 0.0), gains.get("k4", 0.0)]
        inject = settings.injected  # an open coil carries no current even if also stuck; a lost beam outranks saturation
        c[K_COIL] = COIL_OPEN if inject("coil_open") else COIL_AT_LIMIT if inject("coil_stuck_at_limit") else COIL_OK
        for slot, body in ((K_SENSOR1, "z1"), (K_SENSOR2, "z2")):
            dropout, saturated = inject(f"sensor_{body}_dropout"), inject(f"sensor_{body}_saturated")
            c[slot] = SENSOR_DROPOUT if dropout else SENSOR_SATURATED if saturated else SENSOR_OK
        return k, c

    # ------------------------------------------------------------------------------- running
    def initial_state(self, settings: Settings) -> np.ndarray:
        z2 = settings.active_params["target_stand_z_m"]
        z1 = settings.active_params["initial_z1_m"]
        if settings.mode == "indirect":  # a PM released below the target's top rests on it
            z1 = min(z1, z2 - self.params.r1_m - self.params.r2_m)
        return np.array([z1, z2, 0.0, 0.0, z1, z2, 0.0, 0.0, 0.0])

    def on_mode_change(self, state: np.ndarray, settings: Settings) -> tuple[np.ndarray, Settings]:
        """Into single or external (the PM alone, both) from one of them, the bodies carry on
        and so do the PD's estimates: bumpless (an external controller's fallback). Otherwise
        the configuration changes and the bodies start afresh; a target still resting on its
        stand counts as not lifted, so the PM carries on then too."""
        target_at_rest = state[S.z2] == settings.active_params["target_stand_z_m"] and state[S.v2] == 0.0
        if settings.mode in ("single", "external") and target_at_rest:
            return state, settings
        return self.initial_state(settings), settings

    def advance(self, state, settings, disturbance, n_ticks, rng, ideal=False, command=None):
        k, c = self.prepared(settings)
        noise, out = self.tick_buffers(n_ticks, 2, rng, ideal)  # ideal: zero noise
        new_state = state.copy()
        held = NO_COMMAND if command is None else np.asarray(command, dtype=float)
        _advance(new_state, n_ticks, self.substeps, k, c, np.asarray(disturbance, dtype=float), noise, out, held)
        return new_state, out

    def fault_scenarios(self) -> dict[str, FaultScenario]:
        return {
            # twice the PM's weight, downward, for 0.2 s: it leaves its sensor window
            "pm_dropped": FaultScenario({"params.sensor_noise": False}, ({"t": 0.5, "disturbance": {"force/pm": 0.05, "duration_s": 0.2}},), 1.5),
            # the target's stand beyond its sensor window: it is out of sight from the start
            "target_dropped": FaultScenario({"mode": "indirect", "params.target_stand_z_m": 0.048}, (), 0.5),
        }

    # ------------------------------------------------------------------------------ analysis
    def _active(self, settings: Settings) -> list[int]:
        return [0, 2] if settings.mode == "single" else [0, 1, 2, 3]  # single: no target

    def analysis_indices(self, settings: Settings) -> tuple[list[int], list[int]]:
        plant = self._active(settings)
        memory = [S.zm1_prev, S.v1_est] if settings.mode == "single" else [S.zm1_prev, S.zm2_prev, S.v1_est, S.v2_est]
        return plant, plant + memory

    def steady_state(self, point: OperatingPoint, settings: Settings) -> np.ndarray:
        z1, z2 = point.state[0], point.state[1]
        return np.array([z1, z2, 0.0, 0.0, z1, z2, 0.0, 0.0, 0.0])

    def analysis_extras(self, settings: Settings) -> dict:
        """Eq. (3)'s two equilibria (single mode), m, for the current reference, K1 and I0;
        indirect: the equilibrium the references are derived from."""
        g, sp = settings.gain, settings.setpoint
        if settings.mode == "single":
            stable, unstable = single_equilibria(self.plant(settings), sp["z1"], g["k1"], g["i0"])
            return {"eq3": {"stable_z1_m": stable, "unstable_z1_m": unstable}}
        if free_references(settings):
            try:
                z1, current = indirect_equilibrium(self.params, sp["z2"])
            except ValueError:
                z1 = current = math.nan
            return {"equilibrium": {"setpoint.z1": z1, "gains.i0": current},
                    "references_not_equilibrium": self.references_off_equilibrium(settings)}
        return {"derived": {"setpoint.z1": sp["z1"], "gains.i0": g["i0"]}}

    def current_law(self, x: np.ndarray, settings: Settings) -> float:
        """The PD law with exact velocities (the continuous controller the paper analyses), A."""
        _, c = self.prepared(settings)
        e1, e2 = x[0] - c[K_SP1], x[1] - c[K_SP2]
        return pd_current(c[K_MODE] == 1.0, c[K_GAINS:K_GAINS + N_GAINS], e1, e2, x[2], x[3])

    def plant_rhs(self, x, u, settings):
        k, _ = self.prepared(settings)
        a1, a2 = accelerations(x[0], x[1], float(u[0]), settings.mode == "indirect", k, 0.0, 0.0)
        return np.array([x[2], x[3], a1, a2 if settings.mode == "indirect" else 0.0])

    def plant_jacobian(self, x, u, settings):
        p = self.plant(settings)
        z1, z2 = x[0], x[1]
        current = float(u[0])
        c4, c5, c45 = p.pm_em_coefficient_n_m2_a, p.target_em_coefficient_n_m2_a, p.pm_target_coefficient_n_m2
        m1, m2, r1, r2 = p.m1_kg, p.m2_kg, p.r1_m, p.r2_m
        a = np.zeros((4, 4))
        b = np.zeros((4, 1))
        a[0, 2] = a[1, 3] = 1.0
        a[2, 0] = -2 * c4 * current / (z1 - r1) ** 3 / m1
        b[2, 0] = c4 / (z1 - r1) ** 2 / m1
        if settings.mode == "indirect":
            # d f / d z2 for f = c45 sum s_i / d_i^2 with d_i = z2 - z1 + const: -2 c45 s_i / d_i^3
            d = np.array([z2 - r2 - z1 + r1, z2 + r2 - z1 + r1, z2 - r2 - z1 - r1, z2 + r2 - z1 - r1])
            s = np.array([1.0, -1.0, -1.0, 1.0])
            df_dz2 = float(np.sum(-2 * c45 * s / d**3))
            df_dz1 = -df_dz2
            a[2, 0] -= df_dz1 / m1
            a[2, 1] = -df_dz2 / m1
            a[3, 0] = df_dz1 / m2
            a[3, 1] = (-2 * c5 * current / (z2 - r2) ** 3 + df_dz2) / m2
            b[3, 0] = c5 / (z2 - r2) ** 2 / m2
        else:
            a[1, :] = 0.0  # no target in the single configuration: its rows stay inert
        return a, b

    def controller_model(self, settings: Settings, point: OperatingPoint) -> ControllerModel:
        """Eq. (2) or (6) as the paper analyses it: a static gain on positions and exact
        velocities, read off ``pd_current`` (affine, so unit probes give it exactly)."""
        _, c = self.prepared(settings)
        at_reference = np.array([c[K_SP1], c[K_SP2], 0.0, 0.0])  # e = 0, v = 0: u = i0
        u0 = self.current_law(at_reference, settings)
        gain = np.array([[self.current_law(at_reference + unit, settings) - u0 for unit in np.eye(4)]])
        active = self._active(settings)
        return ControllerModel.static(gain[:, active], np.eye(len(active)))

    def sampled_controller(self, settings: Settings, point: OperatingPoint) -> ControllerModel:
        """The twin's own discrete law (``controller_tick``: filtered backward-difference
        velocities, then the PD law), read off by unit probes (it is affine): inputs the measured
        positions, states [zm_prev, v_est] per body, no computational delay (the current is
        applied at the sample)."""
        _, c = self.prepared(settings)
        single = settings.mode == "single"
        inputs = [0] if single else [0, 1]  # measured z1 (and z2)
        memory_ix = [0, 2] if single else [0, 1, 2, 3]  # in [zm1_prev, zm2_prev, v1_est, v2_est]

        def law(y: np.ndarray, xc: np.ndarray) -> tuple[float, np.ndarray]:
            memory = np.zeros(4)
            memory[memory_ix] = xc
            zm = np.zeros(2)
            zm[inputs] = y
            u = controller_tick(c, zm[0], zm[1], memory)
            return u, memory[memory_ix]

        ny, nc = len(inputs), len(memory_ix)
        u0, m0 = law(np.zeros(ny), np.zeros(nc))
        ad, bd = np.zeros((nc, nc)), np.zeros((nc, ny))
        cd, dd = np.zeros((1, nc)), np.zeros((1, ny))
        for j in range(nc):
            u, m = law(np.zeros(ny), np.eye(nc)[j])
            ad[:, j], cd[0, j] = m - m0, u - u0
        for j in range(ny):
            u, m = law(np.eye(ny)[j], np.zeros(nc))
            bd[:, j], dd[0, j] = m - m0, u - u0
        measured = np.eye(len(self._active(settings)))[: ny]  # positions lead the active states
        names = tuple(S.names[S.zm1_prev + i] for i in memory_ix)
        return ControllerModel(ad, bd, cd, dd, measured, self.info.dt_s, 0.0, names)

    def operating_point(self, settings):
        if settings.mode == EXTERNAL_MODE:
            raise self.external.no_operating_point()
        sp = settings.setpoint
        if settings.mode == "single":
            try:
                stable, _ = single_equilibria(self.plant(settings), sp["z1"], settings.gain["k1"], settings.gain["i0"])
            except ValueError as error:  # e.g. K1 = 40..60 A/m at 18.1 mm (Fig. 7)
                raise ConflictError("operating_point", f"{error}: eq. (3) has no real root, the PM cannot be suspended") from None
            x = np.array([stable, settings.active_params["target_stand_z_m"], 0.0, 0.0])
        else:
            def residual(z):
                xx = np.array([z[0], z[1], 0.0, 0.0])
                return self.plant_rhs(xx, [self.current_law(xx, settings)], settings)[2:]

            z = fsolve(residual, [sp["z1"], sp["z2"]], xtol=1e-12)  # relative: 2e-14 m, near double precision
            x = np.array([z[0], z[1], 0.0, 0.0])
        return OperatingPoint(state=x, inputs=np.array([self.current_law(x, settings)]))

    def operating_limits(self, point: OperatingPoint, settings: Settings) -> list[str]:
        """The pole face, the sensor windows, the stand, the balls' contact, the amplifier."""
        p, par = self.params, settings.active_params
        z1, z2 = point.state[0], point.state[1]
        current = float(point.inputs[0])
        problems = []
        if z1 - p.r1_m <= CONTACT_M:
            problems.append(f"pole face: the PM's centre at {z1 * 1e3:.3f} mm would be {(p.r1_m - z1) * 1e3:.3f} mm inside the EM "
                            f"(z1 > r1 = {p.r1_m * 1e3:g} mm)")
        if z1 > p.pm_sensor_max_m:
            problems.append(f"sensor window: the PM at {z1 * 1e3:.3f} mm is beyond its sensor's {p.pm_sensor_max_m * 1e3:g} mm")
        if not 0.0 <= current <= par["current_limit_a"]:
            problems.append(f"amplifier range: {current:.4f} A is outside 0..{par['current_limit_a']:g} A")
        if settings.mode == "indirect":
            if z2 - z1 <= p.r1_m + p.r2_m + CONTACT_M:
                problems.append("contact: the PM would rest on the target")
            if z2 >= par["target_stand_z_m"] - CONTACT_M:
                problems.append(f"stand: the target at {z2 * 1e3:.3f} mm would rest on its stand at {par['target_stand_z_m'] * 1e3:.3f} mm")
            if z2 > p.target_sensor_max_m:
                problems.append(f"sensor window: the target at {z2 * 1e3:.3f} mm is beyond its sensor's {p.target_sensor_max_m * 1e3:g} mm")
        return problems


def plant_constants(p: BallsParams) -> np.ndarray:
    """The kernel's plant constants (``PLANT``) of ``p``; the stand is a param: ``prepare`` sets it."""
    constants = {
        "g": p.g_m_s2, "c4": p.pm_em_coefficient_n_m2_a, "c5": p.target_em_coefficient_n_m2_a,
        "c45": p.pm_target_coefficient_n_m2, "r1": p.r1_m, "r2": p.r2_m, "m1": p.m1_kg, "m2": p.m2_kg,
        "d_min": p.charge_distance_min_m, "stand": 0.0, "pm_max": p.pm_sensor_max_m,
        "target_max": p.target_sensor_max_m, "tray": p.tray_z_m,
    }
    return np.array([constants[name] for name in PLANT.names])


@functools.lru_cache(maxsize=512)  # every settings change asks again (a sweep: ~11 times per run)
def indirect_equilibrium(params: BallsParams, z2_m: float) -> tuple[float, float]:
    """The PM position (m) and coil current (A) that hold both bodies at rest with the target at
    ``z2_m`` (eq. 4 with z'' = 0): the sum of the two rows gives the current for a PM position,
    the target's row then fixes the PM position (one root between the EM face and the target).

    Raises:
        ValueError: no such equilibrium.
    """
    p = params
    c4, c5, c45 = p.pm_em_coefficient_n_m2_a, p.target_em_coefficient_n_m2_a, p.pm_target_coefficient_n_m2
    weight = (p.m1_kg + p.m2_kg) * p.g_m_s2

    def current(z1: float) -> float:
        return -weight / (c4 / (z1 - p.r1_m) ** 2 + c5 / (z2_m - p.r2_m) ** 2)

    def target_row(z1: float) -> float:
        return p.m2_kg * p.g_m_s2 + c5 * current(z1) / (z2_m - p.r2_m) ** 2 + pm_target_force(z1, z2_m, p.r1_m, p.r2_m, c45, 0.0)

    lo, hi = p.r1_m + 1e-6, z2_m - p.r1_m - p.r2_m - 1e-9
    grid = np.linspace(lo, hi, 400)
    values = np.array([target_row(z) for z in grid])
    crossings = np.flatnonzero(np.sign(values[1:]) != np.sign(values[:-1]))
    if not len(crossings):
        raise ValueError(f"no equilibrium holds the target at {z2_m * 1e3:.3f} mm")
    i = crossings[-1]  # the PM nearest the target: the one of Table 2 (see tests)
    z1 = brentq(target_row, grid[i], grid[i + 1], xtol=1e-15)
    return float(z1), float(current(z1))


def single_equilibria(params: BallsParams, reference_m: float, k1_a_m: float, i0_a: float) -> tuple[float, float]:
    """Equilibria of eqs. (1)-(2), eq. (3): (Z10^s, Z10^u) in m, stable first.

    Raises:
        ValueError: no equilibrium (negative discriminant). At 18.1 mm and I0 = 0.30 A the
            model has none for 36.0 < K1 < 62.8 A/m (tests/test_balls.py); the paper's
            experiment (Fig. 7) could not suspend the PM over the wider 31 < K1 < 67 A/m, a
            band the model does not claim.
    """
    a = params.p0_wb_a * params.m4_wb / (8 * math.pi * params.mu0_h_m * params.m1_kg * params.g_m_s2)
    r1 = params.r1_m
    disc = (a * k1_a_m) ** 2 - 2 * a * (i0_a - k1_a_m * reference_m + k1_a_m * r1)
    if disc < 0:
        raise ValueError(f"no equilibrium for reference {reference_m} m, K1 {k1_a_m} A/m, I0 {i0_a} A")
    root = math.sqrt(disc)
    return r1 - a * k1_a_m - root, r1 - a * k1_a_m + root

