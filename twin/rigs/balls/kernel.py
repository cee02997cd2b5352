"""The balls rig's numba kernels: the plant (eqs. 1, 4, 5), the digital PD (eqs. 2, 6) and the
tick loop, with the layouts of the flat vectors they share with ``BallsRig``.

Every vector is read through a named index (a ``Layout``'s, bound to a module-level int so that
numba folds it to a constant): ``k[P_R1]``, ``c[K_DT]``, ``x[PM]``, never ``k[4]``.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from twin.blocks import has_flag, lowpass_step, raise_flag, saturate
from twin.integrators import rk4_finish, rk4_position
from twin.layout import Layout

# ------------------------------------------------------------------------------------ layouts
BODY = Layout(("pm", "target"))
"""The two bodies: the order of ``x`` = [z1, z2] (m), ``v`` = [v1, v2] (m/s), the disturbance
forces (``force/pm``, ``force/target``) and the noise columns (one laser sensor per body)."""
PM, TARGET = BODY.pm, BODY.target

PLANT = Layout(("g", "c4", "c5", "c45", "r1", "r2", "m1", "m2", "d_min", "stand", "pm_max", "target_max", "tray"))
"""Plant constants ``k`` (``BallsRig._constants``; ``prepare`` fills the stand): g (m/s^2), the
force coefficients c4, c5 (N m^2/A) and c45 (N m^2), radii (m), masses (kg), the charge-distance
floor, the target's stand, the sensor windows' far edges and the tray (m)."""
P_G, P_C4, P_C5, P_C45 = PLANT.g, PLANT.c4, PLANT.c5, PLANT.c45
P_R1, P_R2, P_M1, P_M2, P_D_MIN = PLANT.r1, PLANT.r2, PLANT.m1, PLANT.m2, PLANT.d_min
P_STAND, P_PM_MAX, P_TARGET_MAX, P_TRAY = PLANT.stand, PLANT.pm_max, PLANT.target_max, PLANT.tray

GAINS = Layout(("i0", "k1", "k2", "k3", "k4"))
"""The PD gains ``pd_current`` takes: i0 (A), K1 (A/m), K2, K3, K4 (units per mode: ``INDIRECT``)."""
G_I0, G_K1, G_K2, G_K3, G_K4 = GAINS.i0, GAINS.k1, GAINS.k2, GAINS.k3, GAINS.k4

CONTROLLER = Layout((
    "mode", "dt", "alpha", "sp1", "sp2", "noise", "i_max", *GAINS.names, "coil", "sensor1", "sensor2", "external",
    "off_equilibrium",
))
"""Controller vector ``c`` (``BallsRig.prepare``): mode index, period (s), velocity low-pass
coefficient, setpoints (m), sensor noise sigma (m), current limit (A), the gains from K_GAINS on,
then the injected states of the coil and of each sensor, mode external (1.0), and 1.0 while
indirect's free references are not an equilibrium (``BallsRig.references_off_equilibrium``)."""
K_MODE, K_DT, K_ALPHA, K_SP1, K_SP2 = CONTROLLER.mode, CONTROLLER.dt, CONTROLLER.alpha, CONTROLLER.sp1, CONTROLLER.sp2
K_NOISE, K_IMAX, K_GAINS = CONTROLLER.noise, CONTROLLER.i_max, CONTROLLER.i0
K_COIL, K_SENSOR1, K_SENSOR2, K_EXTERNAL = CONTROLLER.coil, CONTROLLER.sensor1, CONTROLLER.sensor2, CONTROLLER.external
K_OFF_EQUILIBRIUM = CONTROLLER.off_equilibrium
N_CONTROLLER = len(CONTROLLER)
N_GAINS = len(GAINS)
ACTUATORS = Layout(("current/coil",))
"""The external controller's command (``BallsRig.external.actuators``): the coil current demand, A."""
A_CURRENT = ACTUATORS.current_coil
# Injected states (codes in the controller vector): coil, then each laser sensor.
COIL_OK, COIL_OPEN, COIL_AT_LIMIT = 0.0, 1.0, 2.0
SENSOR_OK, SENSOR_DROPOUT, SENSOR_SATURATED = 0.0, 1.0, 2.0

# State and channel layouts.
S = Layout(("z1", "z2", "v1", "v2", "zm1_prev", "zm2_prev", "v1_est", "v2_est", "fault"))
S_Z1, S_Z2, S_V1, S_V2, S_FAULT, S_MEMORY = S.z1, S.z2, S.v1, S.v2, S.fault, S.zm1_prev  # memory: 4 entries from zm1_prev on
MEMORY = Layout(S.names[S_MEMORY:S_MEMORY + 4])
"""The controller's memory (a view of the state from S_MEMORY on): last readings (m), velocity estimates (m/s)."""
M_ZM1, M_ZM2, M_V1, M_V2 = MEMORY.zm1_prev, MEMORY.zm2_prev, MEMORY.v1_est, MEMORY.v2_est
N_MEMORY = len(MEMORY)
C = Layout((
    "position/z1", "position/z2", "velocity/z1", "velocity/z2", "measured/z1", "measured/z2",
    "setpoint/z1", "setpoint/z2", "error/z1", "error/z2", "gap/em_pm", "gap/pm_target",
    "current/coil", "mode", "fault", "alarm",
))
(C_Z1, C_Z2, C_V1, C_V2, C_ZM1, C_ZM2, C_SP1, C_SP2, C_E1, C_E2, C_GAP_EM, C_GAP_PT, C_I, C_MODE, C_FAULT, C_ALARM) = range(len(C))
N_CHANNELS = len(C)

# Fault and alarm bits (bit k: the catalog's FAULTS[k], ALARMS[k]; the catalog checks the order).
FAULT_PM_DROPPED, FAULT_TARGET_DROPPED = 1, 2
ALARM_PM_AT_FACE, ALARM_PM_ON_TARGET, ALARM_TARGET_ON_STAND, ALARM_COIL_SATURATED = 1, 2, 4, 8
ALARM_COIL_FAILED, ALARM_SENSOR_DROPOUT, ALARM_SENSOR_AT_RANGE = 16, 32, 64
ALARM_REFERENCES_NOT_EQUILIBRIUM = 256  # after the simulator's controller_late (128)
CONTACT_M = 1e-9
"""A stop is 'touched' within this distance, m (contacts are resolved exactly to the stop)."""


# ------------------------------------------------------------------------------ plant (eqs 1, 4, 5)
@njit(cache=True, nogil=True)
def pm_target_force(z1: float, z2: float, r1: float, r2: float, c45: float, d_min: float) -> float:
    """f1 + f2 + f3 + f4 of eq. (5), N: the PM-target interaction (negative pulls the target up)."""
    d11 = max(z2 - r2 - z1 + r1, d_min)  # PM top charge to target top charge
    d12 = max(z2 + r2 - z1 + r1, d_min)  # PM top to target bottom
    d21 = max(z2 - r2 - z1 - r1, d_min)  # PM bottom to target top
    d22 = max(z2 + r2 - z1 - r1, d_min)  # PM bottom to target bottom
    return c45 * (1.0 / d11**2 - 1.0 / d12**2 - 1.0 / d21**2 + 1.0 / d22**2)


@njit(cache=True, nogil=True)
def coil_force(coefficient: float, current: float, gap: float, d_min: float) -> float:
    """The EM's pull on a ball, N (downward positive, eqs. 1, 4): ``coefficient`` (N m^2/A) times
    the current (A) over the squared charge distance ``gap`` (m), floored at ``d_min``."""
    return coefficient * current / max(gap, d_min) ** 2


@njit(cache=True, nogil=True)
def accelerations(z1, z2, current, with_target, k, f_dist1, f_dist2):
    """Accelerations (m/s^2, downward) of the PM and the target, eqs. (1) and (4).

    ``k``: the plant constants (``PLANT``); ``f_dist*`` are disturbance forces, N, downward.
    """
    g, c4, c5, c45 = k[P_G], k[P_C4], k[P_C5], k[P_C45]
    r1, r2, m1, m2, d_min = k[P_R1], k[P_R2], k[P_M1], k[P_M2], k[P_D_MIN]
    f1 = coil_force(c4, current, z1 - r1, d_min)
    if not with_target:
        return g + (f1 + f_dist1) / m1, 0.0
    f2 = coil_force(c5, current, z2 - r2, d_min)
    f = pm_target_force(z1, z2, r1, r2, c45, d_min)
    return g + (f1 - f + f_dist1) / m1, g + (f2 + f + f_dist2) / m2


@njit(cache=True, nogil=True)
def _resolve_contacts(x, v, with_target, k):
    """Inelastic stops: the PM at the EM face (z = 0), the target on its stand and against the
    PM. A body held by a stop does not yield; otherwise the overlap is shared by mass.
    x = [z1, z2] (m), v = [v1, v2] (m/s), in place."""
    r1, r2, m1, m2, stand = k[P_R1], k[P_R2], k[P_M1], k[P_M2], k[P_STAND]
    if x[PM] < r1:
        x[PM] = r1
        if v[PM] < 0.0:
            v[PM] = 0.0
    if not with_target:
        return
    if x[TARGET] > stand:
        x[TARGET] = stand
        if v[TARGET] > 0.0:
            v[TARGET] = 0.0
    overlap = (x[PM] + r1 + r2) - x[TARGET]
    if overlap > 0.0:
        pm_held = x[PM] <= r1
        target_held = x[TARGET] >= stand
        share_pm = 0.0 if pm_held else (1.0 if target_held else m2 / (m1 + m2))
        x[PM] -= overlap * share_pm
        x[TARGET] += overlap * (1.0 - share_pm)
        if x[PM] < r1:  # the PM's share would push it through the face: the target takes the rest
            x[TARGET] += r1 - x[PM]
            x[PM] = r1
            pm_held = True
        elif x[TARGET] > stand:  # the target's share would push it through its stand: the PM takes the rest
            x[PM] -= x[TARGET] - stand
            x[TARGET] = stand
            target_held = True
            if v[TARGET] > 0.0:
                v[TARGET] = 0.0
        if v[PM] > v[TARGET]:  # closing: the two move on together (momentum kept unless a stop holds)
            together = 0.0 if pm_held or target_held else (m1 * v[PM] + m2 * v[TARGET]) / (m1 + m2)
            v[PM] = together
            v[TARGET] = together


@njit(cache=True, nogil=True)
def _plant_step(x, v, h, current, with_target, k, dist):
    """One shared-RK4 step of length h (s) of the two bodies, in place, coordinate by coordinate
    (scalars: no allocation in the tick loop)."""
    z1, z2, v1, v2, f1, f2 = x[PM], x[TARGET], v[PM], v[TARGET], dist[PM], dist[TARGET]
    a1, b1 = accelerations(z1, z2, current, with_target, k, f1, f2)
    a2, b2 = accelerations(rk4_position(z1, v1, h, a1, 2), rk4_position(z2, v2, h, b1, 2), current, with_target, k, f1, f2)
    a3, b3 = accelerations(rk4_position(z1, v1, h, a1, 3), rk4_position(z2, v2, h, b1, 3), current, with_target, k, f1, f2)
    a4, b4 = accelerations(rk4_position(z1, v1, h, a2, 4), rk4_position(z2, v2, h, b2, 4), current, with_target, k, f1, f2)
    x[PM], v[PM] = rk4_finish(z1, v1, h, a1, a2, a3, a4)
    x[TARGET], v[TARGET] = rk4_finish(z2, v2, h, b1, b2, b3, b4)


# ------------------------------------------------------------------------- controller (eqs 2, 6)
@njit(cache=True, nogil=True)
def pd_current(with_target, gains, e1, e2, v1, v2):
    """The PD law, demanded coil current in A: eq. (2) (single) or eq. (6) (indirect).

    gains = [i0 (A), K1 (A/m), K2, K3, K4] (``GAINS``); in eq. (6) z* is a length, so K2 is
    dimensionless and K3 in s (see ``INDIRECT``). e = position - reference (m), v: velocities
    (m/s). Used by the tick kernel (with estimated velocities) and by the analysis (with exact ones).
    """
    i0, k1, k2, k3, k4 = gains[G_I0], gains[G_K1], gains[G_K2], gains[G_K3], gains[G_K4]
    if with_target:
        z_star = k2 * (e2 - e1) + k3 * (v2 - v1)  # eq. (6)
        return i0 + k1 * (e1 - z_star) + k4 * v1
    return i0 + k1 * e1 + k2 * v1  # eq. (2)


@njit(cache=True, nogil=True)
def controller_tick(c, zm1, zm2, memory):
    """One period of the digital controller: velocity estimates from the measured positions
    (m) by a backward difference through a first-order low-pass, then the PD law. Updates
    ``memory`` (``MEMORY``: zm1_prev, zm2_prev, v1_est, v2_est) in place; returns the demanded
    current, A."""
    with_target = c[K_MODE] == 1.0
    dt, alpha = c[K_DT], c[K_ALPHA]
    memory[M_V1] = lowpass_step(memory[M_V1], (zm1 - memory[M_ZM1]) / dt, alpha)
    memory[M_V2] = lowpass_step(memory[M_V2], (zm2 - memory[M_ZM2]) / dt, alpha)
    memory[M_ZM1] = zm1
    memory[M_ZM2] = zm2
    gains = c[K_GAINS:K_GAINS + N_GAINS]
    return pd_current(with_target, gains, zm1 - c[K_SP1], zm2 - c[K_SP2], memory[M_V1], memory[M_V2])


# An exception to the 80-line limit (94 lines): split into njit helpers (sensors, amplifier,
# alarms, sample row, drops) the tick loop ran 25-35 % slower (CPU time of rig.advance, 20 000
# ticks: single ~4300x -> ~3000x real time, indirect ~3100x -> ~2200x), also with
# inline="always" or the constants in a NamedTuple; moving only the sample row out cost ~10 %.
@njit(cache=True, nogil=True)  # nogil: experiments may run beside the live twin
def _advance(state, n_ticks, substeps, k, c, dist, noise, out, command):
    """Run n_ticks controller ticks in place on ``state``; write one row of ``out`` per tick.
    Mode external: ``command[A_CURRENT]`` (A) is the amplifier's demand instead of the PD's, which
    still runs on the readings (a shadow: its velocity estimates stay current)."""
    mode = c[K_MODE]
    with_target = mode == 1.0
    external = c[K_EXTERNAL] != 0.0
    dt, sp1, sp2, noise_std, i_max = c[K_DT], c[K_SP1], c[K_SP2], c[K_NOISE], c[K_IMAX]
    r1, r2, stand, pm_max, target_max, tray = k[P_R1], k[P_R2], k[P_STAND], k[P_PM_MAX], k[P_TARGET_MAX], k[P_TRAY]
    nan = np.nan
    h = dt / substeps
    x = state[S_Z1:S_Z2 + 1].copy()
    v = state[S_V1:S_V2 + 1].copy()
    memory = state[S_MEMORY:S_MEMORY + N_MEMORY]
    coil, sensor1, sensor2, off_equilibrium = c[K_COIL], c[K_SENSOR1], c[K_SENSOR2], c[K_OFF_EQUILIBRIUM] != 0.0
    for i in range(n_ticks):
        fault = state[S_FAULT]
        # Laser sensors (eq. 2, 6 inputs), with seeded detection error (drawn even when a sensor
        # has failed: the random stream does not depend on the injections).
        zm1 = x[PM] + noise_std * noise[i, PM]
        zm2 = x[TARGET] + noise_std * noise[i, TARGET]
        if sensor1 != SENSOR_OK:  # held at the controller's last reading, or at the window's edge
            zm1 = memory[M_ZM1] if sensor1 == SENSOR_DROPOUT else pm_max
        if sensor2 != SENSOR_OK:
            zm2 = memory[M_ZM2] if sensor2 == SENSOR_DROPOUT else target_max
        demand = controller_tick(c, zm1, zm2, memory)
        if external:
            demand = command[A_CURRENT]
        current = saturate(demand, 0.0, i_max)
        clamped = current != demand
        if coil != COIL_OK:
            current = 0.0 if coil == COIL_OPEN else i_max
        alarm = 0.0
        if fault != 0.0:
            current = 0.0  # a dropped ball trips the amplifier
        else:
            if clamped:
                alarm = raise_flag(alarm, ALARM_COIL_SATURATED)
            if coil != COIL_OK:
                alarm = raise_flag(alarm, ALARM_COIL_FAILED)
            if sensor1 == SENSOR_DROPOUT or sensor2 == SENSOR_DROPOUT:
                alarm = raise_flag(alarm, ALARM_SENSOR_DROPOUT)
            if zm1 >= pm_max or (with_target and zm2 >= target_max) or sensor1 == SENSOR_SATURATED or sensor2 == SENSOR_SATURATED:
                alarm = raise_flag(alarm, ALARM_SENSOR_AT_RANGE)
            if x[PM] <= r1 + CONTACT_M:
                alarm = raise_flag(alarm, ALARM_PM_AT_FACE)
            if with_target and x[TARGET] - x[PM] <= r1 + r2 + CONTACT_M:
                alarm = raise_flag(alarm, ALARM_PM_ON_TARGET)
            if with_target and x[TARGET] >= stand - CONTACT_M:
                alarm = raise_flag(alarm, ALARM_TARGET_ON_STAND)
            if with_target and off_equilibrium:
                alarm = raise_flag(alarm, ALARM_REFERENCES_NOT_EQUILIBRIUM)
        row = out[i]
        row[C_Z1] = x[PM]
        row[C_V1] = v[PM]
        row[C_ZM1] = zm1
        row[C_SP1] = sp1
        row[C_E1] = x[PM] - sp1
        row[C_GAP_EM] = x[PM] - r1
        row[C_I] = current
        row[C_MODE] = mode
        row[C_FAULT] = fault
        row[C_ALARM] = alarm
        if with_target:
            row[C_Z2] = x[TARGET]
            row[C_V2] = v[TARGET]
            row[C_ZM2] = zm2
            row[C_SP2] = sp2
            row[C_E2] = x[TARGET] - sp2
            row[C_GAP_PT] = (x[TARGET] - r2) - (x[PM] + r1)
        else:
            row[C_Z2] = nan
            row[C_V2] = nan
            row[C_ZM2] = nan
            row[C_SP2] = nan
            row[C_E2] = nan
            row[C_GAP_PT] = nan
        if fault != 0.0:
            continue  # a dropped rig stays where it fell until reset
        for _ in range(substeps):
            _plant_step(x, v, h, current, with_target, k, dist)
            _resolve_contacts(x, v, with_target, k)
        if x[PM] > pm_max:
            state[S_FAULT] = raise_flag(state[S_FAULT], FAULT_PM_DROPPED)
        elif with_target and x[TARGET] > target_max:
            state[S_FAULT] = raise_flag(state[S_FAULT], FAULT_TARGET_DROPPED)
        if state[S_FAULT] != 0.0:
            if has_flag(state[S_FAULT], FAULT_PM_DROPPED):  # to the tray, or onto the target below
                x[PM] = min(tray, x[TARGET] - r1 - r2) if with_target else tray
            if has_flag(state[S_FAULT], FAULT_TARGET_DROPPED):
                x[TARGET] = tray
            v[:] = 0.0
    state[S_Z1:S_Z2 + 1] = x
    state[S_V1:S_V2 + 1] = v
