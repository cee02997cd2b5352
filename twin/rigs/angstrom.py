"""The Angstrom Stage: a 6-DOF platen floating in oil, 12 attract-only actuators, 6 capacitance
probes, squeeze-film damping, feedback linearization.

Ludwick, Trumper, Holmes, "Feedback linearization in a six degree-of-freedom mag-lev stage"
(``shared/seeds/000_40f858af8409de7c.txt``). The geometry, the dampers and the damping matrix
are in ``twin.rigs.angstrom_model``; this module is the rig: plant integration, sensor and
actuator chain, controller, catalog.

Map of the rig
--------------
Pose q = (x, y, z, theta_x, theta_y, theta_z) of the platen (m, rad; z up), velocity V = q'.
Plant: M V' = sum_k C (i_k / g_k)^2 w_k - B(q) V - net weight + disturbance (eqs. 1, 6), the
damping matrix at the instantaneous gaps. Its mechanical time constant is ~16 us, far below the
45 us sensor period: within a controller tick B and the actuator forces are frozen at the pose of
mid-tick (predicted from the tick start's settled velocity B^-1 F) and the 30 sensor periods are
integrated exactly for them (the exponential of the damped mass, from one symmetric
eigendecomposition per tick): stable at any step, exact for the frozen forces, second order in
the motion per tick (tests/test_angstrom.py: within 3e-6 of a Radau reference at the
controller's largest speed).

Chain (Sec. Controller): the six probes sampled at 22.3 kHz by a 16-bit ADC over +-50 um of gap
about their nominal 100 um (1.53 nm per code) with white noise (``params.probe_noise_std_m``,
which dithers the ADC); a 100-tap FIR low-pass and decimation by 30 (only the outputs kept are
computed) to the 743.3 Hz controller; its output one tick later through a 12-bit DAC (+-10 V) to
transconductance amplifiers of +-``current_limit_a`` (the actuators pull, so only 0..limit is used).

Controller (eqs. 9-10, Fig. 6): the pose estimated from the probes (the model's nominal null
gaps), desired velocities V_d per axis, F_d = B_hat(q_hat) V_d + the net weight, allocated to the
six opposing actuator pairs (each pair preloaded: F+ = p + u/2, F- = p - u/2, so that eq. 10's
square root stays away from zero), and i = g_hat sqrt(F / C_hat) (eq. 10). Modes: ``position``
(V_d = 2 pi f_bw (e + 2 pi f_i integral e) per axis: P, or PI with f_i > 0), ``velocity``
(V_d = the setpoint velocities, open loop) and ``auto`` (the paper's: constant scan velocity
towards the target while an axis's error exceeds 100 nm, position control below; each axis's
sub-mode is a channel), ``external`` (``twin.external``: an external controller gets the six
FIR-decimated probe gaps measured/c1..c6 the controller reads and answers the twelve currents,
which go through the same DAC, 0..limit amplifiers, touchdown trip and injected actuator failures;
position control runs alongside as a shadow and takes over bumplessly if it is lost).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numba import njit

from twin.analysis import complex_step_jacobian
from twin.blocks import fir_decimator_taps, fir_output, fir_push, quantize, raise_flag
from twin.catalog import ChannelSpec, FlagSpec, ModeSpec, RigInfo, SettingSpec, injection
from twin.commands import Settings
from twin.errors import ConflictError
from twin.external import CONTROLLER_LATE, CONTROLLER_LOST, ExternalSpec
from twin.layout import Layout
from twin.rig import ControllerModel, FaultScenario, OperatingPoint, Rig
from twin.rigs import angstrom_model as model

AXES = ("x", "y", "z", "theta_x", "theta_y", "theta_z")
RATES = ("v_x", "v_y", "v_z", "w_x", "w_y", "w_z")
ANGULAR = {"theta_x", "theta_y", "theta_z", "w_x", "w_y", "w_z"}
SENSOR_RATE_HZ = 22_300.0
"""Each probe channel is sampled at 22.3 kHz (Sec. Controller)."""
DECIMATION = 30
FIR_TAPS = 100
TICK_RATE_HZ = SENSOR_RATE_HZ / DECIMATION
"""~743.3 Hz: 'about 744 Hz' (Sec. Controller)."""
ADC_BITS, DAC_BITS = 16, 12
PROBE_RANGE_M = 50e-6
"""Choice: the probes' ADC spans +-50 um of gap about the nominal 100 um (the +-50 um travel),
so one 16-bit code is 100 um / 65536 = 1.53 nm: larger than the 0.5 nm steps and the 0.05 nm
noise the paper reports. What resolves them: the probe noise (4 nm rms) dithers the ADC, the
FIR averages ~37 samples of it, and the position loop (5 Hz) and the paper's 1 Hz measurement
filter average further (tests/test_angstrom.py)."""
TOUCHDOWN_GAP_M = 5e-6
"""Choice: a film thinner than 5 um is a touchdown (the platen meets the frame)."""
AUTO_ENTER_M, AUTO_LEAVE_M = 100e-9, 200e-9
"""auto: an axis goes to position control below 100 nm of error (the paper) and back to the
constant-velocity scan above 200 nm (a choice: hysteresis, so that noise cannot chatter it)."""
AUTO_ANGLE_PER_M = 1e-3 / 50e-6
"""auto's thresholds for the rotations: the linear ones scaled by the travel ratio (rad per m)."""

# Null-gap error patterns (the unit patterns the two mismatch params scale): a fixed, documented
# spread of signs, like the paper's manufacturing errors (Fig. 8).
ACTUATOR_ERROR_PATTERN = np.array([1.0, -0.5, 1.0, 0.5, -1.0, -1.0, 0.5, -1.0, 1.0, -0.5, 1.0, 0.5])
PROBE_ERROR_PATTERN = np.array([0.5, 1.0, -0.5, -1.0, 0.5, 1.0])

S = Layout((
    *AXES, *RATES, *(f"fir_{k}" for k in range(FIR_TAPS * 6)),
    *(f"integral_{a}" for a in AXES), *(f"submode_{a}" for a in AXES), *(f"vd_{a}" for a in AXES), "last_mode", "fault",
))
S_POSE, S_VEL, S_FIR, S_INT, S_SUB, S_VD, S_LAST_MODE, S_FAULT = 0, 6, 12, S.integral_x, S.submode_x, S.vd_x, S.last_mode, S.fault
C = Layout((
    *(f"position/{a}" if a not in ANGULAR else f"angle/{a}" for a in AXES),
    *(f"velocity/{a}" for a in AXES[:3]), *(f"rate/{a}" for a in AXES[3:]),
    *(f"measured/c{k}" for k in range(1, 7)),
    *(f"setpoint/{a}" for a in AXES), *(f"error/{a}" for a in AXES),
    *(f"setpoint/{v}" for v in RATES), *(f"error/{v}" for v in RATES),
    *(f"current/a{k}" for k in range(1, 13)),
    *(f"submode/{a}" for a in AXES),
    "mode", "fault", "alarm",
))
C_POSE, C_VEL, C_PROBE, C_SP, C_ERR, C_SPV, C_ERRV, C_I, C_SUB = (
    0, 6, C.measured_c1, C.setpoint_x, C.error_x, C.setpoint_v_x, C.error_v_x, C.current_a1, C.submode_x,
)
C_MODE, C_FAULT, C_ALARM = C.mode, C.fault, C.alarm
MODE_POSITION, MODE_VELOCITY, MODE_AUTO, MODE_EXTERNAL = 0.0, 1.0, 2.0, 3.0
SUB_VELOCITY, SUB_POSITION = 0.0, 1.0
FAULT_TOUCHDOWN = 1
ALARM_CURRENT_LIMITED, ALARM_PROBE_AT_RANGE, ALARM_ACTUATOR_FAILED, ALARM_SENSOR_DROPOUT = 1, 2, 4, 8
# Scalars (AngstromRig.prepare), then the injections: whether any actuator and any probe failed,
# each actuator's state (12), each probe's (6); then whether the currents come from outside.
K_MODE, K_H, K_DT, K_NOISE, K_ADC_LSB, K_DAC_LSB, K_IMAX, K_PRELOAD, K_C_HAT, K_WEIGHT, K_WEIGHT_TRUE, K_ADC_ON = range(12)
K_ANY_ACTUATOR, K_ANY_PROBE, K_ACTUATOR = 12, 13, 14
K_PROBE = K_ACTUATOR + 12
K_EXTERNAL = K_PROBE + 6
N_SCALARS = K_EXTERNAL + 1
ACTUATOR_OK, ACTUATOR_OPEN, ACTUATOR_AT_LIMIT = 0.0, 1.0, 2.0
PROBE_OK, PROBE_DROPOUT, PROBE_SATURATED = 0.0, 1.0, 2.0
# Per-axis table rows.
R_SP, R_SPV, R_KP, R_KI, R_ENTER, R_LEAVE, R_SCAN, R_VMAX = range(8)
PROBE_GAP = model.PROBE_GAP_M
NO_COMMAND = np.zeros(12)
"""The external command passed outside mode external (unused there)."""


# ------------------------------------------------------------------------------------ plant
@njit(cache=True, nogil=True)
def _rotation(theta, out):
    cx, sx = math.cos(theta[0]), math.sin(theta[0])
    cy, sy = math.cos(theta[1]), math.sin(theta[1])
    cz, sz = math.cos(theta[2]), math.sin(theta[2])
    out[0, 0] = cz * cy
    out[0, 1] = cz * sy * sx - sz * cx
    out[0, 2] = cz * sy * cx + sz * sx
    out[1, 0] = sz * cy
    out[1, 1] = sz * sy * sx + cz * cx
    out[1, 2] = sz * sy * cx - cz * sx
    out[2, 0] = -sy
    out[2, 1] = cy * sx
    out[2, 2] = cy * cx


@njit(cache=True, nogil=True)
def _geometry(pose, points, normals, null_gaps, rot, gaps, w):
    """Gaps (18) and wrench directions (18, 6) at ``pose`` (as ``angstrom_model.gaps`` and
    ``wrench_directions``)."""
    _rotation(pose[3:6], rot)
    for k in range(points.shape[0]):
        px, py, pz = points[k, 0], points[k, 1], points[k, 2]
        ax = rot[0, 0] * px + rot[0, 1] * py + rot[0, 2] * pz  # the arm R p
        ay = rot[1, 0] * px + rot[1, 1] * py + rot[1, 2] * pz
        az = rot[2, 0] * px + rot[2, 1] * py + rot[2, 2] * pz
        n0, n1, n2 = normals[k, 0], normals[k, 1], normals[k, 2]
        gaps[k] = null_gaps[k] - (n0 * (pose[0] + ax - px) + n1 * (pose[1] + ay - py) + n2 * (pose[2] + az - pz))
        w[k, 0], w[k, 1], w[k, 2] = n0, n1, n2
        w[k, 3] = ay * n2 - az * n1
        w[k, 4] = az * n0 - ax * n2
        w[k, 5] = ax * n1 - ay * n0


@njit(cache=True, nogil=True)
def _damping(gaps, w, constants, out):
    """B = sum_k b_k / g_k^3 w_k w_k^T over the given elements."""
    out[:, :] = 0.0
    for k in range(gaps.shape[0]):
        c = constants[k] / gaps[k] ** 3
        for i in range(6):
            for j in range(i, 6):
                out[i, j] += c * w[k, i] * w[k, j]
    for i in range(6):
        for j in range(i):
            out[i, j] = out[j, i]


@njit(cache=True, nogil=True)
def _exact_step_matrices(b, mass, h, phi, psi, settle):
    """For M V' = F - B V with B, F frozen: V(h) = Phi V + (I - Phi) V_inf, q(h) = q + h V_inf +
    Psi (V - V_inf), V_inf = B^-1 F; from S = M^-1/2 B M^-1/2 = Q L Q^T. ``settle`` = B^-1."""
    root = np.sqrt(mass)
    s = np.empty((6, 6))
    for i in range(6):
        for j in range(6):
            s[i, j] = b[i, j] / (root[i] * root[j])
    lam, q = np.linalg.eigh(s)
    decay = np.exp(-lam * h)
    for i in range(6):
        for j in range(6):
            p, r, t = 0.0, 0.0, 0.0
            for k in range(6):
                qq = q[i, k] * q[j, k]
                p += qq * decay[k]
                r += qq * (1.0 - decay[k]) / lam[k]
                t += qq / lam[k]
            phi[i, j] = p * root[j] / root[i]
            psi[i, j] = r * root[j] / root[i]
            settle[i, j] = t / (root[i] * root[j])


@njit(cache=True, nogil=True)
def _loads(pose, currents, disturbance, weight, gaps, w, constants, b, force):
    """At ``pose`` (its gaps and wrench directions given): the damping matrix into ``b`` and the
    actuators' pull minus the net weight plus the disturbance into ``force``."""
    _damping(gaps, w, constants, b)
    actuator_wrench(currents, gaps, w, model.FORCE_CONSTANT_N_M2_A2, force)
    force[2] -= weight
    for j in range(6):
        force[j] += disturbance[j]


@njit(cache=True, nogil=True)
def actuator_wrench(currents, gaps, w, c_force, out):
    """sum_k C (i_k / g_k)^2 w_k over the 12 actuators (eq. 1), into ``out`` (6)."""
    out[:] = 0.0
    for k in range(12):
        f = c_force * (currents[k] / gaps[k]) ** 2
        for j in range(6):
            out[j] += f * w[k, j]


# ------------------------------------------------------------------------------- controller
@njit(cache=True, nogil=True)
def desired_velocities(pose_hat, scalars, table, state, vd):
    """V_d per axis by mode (into ``vd``), updating the integrators, sub-modes and last V_d held
    in ``state`` (the full simulator state)."""
    mode, dt = scalars[K_MODE], scalars[K_DT]
    for a in range(6):
        e = table[R_SP, a] - pose_hat[a]
        kp, ki = table[R_KP, a], table[R_KI, a]
        if mode == MODE_VELOCITY:
            vd[a] = table[R_SPV, a]
            state[S_SUB + a] = SUB_VELOCITY
            state[S_VD + a] = vd[a]
            continue
        sub = SUB_POSITION
        if mode == MODE_AUTO:
            sub = state[S_SUB + a]
            if sub == SUB_POSITION and abs(e) > table[R_LEAVE, a]:
                sub = SUB_VELOCITY
            elif sub == SUB_VELOCITY and abs(e) < table[R_ENTER, a]:
                sub = SUB_POSITION
                if ki > 0.0:  # bumpless: the integrator takes up the scan velocity
                    state[S_INT + a] = (state[S_VD + a] / kp - e) / ki
        if sub == SUB_VELOCITY:
            vd[a] = table[R_SCAN, a] * (1.0 if e > 0 else -1.0)
        else:
            vd[a] = kp * (e + ki * state[S_INT + a])
            if ki > 0.0:
                state[S_INT + a] += e * dt
        vmax = table[R_VMAX, a]
        vd[a] = min(max(vd[a], -vmax), vmax)
        state[S_SUB + a] = sub
        state[S_VD + a] = vd[a]


@njit(cache=True, nogil=True)
def linearizing_currents(pose_hat, vd, scalars, points, normals, model_null, constants, pair_map, pair_elements, ideal,
                         out, rot, gaps, w, b):
    """Eqs. (9)-(10): F_d = B_hat(q_hat) V_d + the net weight, the six pairs' net forces
    u = P^-1 F_d, each pair preloaded (F+ = p + u/2, F- = p - u/2, clipped at 0), then
    i = g_hat sqrt(F / C_hat) with the model's gaps at q_hat, and the DAC (``ideal``: not
    quantized). A pair asked for more than twice its preload lets its other side go to zero (the
    force is still exact). Returns whether a current is at the amplifier's limit (its demand
    beyond it, or the DAC's code at it)."""
    _geometry(pose_hat, points, normals, model_null, rot, gaps, w)
    _damping(gaps, w, constants, b)
    force = np.zeros(6)
    for i in range(6):
        for j in range(6):
            force[i] += b[i, j] * vd[j]
    force[2] += scalars[K_WEIGHT]
    preload, c_hat, i_max = scalars[K_PRELOAD], scalars[K_C_HAT], scalars[K_IMAX]
    lsb = 0.0 if ideal else scalars[K_DAC_LSB]
    clipped = False
    for p in range(6):
        u = 0.0
        for j in range(6):
            u += pair_map[p, j] * force[j]
        plus, minus = preload + 0.5 * u, preload - 0.5 * u
        if minus < 0.0:  # beyond the preload one side lets go: the pair's force is still u
            plus, minus = u, 0.0
        elif plus < 0.0:
            plus, minus = 0.0, -u
        for k, f in ((pair_elements[p, 0], plus), (pair_elements[p, 1], minus)):
            demand = gaps[k] * math.sqrt(f / c_hat)
            out[k] = quantize(demand, lsb, 0.0, i_max)
            clipped = clipped or out[k] >= i_max  # beyond the limit, or rounded up to it by the DAC
    return clipped


@njit(cache=True, nogil=True)
def probe_filter_outputs(state, taps, out):
    """The FIR's output per probe channel over its history in ``state`` (newest first)."""
    n = taps.shape[0]
    for c in range(6):
        out[c] = fir_output(state[S_FIR + c * n:S_FIR + (c + 1) * n], taps)


@njit(cache=True, nogil=True)  # nogil: experiments may run beside the live twin
def _advance(state, n_ticks, scalars, table, true_null, points, normals, constants, model_null, mass, pose_map,
             probe_offset, pair_map, pair_elements, taps, disturbance, noise, ideal, out, command):
    """Run n_ticks controller ticks in place on ``state``; write one row of ``out`` per tick.
    Mode external: ``command`` (12 currents, A) goes through the DAC and the amplifiers' 0..limit
    instead of the linearizing currents, which position control still computes (a shadow: its
    integrators stay current)."""
    mode, h, noise_std = scalars[K_MODE], scalars[K_H], scalars[K_NOISE]
    external = scalars[K_EXTERNAL] != 0.0
    dac_lsb = 0.0 if ideal else scalars[K_DAC_LSB]
    shadow = np.empty(12)
    adc_lsb = 0.0 if ideal or scalars[K_ADC_ON] == 0.0 else scalars[K_ADC_LSB]
    n_taps = taps.shape[0]
    rot = np.empty((3, 3))
    gaps, w = np.empty(18), np.empty((18, 6))
    m_gaps, m_w, b, m_b = np.empty(18), np.empty((18, 6)), np.empty((6, 6)), np.empty((6, 6))
    phi, psi, settle = np.empty((6, 6)), np.empty((6, 6)), np.empty((6, 6))
    readings, pose_hat, vd, currents, force = np.empty(6), np.empty(6), np.empty(6), np.empty(12), np.empty(6)
    v_inf, dv, q0, q_mid = np.empty(6), np.empty(6), np.empty(6), np.empty(6)
    mid_gaps, mid_w = np.empty(18), np.empty((18, 6))
    fresh = np.empty((6, DECIMATION))
    any_actuator, any_probe, i_max = scalars[K_ANY_ACTUATOR] != 0.0, scalars[K_ANY_PROBE] != 0.0, scalars[K_IMAX]
    q = state[S_POSE:S_POSE + 6]
    v = state[S_VEL:S_VEL + 6]
    nan = np.nan
    _geometry(q, points, normals, true_null, rot, gaps, w)  # then kept from each tick's end
    for i in range(n_ticks):
        fault = state[S_FAULT]
        probe_filter_outputs(state, taps, readings)
        for r in range(6):
            acc = 0.0
            for j in range(6):
                acc += pose_map[r, j] * (probe_offset[j] - readings[j])
            pose_hat[r] = acc
        alarm = 0.0
        if fault != 0.0:
            currents[:] = 0.0
            vd[:] = 0.0
        else:
            desired_velocities(pose_hat, scalars, table, state, vd)
            own = shadow if external else currents
            if linearizing_currents(pose_hat, vd, scalars, points, normals, model_null, constants, pair_map, pair_elements,
                                    ideal, own, rot, m_gaps, m_w, m_b) and not external:
                alarm = raise_flag(alarm, ALARM_CURRENT_LIMITED)
            if external:  # the same DAC and amplifiers; a demand outside 0..limit is clipped
                for k in range(12):
                    currents[k] = quantize(command[k], dac_lsb, 0.0, i_max)
                    if currents[k] >= i_max or command[k] < 0.0:
                        alarm = raise_flag(alarm, ALARM_CURRENT_LIMITED)
            if any_actuator:  # an open coil carries no current, a stuck amplifier gives its limit
                alarm = raise_flag(alarm, ALARM_ACTUATOR_FAILED)
                for k in range(12):
                    failure = scalars[K_ACTUATOR + k]
                    if failure == ACTUATOR_OPEN:
                        currents[k] = 0.0
                    elif failure == ACTUATOR_AT_LIMIT:
                        currents[k] = i_max
        row = out[i]
        row[C_POSE:C_POSE + 6] = q
        row[C_VEL:C_VEL + 6] = v
        for c in range(6):
            row[C_PROBE + c] = PROBE_GAP + readings[c]
        position_mode = mode != MODE_VELOCITY
        for a in range(6):
            row[C_SP + a] = table[R_SP, a] if position_mode else nan
            row[C_ERR + a] = q[a] - table[R_SP, a] if position_mode else nan
            row[C_SPV + a] = nan if position_mode else table[R_SPV, a]
            row[C_ERRV + a] = nan if position_mode else v[a] - table[R_SPV, a]
            row[C_SUB + a] = state[S_SUB + a]
        row[C_I:C_I + 12] = currents
        row[C_MODE] = mode
        row[C_FAULT] = fault
        # The plant over the tick: B and the forces frozen at the pose of mid-tick (predicted
        # from the start's settled velocity), the 30 sensor periods integrated exactly for them.
        _loads(q, currents, disturbance, scalars[K_WEIGHT_TRUE], gaps, w, constants, b, force)
        v_inf[:] = np.linalg.solve(b, force)
        for r in range(6):
            q0[r] = q[r]
            q_mid[r] = q[r] + 0.5 * DECIMATION * h * v_inf[r]
        _geometry(q_mid, points, normals, true_null, rot, mid_gaps, mid_w)
        _loads(q_mid, currents, disturbance, scalars[K_WEIGHT_TRUE], mid_gaps, mid_w, constants, b, force)
        _exact_step_matrices(b, mass, h, phi, psi, settle)
        for r in range(6):
            acc = 0.0
            for j in range(6):
                acc += settle[r, j] * force[j]
            v_inf[r] = acc
        for j in range(DECIMATION):
            for c in range(6):  # the probes at this sample (their geometry linear within the tick)
                g = gaps[12 + c]
                for a in range(6):
                    g -= w[12 + c, a] * (q[a] - q0[a])
                value = g - PROBE_GAP + noise_std * noise[i, j * 6 + c]
                if any_probe and scalars[K_PROBE + c] != PROBE_OK:
                    if scalars[K_PROBE + c] == PROBE_DROPOUT:  # the ADC keeps its last sample
                        alarm = raise_flag(alarm, ALARM_SENSOR_DROPOUT)
                        fresh[c, j] = fresh[c, j - 1] if j else state[S_FIR + c * n_taps]
                        continue
                    value = PROBE_RANGE_M  # saturated: the far end of the ADC's range
                if abs(value) >= PROBE_RANGE_M:
                    alarm = raise_flag(alarm, ALARM_PROBE_AT_RANGE)
                fresh[c, j] = quantize(value, adc_lsb, -PROBE_RANGE_M, PROBE_RANGE_M)
            for r in range(6):
                dv[r] = v[r] - v_inf[r]
            for r in range(6):
                dq, dvel = 0.0, 0.0
                for a in range(6):
                    dq += psi[r, a] * dv[a]
                    dvel += phi[r, a] * dv[a]
                q[r] += h * v_inf[r] + dq
                v[r] = v_inf[r] + dvel
        for c in range(6):  # the tick's samples into each probe's history
            fir_push(state[S_FIR + c * n_taps:S_FIR + (c + 1) * n_taps], fresh[c])
        _geometry(q, points, normals, true_null, rot, gaps, w)
        if fault == 0.0 and gaps.min() < TOUCHDOWN_GAP_M:
            fault = raise_flag(fault, FAULT_TOUCHDOWN)
        if fault != 0.0:
            v[:] = 0.0  # touched down: the platen rests on the frame
        state[S_FAULT] = fault
        state[S_LAST_MODE] = mode
        row[C_ALARM] = alarm


# ------------------------------------------------------------------------------------- catalog
NM, UM, URAD = 1e-9, 1e-6, 1e-6
TRAVEL_M = 50e-6
"""+-50 um per axis: the paper's 100 um cube."""
TRAVEL_RAD = 300 * URAD
"""Choice: +-300 urad, so that a full rotation with a full translation leaves every film open
(50 um + 85 mm x 300 urad < 100 um)."""
VMAX_M_S, VMAX_RAD_S = 100 * UM, 2e-3
"""Choice: the largest V_d the controller asks for (100 um/s; 2 mrad/s), so that a large
position error does not command forces beyond the actuators' low-current region."""


def _display(axis: str) -> tuple[str, str]:
    return ("rad", "µrad") if axis in ANGULAR else ("m", "µm")


def _position_setpoints() -> tuple[SettingSpec, ...]:
    out = []
    for a in AXES:
        limit = TRAVEL_RAD if a in ANGULAR else TRAVEL_M
        unit, _ = _display(a)
        display, step = ("µrad", 1e-9) if a in ANGULAR else ("nm", 0.1 * NM)
        out.append(SettingSpec(a, unit, -limit, limit, 0.0, f"{a} target; +-{limit * 1e6:g} {'urad' if a in ANGULAR else 'um'} travel", display=display, resolution=step))
    return tuple(out)


def _velocity_setpoints() -> tuple[SettingSpec, ...]:
    out = []
    for v in RATES:
        angular = v in ANGULAR
        limit = VMAX_RAD_S / 4 if angular else 50e-6
        unit, display = ("rad/s", "µrad/s") if angular else ("m/s", "µm/s")
        out.append(SettingSpec(v, unit, -limit, limit, 0.0, f"commanded {'rate' if angular else 'velocity'} {v} (open loop: eq. 9 alone)", display=display, resolution=1e-9 if angular else 1e-9))
    return tuple(out)


def _position_gains() -> tuple[SettingSpec, ...]:
    out = []
    for a in AXES:
        out.append(SettingSpec(f"bandwidth_{a}", "Hz", 0.1, 50.0, 5.0, f"{a} loop bandwidth: V_d = 2 pi f e on the linearized 1/s plant (Fig. 9: 5 Hz)", resolution=0.01))
    for a in AXES:
        out.append(SettingSpec(f"integral_{a}", "Hz", 0.0, 5.0, 0.0, f"{a} integral corner: V_d = 2 pi f_bw (e + 2 pi f_i int e); 0: P only ('a proportional controller is sufficient')", resolution=0.01))
    out.append(SettingSpec("scan_speed", "m/s", 0.1 * UM, VMAX_M_S, 2 * UM, "auto: the constant scan velocity towards the target (Fig. 7: 2 um/s); rotations at its travel-scaled equivalent", display="µm/s", resolution=1e-9))
    return tuple(out)


POSITION = ModeSpec(
    "position",
    "Closed-loop position control per axis on the feedback-linearized 1/s plant (P, or PI with integral_* > 0).",
    _position_setpoints(), _position_gains(),
    absent=tuple(f"setpoint/{v}" for v in RATES) + tuple(f"error/{v}" for v in RATES),
)
AUTO = ModeSpec(
    "auto",
    "The paper's scheme: an axis whose error exceeds 100 nm moves at the scan speed towards its target; "
    "below, position control (back to scanning above 200 nm). Each axis's sub-mode is the channel submode/<axis>.",
    POSITION.setpoints, POSITION.gains, shares="position", absent=POSITION.absent,
)
EXTERNAL = ModeSpec(
    "external",
    "An external controller (twin.external): each tick it gets the six probe gaps measured/c1..c6 as the "
    "controller reads them (22.3 kHz, 16-bit ADC, FIR, decimated by 30) and answers the twelve actuator "
    "currents, through the 12-bit DAC and the 0..limit amplifiers. Position control runs alongside with "
    "its targets and gains and takes over if the controller is lost.",
    POSITION.setpoints, POSITION.gains, shares="position", absent=POSITION.absent,
)
VELOCITY = ModeSpec(
    "velocity",
    "Open-loop constant velocity per axis (Fig. 7): F_d = B_hat V_d, its accuracy that of the model.",
    _velocity_setpoints(), (),
    absent=tuple(f"setpoint/{a}" for a in AXES) + tuple(f"error/{a}" for a in AXES),
)

CHANNELS = (
    *(ChannelSpec(f"position/{a}", "m", f"platen {a} from the nominal pose", display="nm") for a in AXES[:3]),
    *(ChannelSpec(f"angle/{a}", "rad", f"platen rotation {a}", display="µrad") for a in AXES[3:]),
    *(ChannelSpec(f"velocity/{a}", "m/s", f"platen velocity along {a}", display="µm/s") for a in AXES[:3]),
    *(ChannelSpec(f"rate/{a}", "rad/s", f"platen rate about {a[-1]}", display="µrad/s") for a in AXES[3:]),
    *(ChannelSpec(f"measured/c{k}", "m", f"probe c{k} gap, decimated (16-bit ADC, FIR, /30), as the controller reads it", display="µm") for k in range(1, 7)),
    *(ChannelSpec(f"setpoint/{a}", _display(a)[0], f"{a} target (position, auto)", display="µrad" if a in ANGULAR else "nm") for a in AXES),
    *(ChannelSpec(f"error/{a}", _display(a)[0], f"{a} minus its target (position, auto)", display="µrad" if a in ANGULAR else "nm") for a in AXES),
    *(ChannelSpec(f"setpoint/{v}", "rad/s" if v in ANGULAR else "m/s", f"commanded {v} (velocity mode)", display="µrad/s" if v in ANGULAR else "µm/s") for v in RATES),
    *(ChannelSpec(f"error/{v}", "rad/s" if v in ANGULAR else "m/s", f"{v}: the platen's minus the commanded (velocity mode)", display="µrad/s" if v in ANGULAR else "µm/s") for v in RATES),
    *(ChannelSpec(f"current/a{k}", "A", f"actuator a{k} coil current (after the 12-bit DAC and the amplifier)", display="mA") for k in range(1, 13)),
    *(ChannelSpec(f"submode/{a}", "1", f"{a}: 0 constant velocity, 1 position control", levels=("velocity", "position")) for a in AXES),
    ChannelSpec("mode", "1", "controller mode index: 0 position, 1 velocity, 2 auto, 3 external"),
    ChannelSpec("fault", "1", "latched fault bits: 1 touchdown (RigInfo.faults)"),
    ChannelSpec("alarm", "1", "alarm bits: 1 a current clipped at the amplifier's limit, 2 a probe at the end of its ADC range, "
                "4 an actuator failed, 8 a probe dropped out (RigInfo.alarms)"),
)
assert len(CHANNELS) == len(C)

PARAMS = (
    SettingSpec("sensor_noise", "1", 0, 1, 1, "probe noise on/off", kind="bool"),
    SettingSpec(
        "probe_noise_std_m", "m", 0.0, 50 * NM, 4.2 * NM,
        "Choice, derived from the paper's result: white noise of 4.2 nm rms per 22.3 kHz sample (0.040 nm/sqrt(Hz)) "
        "puts an axis read by one probe (y), through a 1 Hz filter and the 5 Hz loop, at 0.046 nm rms, the paper's "
        "'about 0.05 nm' (x, read by two probes, 0.033 nm; z by three, 0.027 nm)",
        display="nm", resolution=0.1 * NM,
    ),
    SettingSpec("current_limit_a", "A", 0.1, 2.0, 1.0, "Choice: amplifiers of 0..1 A, the low-current region of eq. (1) ('less than about 1 A')"),
    SettingSpec("preload_n", "N", 0.05, 2.0, 0.25, "Choice: every actuator pair pulls with at least this force, so that eq. (10)'s square root stays smooth ('normal operating forces are less than 1 N')", display="mN", resolution=1e-4),
    SettingSpec("actuator_null_gap_error_m", "m", -30 * UM, 30 * UM, 0.0, "model mismatch: the true actuator null gaps are 300 um + this x a fixed pattern of +-1, +-0.5 (the model keeps 300 um)", display="µm", resolution=0.01 * UM),
    SettingSpec("probe_null_gap_error_m", "m", -20 * UM, 20 * UM, 0.0, "model mismatch: the true probe null gaps are 100 um + this x a fixed pattern (the model keeps 100 um)", display="µm", resolution=0.01 * UM),
)

DISTURBANCES = (
    # Up to 50 N and 2.5 N m: beyond what the loop holds (its V_d cap limits the controller's force
    # to B_hat V_d, ~13 N along x at the nominal pose; an actuator gives ~28 N at 1 A), so that a
    # disturbance can push the platen off its probes' range (alarm probe_at_range) or down.
    *(SettingSpec(f"force/{a}", "N", -50.0, 50.0, 0.01, f"external force along {a}", display="mN", resolution=1e-5) for a in AXES[:3]),
    *(SettingSpec(f"torque/{a}", "N m", -2.5, 2.5, 1e-3, f"external torque about {a[-1]}", display="mN m", resolution=1e-6) for a in AXES[3:]),
)
INJECTIONS = (
    *(injection(f"actuator_{k}_open", f"actuator a{k} open", f"actuator a{k}'s coil open: its current stays at 0 A whatever the demand", "actuator_failed") for k in range(1, 13)),
    *(injection(f"actuator_{k}_stuck_at_limit", f"actuator a{k} stuck at its limit", f"actuator a{k}'s amplifier stuck at params.current_limit_a", "actuator_failed") for k in range(1, 13)),
    *(injection(f"probe_{k}_dropout", f"probe c{k} dropout", f"probe c{k} loses its signal: the ADC keeps its last sample", "sensor_dropout") for k in range(1, 7)),
    *(injection(f"probe_{k}_saturated", f"probe c{k} saturated", f"probe c{k} reads the far end of its +-50 um ADC range", "probe_at_range") for k in range(1, 7)),
)

INFO = RigInfo(
    name="angstrom",
    title="Angstrom Stage: 6-DOF platen in oil, 12 actuators, 6 capacitance probes",
    description=(
        "MIT's Angstrom Stage: an aluminium platen floating in fluorosilicone oil, held and moved by twelve "
        "attract-only electromagnets; squeeze films of 100-300 um damp it to a ~16 us time constant. A feedback "
        "linearization (damping model, eq. 10) turns it into six decoupled integrators; 22.3 kHz probes, 743 Hz control."
    ),
    source="Ludwick, Trumper, Holmes: Feedback Linearization in a Six Degree-of-Freedom Mag-Lev Stage",
    tick_rate_hz=TICK_RATE_HZ,
    channels=CHANNELS,
    modes=(POSITION, VELOCITY, AUTO, EXTERNAL),
    params=PARAMS,
    disturbances=DISTURBANCES,
    injections=INJECTIONS,
    faults=(FlagSpec("touchdown", "touchdown: a film closed below 5 um, the platen rests on the frame; amplifiers off"), CONTROLLER_LOST),
    alarms=(
        FlagSpec("current_limited", "a current at the amplifier's limit: the demanded force needs more (clipped)"),
        FlagSpec("probe_at_range", "a probe reading at the end of its +-50 um ADC range"),
        FlagSpec("actuator_failed", "an actuator's current does not follow its demand: the coil open or its amplifier stuck at the limit"),
        FlagSpec("sensor_dropout", "a probe lost its signal: the ADC keeps its last sample"),
        CONTROLLER_LATE,
    ),
    max_speed=20.0,
)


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
        self._constants = model.damping_constants()
        self._nominal = model.nominal_gaps()
        self._mass = np.diag(model.mass_matrix()).copy()
        w0 = model.wrench_directions(np.zeros(6))
        self._pose_map = np.linalg.inv(w0[12:])  # q = W_c^-1 (g0 - g)
        self._pair_elements = np.array(model.ACTUATOR_PAIRS, dtype=np.int64)
        self._pair_map = np.linalg.inv(w0[self._pair_elements[:, 0]].T)  # F = P u, P's columns the pulling sides
        self._taps = fir_decimator_taps(FIR_TAPS, DECIMATION)  # symmetric: newest-first as it is

    # ------------------------------------------------------------------------------ settings
    def true_null_gaps(self, params) -> np.ndarray:
        """The plant's null gaps (m): nominal plus the mismatch params times their patterns."""
        return self._nominal + np.concatenate([
            params["actuator_null_gap_error_m"] * ACTUATOR_ERROR_PATTERN, params["probe_null_gap_error_m"] * PROBE_ERROR_PATTERN,
        ])

    def prepare(self, settings: Settings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(scalars, per-axis table, true null gaps) for the kernel, once per settings."""
        par = settings.active_params
        mode = float(self.info.mode_names.index(settings.mode))
        i_max = par["current_limit_a"]
        scalars = np.zeros(N_SCALARS)
        scalars[K_MODE], scalars[K_H], scalars[K_DT] = mode, 1.0 / SENSOR_RATE_HZ, 1.0 / TICK_RATE_HZ
        scalars[K_NOISE] = par["probe_noise_std_m"] * par["sensor_noise"]
        scalars[K_ADC_LSB] = 2 * PROBE_RANGE_M / 2**ADC_BITS
        scalars[K_DAC_LSB] = 2 * i_max / 2**DAC_BITS
        scalars[K_IMAX], scalars[K_PRELOAD] = i_max, par["preload_n"]
        scalars[K_C_HAT] = model.FORCE_CONSTANT_N_M2_A2
        scalars[K_WEIGHT] = scalars[K_WEIGHT_TRUE] = model.net_weight_n()
        scalars[K_ADC_ON] = 1.0
        inject = settings.injected  # an open coil carries no current even if also stuck; a lost signal outranks saturation
        for k in range(12):
            open_, stuck = inject(f"actuator_{k + 1}_open"), inject(f"actuator_{k + 1}_stuck_at_limit")
            scalars[K_ACTUATOR + k] = ACTUATOR_OPEN if open_ else ACTUATOR_AT_LIMIT if stuck else ACTUATOR_OK
        for c in range(6):
            dropout, saturated = inject(f"probe_{c + 1}_dropout"), inject(f"probe_{c + 1}_saturated")
            scalars[K_PROBE + c] = PROBE_DROPOUT if dropout else PROBE_SATURATED if saturated else PROBE_OK
        scalars[K_ANY_ACTUATOR] = float(np.any(scalars[K_ACTUATOR:K_ACTUATOR + 12] != ACTUATOR_OK))
        scalars[K_ANY_PROBE] = float(np.any(scalars[K_PROBE:K_PROBE + 6] != PROBE_OK))
        scalars[K_EXTERNAL] = settings.mode == "external"
        table = np.zeros((8, 6))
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
        return scalars, table, self.true_null_gaps(par)

    # ------------------------------------------------------------------------------- running
    def _readings(self, pose: np.ndarray, true_null: np.ndarray) -> np.ndarray:
        """The probes' ideal readings (gap minus nominal, m) at ``pose``."""
        return model.gaps(pose, true_null)[12:] - PROBE_GAP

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
        scalars, table, true_null = self.prepared(settings)
        noise, out = self.tick_buffers(n_ticks, 6 * DECIMATION, rng, ideal)
        new_state = state.copy()
        _advance(new_state, n_ticks, scalars, table, true_null, self._points, self._normals, self._constants, self._nominal,
                 self._mass, self._pose_map, np.zeros(6), self._pair_map, self._pair_elements, self._taps,
                 np.asarray(disturbance, dtype=float), noise, ideal, out, NO_COMMAND if command is None else np.asarray(command, dtype=float))
        return new_state, out

    def fault_scenarios(self) -> dict[str, FaultScenario]:
        # Open loop at 50 um/s downward. The films resist closing (damping ~ 1/g^3): the platen
        # reaches -86 um in 5 s with the amplifiers at their limit, and touches down after ~31 s.
        return {"touchdown": FaultScenario({"mode": "velocity", "setpoint.v_z": -50e-6, "params.sensor_noise": False}, (), 40.0)}

    # ------------------------------------------------------------------------------ analysis
    def plant_rhs(self, x, u, settings):
        _, _, true_null = self.prepared(settings)
        return plant_rhs(x, u, true_null, self._mass)

    def plant_jacobian(self, x, u, settings):
        _, _, true_null = self.prepared(settings)
        return complex_step_jacobian(lambda xx, uu: plant_rhs(xx, uu, true_null, self._mass), x, u)

    def _law(self, settings: Settings, readings: np.ndarray, integrals: np.ndarray) -> np.ndarray:
        """The controller's currents (A) for probe readings (m) and integrator states, ideal DAC."""
        scalars, table, _ = self.prepared(settings)
        state = np.zeros(len(S))
        state[S_INT:S_INT + 6] = integrals
        state[S_SUB:S_SUB + 6] = SUB_POSITION
        pose_hat = self._pose_map @ (-np.asarray(readings, float))
        vd, currents = np.empty(6), np.empty(12)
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
        _, table, true_null = self.prepared(settings)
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
            force = plant_rhs(np.concatenate([pose, np.zeros(6)]), currents, true_null, self._mass)[6:] * self._mass
            held = (target - self._pose_map @ -readings)[integrating] * 1e6
            return np.concatenate([force, held])

        z = np.concatenate([target * 1e6, np.zeros(len(integrating))])
        for _ in range(30):  # Newton, Jacobian by central differences (the residual is smooth)
            r = residual(z)
            if np.max(np.abs(r)) < 1e-14:
                break
            jac = np.column_stack([(residual(z + 1e-4 * e) - residual(z - 1e-4 * e)) / 2e-4 for e in np.eye(len(z))])
            z = z - np.linalg.solve(jac, r)
        pose, integrals = unpack(z)
        result = pose, integrals, self._law(settings, self._readings(pose, true_null), integrals)
        if len(cache) > 16:
            cache.clear()
        cache[settings] = result
        return result

    def operating_point(self, settings: Settings) -> OperatingPoint:
        if settings.mode == "external":
            raise ConflictError("operating_point", "mode external: the controller is elsewhere (its model is not the twin's); "
                                                   "analyse position for the plant and the fallback")
        if settings.mode == "velocity":
            raise ConflictError("operating_point", "mode velocity is open loop: every pose at rest is an equilibrium of the integrating plant; analyse position")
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
        plant = list(range(12))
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
        c = np.column_stack([column(np.zeros(6), step * np.eye(6)[k]) for k in integrating]) if integrating else np.zeros((12, 0))
        error_per_reading = self._pose_map[integrating]  # e = r - q_hat = r + W_c^-1 y
        w = model.wrench_directions(pose)
        measured = np.hstack([-w[12:], np.zeros((6, 6))])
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

    alpha = 1.0 - math.exp(-2 * math.pi * 1.0 / TICK_RATE_HZ)
    return lfilter([alpha], [1.0, alpha - 1.0], x, zi=[x[0] * (1 - alpha)])[0]


def plant_rhs(x: np.ndarray, currents: np.ndarray, null_gaps: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """d/dt of (pose, velocity): M V' = sum_k C (i_k / g_k)^2 w_k - B V - net weight (eqs. 1, 6).
    Numpy only, so that it also runs on complex numbers (``complex_step_jacobian``)."""
    pose, velocity = x[:6], x[6:]
    gaps = model.gaps(pose, null_gaps)
    w = model.wrench_directions(pose)
    b = model.damping_constants() / gaps**3
    damping = (w * b[:, None]).T @ w
    pull = model.FORCE_CONSTANT_N_M2_A2 * (np.asarray(currents) / gaps[:12]) ** 2
    force = pull @ w[:12] - damping @ velocity
    force = force - np.array([0, 0, model.net_weight_n(), 0, 0, 0])
    return np.concatenate([velocity, force / mass])

