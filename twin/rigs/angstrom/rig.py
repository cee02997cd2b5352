"""The Angstrom Stage rig (``AngstromRig``): settings into the kernel's arrays, state, mode changes,
fault scenarios, and the analysis hooks (operating point, linear controller, damping matrix)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from twin.analysis import complex_step_jacobian
from twin.blocks import fir_decimator_taps
from twin.catalog import SettingSpec
from twin.commands import Settings
from twin.errors import ConflictError
from twin.external import EXTERNAL_MODE, ExternalSpec
from twin.rig import ControllerModel, FaultScenario, OperatingPoint, Rig
from twin.rigs.angstrom import model, paper
from twin.rigs.angstrom.catalog import (
    ACTUATOR_ERROR_PATTERN,
    ADC_BITS,
    ANGULAR,
    AUTO_ANGLE_PER_M,
    AUTO_ENTER_M,
    AUTO_LEAVE_M,
    AXES,
    DAC_BITS,
    DECIMATION,
    FIR_TAPS,
    INFO,
    MODE_EXTERNAL,
    MODE_POSITION,
    MODE_VELOCITY,
    PARAMS,
    POSITION,
    PROBE_ERROR_PATTERN,
    PROBE_RANGE_M,
    RATES,
    SENSOR_RATE_HZ,
    SUB_POSITION,
    SUB_VELOCITY,
    TICK_RATE_HZ,
    TOUCHDOWN_GAP_M,
    VMAX_M_S,
    VMAX_RAD_S,
)
from twin.rigs.angstrom.kernel import (
    ACTUATOR_AT_LIMIT,
    ACTUATOR_OK,
    ACTUATOR_OPEN,
    K_ACTUATOR,
    K_ADC_LSB,
    K_ADC_ON,
    K_ANY_ACTUATOR,
    K_ANY_PROBE,
    K_C_HAT,
    K_C_TRUE,
    K_DAC_LSB,
    K_DT,
    K_EXTERNAL,
    K_H,
    K_IMAX,
    K_MODE,
    K_NOISE,
    K_PRELOAD,
    K_PROBE,
    K_WEIGHT,
    K_WEIGHT_TRUE,
    N_ACTUATORS,
    N_PROBES,
    N_SCALARS,
    PROBE_DROPOUT,
    PROBE_GAP,
    PROBE_OK,
    PROBE_SATURATED,
    R_ENTER,
    R_KI,
    R_KP,
    R_LEAVE,
    R_SCAN,
    R_SP,
    R_SPV,
    R_VMAX,
    S_FIR,
    S_INT,
    S_LAST_MODE,
    S_POSE,
    S_SUB,
    R,
    RigArrays,
    S,
    TickInputs,
    Tuning,
    _advance,
    desired_velocities,
    linearizing_currents,
    probe_filter_outputs,
)

NO_COMMAND = np.zeros(N_ACTUATORS)
"""The external command passed outside mode external (unused there)."""



DEFAULT_LIMIT_A = next(p.default for p in PARAMS if p.name == "current_limit_a")
"""The amplifiers' range an external controller's commands are checked against (the default)."""


class AngstromRig(Rig):
    """The Angstrom Stage with its feedback-linearizing controller: modes position, velocity, auto,
    external."""

    info = INFO
    state_names = S.names
    plant_state_names = (*AXES, *RATES)
    input_names = tuple(f"i{k}" for k in range(1, 13))
    external = ExternalSpec(
        sensors=tuple(f"measured/c{k}" for k in range(1, 7)),
        actuators=tuple(
            SettingSpec(f"current/a{k}", "A", 0.0, DEFAULT_LIMIT_A, 0.0,
                        f"actuator a{k}'s current demand (then the 12-bit DAC and 0..params.current_limit_a)")
            for k in range(1, 13)
        ),
        fallback_mode="position",
        description="the six probe gaps (m, about 100 um; FIR-decimated as the controller reads them) in, "
                    "the twelve actuator currents (A; they only pull) out",
        # The damped platen only drifts under held currents: position's last output held for
        # 0.1 s moved it 2 nm (0.5 s: 10 nm) before position control brought it back.
        timeout_s=0.1,
    )
    equilibrium_tolerance = 1e-8
    """m/s^2 and rad/s^2: 1e-9 of g."""

    def __init__(self) -> None:
        self._points, self._normals = model.points(), model.normals()
        self._constants = model.damping_constants().copy()  # writable: the kernels take plain arrays
        self._nominal = model.nominal_gaps()
        self._mass = np.diag(model.mass_matrix()).copy()
        w0 = model.wrench_directions(np.zeros(6))
        self._pose_map = np.linalg.inv(w0[N_ACTUATORS:])  # q = W_c^-1 (g0 - g)
        self._pair_elements = np.array(model.ACTUATOR_PAIRS, dtype=np.int64)
        self._pair_map = np.linalg.inv(w0[self._pair_elements[:, 0]].T)  # F = P u, P's columns the pulling sides
        self._taps = fir_decimator_taps(FIR_TAPS, DECIMATION)  # symmetric: newest-first as it is
        self._arrays = RigArrays(
            points=self._points, normals=self._normals, constants=self._constants, model_null=self._nominal, mass=self._mass,
            pose_map=self._pose_map, probe_offset=np.zeros(N_PROBES), pair_map=self._pair_map, pair_elements=self._pair_elements,
            taps=self._taps,
        )

    # ------------------------------------------------------------------------------ settings
    def true_null_gaps(self, params) -> np.ndarray:
        """The plant's null gaps (m): nominal plus the mismatch params times their patterns."""
        return self._nominal + np.concatenate([
            params["actuator_null_gap_error_m"] * ACTUATOR_ERROR_PATTERN, params["probe_null_gap_error_m"] * PROBE_ERROR_PATTERN,
        ])

    def prepare(self, settings: Settings) -> Tuning:
        """(scalars, per-axis table, true null gaps) for the kernel, once per settings."""
        par = settings.active_params
        mode = float(self.info.mode_names.index(settings.mode))
        i_max = par["current_limit_a"]
        scalars = np.zeros(N_SCALARS)
        scalars[K_MODE], scalars[K_H], scalars[K_DT] = mode, 1.0 / SENSOR_RATE_HZ, 1.0 / TICK_RATE_HZ
        scalars[K_NOISE] = par["probe_noise_std_m"] * par["sensor_noise"]
        scalars[K_ADC_LSB] = 2 * PROBE_RANGE_M / 2**ADC_BITS
        scalars[K_DAC_LSB] = 2 * i_max / 2**DAC_BITS if par["dac_quantization"] else 0.0  # 0: exact currents
        scalars[K_IMAX], scalars[K_PRELOAD] = i_max, par["preload_n"]
        scalars[K_C_HAT] = model.FORCE_CONSTANT_N_M2_A2  # the controller's design values; the plant's as built
        scalars[K_C_TRUE] = par["force_constant_n_m2_a2"]
        scalars[K_WEIGHT] = model.net_weight_n()
        scalars[K_WEIGHT_TRUE] = model.net_weight_n(par["buoyancy_fraction"])
        scalars[K_ADC_ON] = float(par["adc_quantization"])
        inject = settings.injected  # an open coil carries no current even if also stuck; a lost signal outranks saturation
        for k in range(N_ACTUATORS):
            open_, stuck = inject(f"actuator_{k + 1}_open"), inject(f"actuator_{k + 1}_stuck_at_limit")
            scalars[K_ACTUATOR + k] = ACTUATOR_OPEN if open_ else ACTUATOR_AT_LIMIT if stuck else ACTUATOR_OK
        for c in range(N_PROBES):
            dropout, saturated = inject(f"probe_{c + 1}_dropout"), inject(f"probe_{c + 1}_saturated")
            scalars[K_PROBE + c] = PROBE_DROPOUT if dropout else PROBE_SATURATED if saturated else PROBE_OK
        scalars[K_ANY_ACTUATOR] = float(np.any(scalars[K_ACTUATOR:K_ACTUATOR + N_ACTUATORS] != ACTUATOR_OK))
        scalars[K_ANY_PROBE] = float(np.any(scalars[K_PROBE:K_PROBE + N_PROBES] != PROBE_OK))
        scalars[K_EXTERNAL] = settings.mode == "external"
        table = np.zeros((len(R), len(AXES)))
        position, gains = settings.setpoints["position"], settings.gains["position"]
        velocity = settings.setpoints["velocity"]
        for k, a in enumerate(AXES):
            angular = a in ANGULAR
            table[R_SP, k] = position[a]
            table[R_SPV, k] = velocity[RATES[k]]
            table[R_KP, k] = 2 * math.pi * gains[f"bandwidth_{a}"]
            table[R_KI, k] = 2 * math.pi * gains[f"integral_{a}"]
            scale = AUTO_ANGLE_PER_M if angular else 1.0
            table[R_ENTER, k], table[R_LEAVE, k] = AUTO_ENTER_M * scale, AUTO_LEAVE_M * scale
            table[R_SCAN, k] = gains["scan_speed"] * scale
            table[R_VMAX, k] = VMAX_RAD_S if angular else VMAX_M_S
        return Tuning(scalars, table, self.true_null_gaps(par))

    # ------------------------------------------------------------------------------- running
    def _readings(self, pose: np.ndarray, true_null: np.ndarray) -> np.ndarray:
        """The probes' ideal readings (gap minus nominal, m) at ``pose``."""
        return model.gaps(pose, true_null)[N_ACTUATORS:] - PROBE_GAP

    def _state_at(self, pose: np.ndarray, settings: Settings) -> np.ndarray:
        state = np.zeros(len(S))
        state[S_POSE:S_POSE + 6] = pose
        readings = self._readings(pose, self.true_null_gaps(settings.active_params))
        for c in range(6):  # the FIR's history full of the reading at rest (no start-up transient)
            state[S_FIR + c * FIR_TAPS:S_FIR + (c + 1) * FIR_TAPS] = readings[c]
        mode = self.info.mode_names.index(settings.mode)
        state[S_SUB:S_SUB + 6] = SUB_VELOCITY if mode == MODE_VELOCITY else SUB_POSITION
        state[S_LAST_MODE] = mode
        return state

    def initial_state(self, settings: Settings) -> np.ndarray:
        """At rest at the nominal pose, the controller's history full of that reading."""
        return self._state_at(np.zeros(6), settings)

    def estimated_pose(self, state: np.ndarray) -> np.ndarray:
        """The controller's pose estimate from its FIR history (m, rad)."""
        readings = np.empty(6)
        probe_filter_outputs(state, self._taps, readings)
        return self._pose_map @ (-readings)

    def on_mode_change(self, state: np.ndarray, settings: Settings) -> tuple[np.ndarray, Settings]:
        """From velocity to position or auto: the target becomes the pose the controller sees
        (bumpless; clipped to the travel), the integrators start at zero. Between position and
        external the state carries on, integrators too (external runs position as a shadow)."""
        lockstep = (MODE_POSITION, MODE_EXTERNAL)
        if settings.mode in ("position", "external") and state[S_LAST_MODE] in lockstep:
            return state, settings
        state = state.copy()
        state[S_INT:S_INT + 6] = 0.0
        state[S_SUB:S_SUB + 6] = SUB_VELOCITY if settings.mode == "velocity" else SUB_POSITION
        if settings.mode == "velocity" or state[S_LAST_MODE] != MODE_VELOCITY:
            return state, settings
        pose = self.estimated_pose(state)
        target = {}
        for spec, value in zip(POSITION.setpoints, pose):
            target[spec.name] = float(min(max(value, spec.minimum), spec.maximum))
        table = {**settings.setpoints, **{m.name: target for m in self.info.modes if m.settings_key == "position"}}
        return state, replace(settings, setpoints=table)

    def advance(self, state, settings, disturbance, n_ticks, rng, ideal=False, command=None):
        noise, out = self.tick_buffers(n_ticks, N_PROBES * DECIMATION, rng, ideal)
        inputs = TickInputs(
            disturbance=np.asarray(disturbance, dtype=float), noise=noise,
            command=NO_COMMAND if command is None else np.asarray(command, dtype=float),
        )
        new_state = state.copy()
        _advance(new_state, n_ticks, self._arrays, self.prepared(settings), inputs, ideal, out)
        return new_state, out

    def fault_scenarios(self) -> dict[str, FaultScenario]:
        # Open loop at 50 um/s downward. The films resist closing (damping ~ 1/g^3): the platen
        # reaches -86 um in 5 s with the amplifiers at their limit, and touches down after ~31 s.
        return {"touchdown": FaultScenario({"mode": "velocity", "setpoint.v_z": -50e-6, "params.sensor_noise": False}, (), 40.0)}

    # ------------------------------------------------------------------------------ analysis
    def plant_rhs(self, x, u, settings):
        scalars, _, true_null = self.prepared(settings)
        return plant_rhs(x, u, true_null, self._mass, scalars[K_C_TRUE], scalars[K_WEIGHT_TRUE])

    def plant_jacobian(self, x, u, settings):
        scalars, _, true_null = self.prepared(settings)
        return complex_step_jacobian(lambda xx, uu: plant_rhs(xx, uu, true_null, self._mass, scalars[K_C_TRUE], scalars[K_WEIGHT_TRUE]), x, u)

    def _law(self, settings: Settings, readings: np.ndarray, integrals: np.ndarray) -> np.ndarray:
        """The controller's currents (A) for probe readings (m) and integrator states, ideal DAC."""
        scalars, table, _ = self.prepared(settings)
        state = np.zeros(len(S))
        state[S_INT:S_INT + 6] = integrals
        state[S_SUB:S_SUB + 6] = SUB_POSITION
        pose_hat = self._pose_map @ (-np.asarray(readings, float))
        vd, currents = np.empty(6), np.empty(N_ACTUATORS)
        scalars = scalars.copy()
        scalars[K_MODE] = MODE_POSITION  # auto at its target is in position control
        desired_velocities(pose_hat, scalars, table, state, vd)
        linearizing_currents(pose_hat, vd, scalars, self._points, self._normals, self._nominal, self._constants,
                             self._pair_map, self._pair_elements, True, currents, np.empty((3, 3)), np.empty(18), np.empty((18, 6)), np.empty((6, 6)))
        return currents

    def _integrating(self, settings: Settings) -> list[int]:
        gains = settings.gains["position"]
        return [k for k, a in enumerate(AXES) if gains[f"integral_{a}"] > 0.0]

    def _equilibrium(self, settings: Settings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(pose, integrator states, currents) where the loop holds the platen at rest: the forces
        balance; with PI on an axis its estimate sits on the target and its integrator supplies
        the model's error. Cached per settings."""
        cache = self.__dict__.setdefault("_equilibria", {})
        if settings in cache:
            return cache[settings]
        scalars, table, true_null = self.prepared(settings)
        integrating = self._integrating(settings)
        target = table[R_SP]

        def unpack(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            pose = z[:6] * 1e-6  # solved in um and urad: well scaled
            integrals = np.zeros(6)
            integrals[integrating] = z[6:] * 1e-6
            return pose, integrals

        def residual(z: np.ndarray) -> np.ndarray:
            pose, integrals = unpack(z)
            readings = self._readings(pose, true_null)
            currents = self._law(settings, readings, integrals)
            force = plant_rhs(np.concatenate([pose, np.zeros(6)]), currents, true_null, self._mass, scalars[K_C_TRUE],
                              scalars[K_WEIGHT_TRUE])[6:] * self._mass
            held = (target - self._pose_map @ -readings)[integrating] * 1e6
            return np.concatenate([force, held])

        z = np.concatenate([target * 1e6, np.zeros(len(integrating))])
        for _ in range(30):  # Newton, Jacobian by central differences (the residual is smooth)
            r = residual(z)
            if np.max(np.abs(r)) < 1e-14:
                break
            jac = np.column_stack([(residual(z + 1e-4 * e) - residual(z - 1e-4 * e)) / 2e-4 for e in np.eye(len(z))])
            try:
                z = z - np.linalg.solve(jac, r)
            except np.linalg.LinAlgError:  # the currents do not move the platen (all at their limit, say)
                raise ConflictError("operating_point", "no equilibrium the controller can hold at these settings: "
                                                       "its currents do not move the platen there (at their limit?)") from None
            if not np.all(np.isfinite(z)):
                raise ConflictError("operating_point", "no equilibrium the controller can hold at these settings")
        pose, integrals = unpack(z)
        result = pose, integrals, self._law(settings, self._readings(pose, true_null), integrals)
        if len(cache) > 16:
            cache.clear()
        cache[settings] = result
        return result

    def operating_point(self, settings: Settings) -> OperatingPoint:
        if settings.mode == EXTERNAL_MODE:
            raise self.external.no_operating_point()
        if settings.mode == "velocity":
            raise ConflictError("operating_point",
                                "mode velocity is open loop: every pose at rest is an equilibrium of the integrating plant; analyse position")
        pose, _, currents = self._equilibrium(settings)
        return OperatingPoint(np.concatenate([pose, np.zeros(6)]), currents)

    def operating_limits(self, point: OperatingPoint, settings: Settings) -> list[str]:
        _, _, true_null = self.prepared(settings)
        problems = []
        gaps = model.gaps(point.state[:6], true_null)
        if gaps.min() < TOUCHDOWN_GAP_M:
            problems.append(f"touchdown: a film of {gaps.min() * 1e6:.2f} um")
        limit = settings.active_params["current_limit_a"]
        for k, current in enumerate(point.inputs, start=1):
            if not 0.0 <= current <= limit:
                problems.append(f"amplifier range: actuator a{k} needs {current:.4f} A, outside 0..{limit:g} A")
        return problems

    def steady_state(self, point: OperatingPoint, settings: Settings) -> np.ndarray:
        state = self._state_at(point.state[:6], settings)
        if settings.mode != "velocity":
            state[S_INT:S_INT + 6] = self._equilibrium(settings)[1]
        return state

    def analysis_indices(self, settings: Settings) -> tuple[list[int], list[int]]:
        """The plant, the FIR's history (the controller reads the plant through it) and the
        integrators of the PI axes."""
        plant = list(range(len(self.plant_state_names)))  # the state's first entries
        return plant, plant + list(range(S_FIR, S_FIR + 6 * FIR_TAPS)) + [S_INT + k for k in self._integrating(settings)]

    def controller_model(self, settings: Settings, point: OperatingPoint) -> ControllerModel:
        """The controller about ``point`` as the paper analyses it (continuous, no sensor chain):
        from the probe readings (m about nominal; y = -W_c dq) to the 12 currents, with one
        integrator per PI axis. Its gains are read off the twin's own law by central differences."""
        return self._linear_controller(settings, point, None)

    def sampled_controller(self, settings: Settings, point: OperatingPoint) -> ControllerModel:
        """As the twin runs it: at 743.3 Hz, its input the FIR-decimated readings of 30 samples per
        tick (one tick of latency), the integrators by forward Euler."""
        return self._linear_controller(settings, point, 1.0 / TICK_RATE_HZ)

    def _linear_controller(self, settings: Settings, point: OperatingPoint, dt_s: float | None) -> ControllerModel:
        _, _, true_null = self.prepared(settings)
        pose = point.state[:6]
        readings = self._readings(pose, true_null)
        integrals = self._equilibrium(settings)[1]
        integrating = self._integrating(settings)
        step = 1e-11

        def column(dy: np.ndarray, dxi: np.ndarray) -> np.ndarray:
            return (self._law(settings, readings + dy, integrals + dxi) - self._law(settings, readings - dy, integrals - dxi)) / (2 * step)

        d = np.column_stack([column(step * e, np.zeros(6)) for e in np.eye(6)])
        c = np.column_stack([column(np.zeros(6), step * np.eye(6)[k]) for k in integrating]) if integrating else np.zeros((N_ACTUATORS, 0))
        error_per_reading = self._pose_map[integrating]  # e = r - q_hat = r + W_c^-1 y
        w = model.wrench_directions(pose)
        measured = np.hstack([-w[N_ACTUATORS:], np.zeros((6, 6))])
        n = len(integrating)
        if dt_s is None:
            return ControllerModel(np.zeros((n, n)), error_per_reading, c, d, measured, state_names=tuple(f"integral_{AXES[k]}" for k in integrating))
        return ControllerModel(np.eye(n), dt_s * error_per_reading, c, d, measured, dt_s, 0.0, tuple(f"integral_{AXES[k]}" for k in integrating),
                               oversample=DECIMATION, prefilter=self._taps)

    def analysis_extras(self, settings: Settings) -> dict:
        """The damping matrix at the operating point (N s/m, N s, N m s/rad by block)."""
        if settings.mode in ("velocity", "external"):
            return {}
        pose, _, _ = self._equilibrium(settings)
        _, _, true_null = self.prepared(settings)
        return {"damping_matrix": model.damping_matrix(pose, true_null).tolist()}


def through_1_hz(x: np.ndarray) -> np.ndarray:
    """A signal sampled at the controller rate through the paper's measurement filter (Fig. 9: a
    differential amplifier of 1 Hz bandwidth): a first-order low-pass, exact for a held input,
    started at rest on the first sample."""
    from scipy.signal import lfilter

    alpha = 1.0 - math.exp(-2 * math.pi * paper.MEASUREMENT_BANDWIDTH_HZ / TICK_RATE_HZ)
    return lfilter([alpha], [1.0, alpha - 1.0], x, zi=[x[0] * (1 - alpha)])[0]


def plant_rhs(x: np.ndarray, currents: np.ndarray, null_gaps: np.ndarray, mass: np.ndarray,
              c_force: float = model.FORCE_CONSTANT_N_M2_A2, weight_n: float | None = None) -> np.ndarray:
    """d/dt of (pose, velocity): M V' = sum_k C (i_k / g_k)^2 w_k - B V - net weight (eqs. 1, 6),
    with C ``c_force`` (N m^2/A^2) and the net weight ``weight_n`` (N; None: the paper's).
    Numpy only, so that it also runs on complex numbers (``complex_step_jacobian``)."""
    pose, velocity = x[:6], x[6:]
    gaps = model.gaps(pose, null_gaps)
    w = model.wrench_directions(pose)
    b = model.damping_constants() / gaps**3
    damping = (w * b[:, None]).T @ w
    pull = c_force * (np.asarray(currents) / gaps[:N_ACTUATORS]) ** 2
    force = pull @ w[:N_ACTUATORS] - damping @ velocity
    force = force - np.array([0, 0, model.net_weight_n() if weight_n is None else weight_n, 0, 0, 0])
    return np.concatenate([velocity, force / mass])

