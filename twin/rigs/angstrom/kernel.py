"""The Angstrom Stage's tick kernel (numba): plant integration, the sensor and actuator chain and
the feedback-linearizing controller, over the flat state and sample rows their Layouts name.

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
computed) to the 743.3 Hz controller; its output one tick later through a 12-bit DAC (+-10 V;
``params.dac_quantization`` off: exact) to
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
from typing import NamedTuple

import numpy as np
from numba import njit

from twin.blocks import fir_output, fir_push, quantize, raise_flag
from twin.layout import Layout
from twin.rigs.angstrom import model
from twin.rigs.angstrom.catalog import (
    ALARM_ACTUATOR_FAILED,
    ALARM_CURRENT_LIMITED,
    ALARM_PROBE_AT_RANGE,
    ALARM_SENSOR_DROPOUT,
    ANGULAR,
    AXES,
    CHANNELS,
    DECIMATION,
    FAULT_TOUCHDOWN,
    FIR_TAPS,
    MODE_AUTO,
    MODE_VELOCITY,
    PROBE_RANGE_M,
    RATES,
    SUB_POSITION,
    SUB_VELOCITY,
    TOUCHDOWN_GAP_M,
)

N_ACTUATORS, N_PROBES = len(model.ACTUATORS), len(model.PROBES)
"""12 and 6: the 18 elements' gaps and wrench directions list the actuators first, then the probes."""
PROBE_GAP = model.PROBE_GAP_M

S = Layout((
    *AXES, *RATES, *(f"fir_{k}" for k in range(FIR_TAPS * N_PROBES)),
    *(f"integral_{a}" for a in AXES), *(f"submode_{a}" for a in AXES), *(f"vd_{a}" for a in AXES), "last_mode", "fault",
))
"""The simulator state: pose (m, rad), velocity (m/s, rad/s), each probe's FIR history (m,
newest first, FIR_TAPS per probe), the integrators (m s, rad s), the sub-modes, the last V_d,
the last mode and the latched fault bits."""
S_POSE, S_VEL, S_FIR, S_INT, S_SUB, S_VD, S_LAST_MODE, S_FAULT = (
    S.x, S.v_x, S.fir_0, S.integral_x, S.submode_x, S.vd_x, S.last_mode, S.fault,
)
C = Layout((
    *(f"position/{a}" if a not in ANGULAR else f"angle/{a}" for a in AXES),
    *(f"velocity/{a}" for a in AXES[:3]), *(f"rate/{a}" for a in AXES[3:]),
    *(f"measured/c{k}" for k in range(1, N_PROBES + 1)),
    *(f"setpoint/{a}" for a in AXES), *(f"error/{a}" for a in AXES),
    *(f"setpoint/{v}" for v in RATES), *(f"error/{v}" for v in RATES),
    *(f"current/a{k}" for k in range(1, N_ACTUATORS + 1)),
    *(f"submode/{a}" for a in AXES),
    "mode", "fault", "alarm",
))
"""A sample row: the catalog's channels, in order."""
assert C.names == tuple(channel.name for channel in CHANNELS)
C_POSE, C_VEL, C_PROBE, C_SP, C_ERR, C_SPV, C_ERRV, C_I, C_SUB = (
    C.position_x, C.velocity_x, C.measured_c1, C.setpoint_x, C.error_x, C.setpoint_v_x, C.error_v_x, C.current_a1, C.submode_x,
)
C_MODE, C_FAULT, C_ALARM = C.mode, C.fault, C.alarm
K = Layout((
    "mode", "h", "dt", "noise", "adc_lsb", "dac_lsb", "i_max", "preload", "c_hat", "c_true", "weight", "weight_true", "adc_on",
    "any_actuator", "any_probe", *(f"actuator_{k}" for k in range(1, N_ACTUATORS + 1)),
    *(f"probe_{c}" for c in range(1, N_PROBES + 1)), "external",
))
"""The kernel's scalars (``AngstromRig.prepare``): the mode's index; the sensor period h and the
controller's dt (s); the probe noise (m rms per sample); the ADC's code (m) and the DAC's (A; 0
with ``params.dac_quantization`` off: the currents exact);
the amplifiers' limit (A); the pairs' preload (N); the model's force constant C_hat and the plant's C
(N m^2/A^2); the net weight the controller assumes and the plant's (N); whether the ADC rounds (1/0). Then the
injections: whether any actuator and any probe failed, each actuator's state (ACTUATOR_*), each
probe's (PROBE_*); then whether the currents come from outside (mode external)."""
K_MODE, K_H, K_DT, K_NOISE, K_ADC_LSB, K_DAC_LSB, K_IMAX, K_PRELOAD = K.mode, K.h, K.dt, K.noise, K.adc_lsb, K.dac_lsb, K.i_max, K.preload
K_C_HAT, K_C_TRUE, K_WEIGHT, K_WEIGHT_TRUE, K_ADC_ON = K.c_hat, K.c_true, K.weight, K.weight_true, K.adc_on
K_ANY_ACTUATOR, K_ANY_PROBE, K_ACTUATOR, K_PROBE, K_EXTERNAL = K.any_actuator, K.any_probe, K.actuator_1, K.probe_1, K.external
N_SCALARS = len(K)
ACTUATOR_OK, ACTUATOR_OPEN, ACTUATOR_AT_LIMIT = 0.0, 1.0, 2.0
PROBE_OK, PROBE_DROPOUT, PROBE_SATURATED = 0.0, 1.0, 2.0
R = Layout(("setpoint", "setpoint_velocity", "kp", "ki", "enter", "leave", "scan", "vmax"))
"""The per-axis table's rows (``AngstromRig.prepare``; a column per axis): the position target
(m, rad), the commanded velocity (m/s, rad/s), the gains 2 pi f_bw and 2 pi f_i (1/s), auto's
thresholds into and out of position control (m, rad), its scan speed and the V_d limit (m/s,
rad/s)."""
R_SP, R_SPV, R_KP, R_KI, R_ENTER, R_LEAVE, R_SCAN, R_VMAX = (
    R.setpoint, R.setpoint_velocity, R.kp, R.ki, R.enter, R.leave, R.scan, R.vmax,
)


class RigArrays(NamedTuple):
    """The rig's constant arrays (``AngstromRig.__init__``): the plant's and the controller model's."""

    points: np.ndarray  # (18, 3) element points, platen frame about its centre, m
    normals: np.ndarray  # (18, 3) unit normals: the platen closes each gap along its normal
    constants: np.ndarray  # (18,) damping constants b_k, N s m^2
    model_null: np.ndarray  # (18,) the controller model's null gaps (the nominal ones), m
    mass: np.ndarray  # (6,) diag(M): kg, kg m^2
    pose_map: np.ndarray  # (6, 6) W_c^-1: the pose from the probe readings, q = W_c^-1 (g0 - g)
    probe_offset: np.ndarray  # (6,) m added to the readings before pose_map (zeros)
    pair_map: np.ndarray  # (6, 6) P^-1: the six pairs' net forces from a wrench
    pair_elements: np.ndarray  # (6, 2) int64: each pair's actuators (pulls +, pulls -)
    taps: np.ndarray  # (FIR_TAPS,) the FIR low-pass (symmetric)


class Tuning(NamedTuple):
    """What the kernel needs of the settings (``AngstromRig.prepare``, once per settings)."""

    scalars: np.ndarray  # (len(K),) named by K
    table: np.ndarray  # (len(R), 6) per-axis rows named by R
    true_null: np.ndarray  # (18,) the plant's null gaps, m


class TickInputs(NamedTuple):
    """One call's inputs."""

    disturbance: np.ndarray  # (6,) force N and torque N m, held over the call
    noise: np.ndarray  # (n_ticks, N_PROBES * DECIMATION) standard normal (zeros when ideal)
    command: np.ndarray  # (12,) A: mode external's currents (unused otherwise)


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
    """Gaps (18) and wrench directions (18, 6) at ``pose`` (as ``model.gaps`` and
    ``model.wrench_directions``)."""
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
def _loads(pose, currents, disturbance, weight, c_force, gaps, w, constants, b, force):
    """At ``pose`` (its gaps and wrench directions given): the damping matrix into ``b`` and the
    actuators' pull (force constant ``c_force``, N m^2/A^2) minus the net weight (N) plus the
    disturbance into ``force``."""
    _damping(gaps, w, constants, b)
    actuator_wrench(currents, gaps, w, c_force, force)
    force[2] -= weight
    for j in range(6):
        force[j] += disturbance[j]


@njit(cache=True, nogil=True)
def actuator_wrench(currents, gaps, w, c_force, out):
    """sum_k C (i_k / g_k)^2 w_k over the 12 actuators (eq. 1), into ``out`` (6)."""
    out[:] = 0.0
    for k in range(N_ACTUATORS):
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
def _advance(state, n_ticks, arrays, tuning, inputs, ideal, out):
    """Run n_ticks controller ticks in place on ``state``; write one row of ``out`` per tick.
    ``arrays``: RigArrays, ``tuning``: Tuning, ``inputs``: TickInputs. Mode external:
    ``inputs.command`` (12 currents, A) goes through the DAC and the amplifiers' 0..limit instead
    of the linearizing currents, which position control still computes (a shadow: its
    integrators stay current).

    One function of ~120 lines on purpose (an exception to the 80-line limit): split into njit
    helpers sharing a namedtuple of scratch arrays it ran 5-8 % slower per tick (10.6-11.0 against
    9.8-10.4 us), inlined or not; whole, the bundled arguments cost nothing measurable."""
    scalars, table, true_null = tuning.scalars, tuning.table, tuning.true_null
    points, normals, constants, model_null, mass = arrays.points, arrays.normals, arrays.constants, arrays.model_null, arrays.mass
    pose_map, probe_offset, pair_map, pair_elements, taps = arrays.pose_map, arrays.probe_offset, arrays.pair_map, arrays.pair_elements, arrays.taps
    disturbance, noise, command = inputs.disturbance, inputs.noise, inputs.command
    mode, h, noise_std = scalars[K_MODE], scalars[K_H], scalars[K_NOISE]
    external = scalars[K_EXTERNAL] != 0.0
    dac_lsb = 0.0 if ideal else scalars[K_DAC_LSB]
    shadow = np.empty(N_ACTUATORS)
    adc_lsb = 0.0 if ideal or scalars[K_ADC_ON] == 0.0 else scalars[K_ADC_LSB]
    n_taps = taps.shape[0]
    rot = np.empty((3, 3))
    gaps, w = np.empty(18), np.empty((18, 6))
    m_gaps, m_w, b, m_b = np.empty(18), np.empty((18, 6)), np.empty((6, 6)), np.empty((6, 6))
    phi, psi, settle = np.empty((6, 6)), np.empty((6, 6)), np.empty((6, 6))
    readings, pose_hat, vd, currents, force = np.empty(6), np.empty(6), np.empty(6), np.empty(N_ACTUATORS), np.empty(6)
    v_inf, dv, q0, q_mid = np.empty(6), np.empty(6), np.empty(6), np.empty(6)
    mid_gaps, mid_w = np.empty(18), np.empty((18, 6))
    fresh = np.empty((N_PROBES, DECIMATION))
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
                for k in range(N_ACTUATORS):
                    currents[k] = quantize(command[k], dac_lsb, 0.0, i_max)
                    if currents[k] >= i_max or command[k] < 0.0:
                        alarm = raise_flag(alarm, ALARM_CURRENT_LIMITED)
            if any_actuator:  # an open coil carries no current, a stuck amplifier gives its limit
                alarm = raise_flag(alarm, ALARM_ACTUATOR_FAILED)
                for k in range(N_ACTUATORS):
                    failure = scalars[K_ACTUATOR + k]
                    if failure == ACTUATOR_OPEN:
                        currents[k] = 0.0
                    elif failure == ACTUATOR_AT_LIMIT:
                        currents[k] = i_max
        row = out[i]
        row[C_POSE:C_POSE + 6] = q
        row[C_VEL:C_VEL + 6] = v
        for c in range(N_PROBES):
            row[C_PROBE + c] = PROBE_GAP + readings[c]
        position_mode = mode != MODE_VELOCITY
        for a in range(6):
            row[C_SP + a] = table[R_SP, a] if position_mode else nan
            row[C_ERR + a] = q[a] - table[R_SP, a] if position_mode else nan
            row[C_SPV + a] = nan if position_mode else table[R_SPV, a]
            row[C_ERRV + a] = nan if position_mode else v[a] - table[R_SPV, a]
            row[C_SUB + a] = state[S_SUB + a]
        row[C_I:C_I + N_ACTUATORS] = currents
        row[C_MODE] = mode
        row[C_FAULT] = fault
        # The plant over the tick: B and the forces frozen at the pose of mid-tick (predicted
        # from the start's settled velocity), the 30 sensor periods integrated exactly for them.
        _loads(q, currents, disturbance, scalars[K_WEIGHT_TRUE], scalars[K_C_TRUE], gaps, w, constants, b, force)
        v_inf[:] = np.linalg.solve(b, force)
        for r in range(6):
            q0[r] = q[r]
            q_mid[r] = q[r] + 0.5 * DECIMATION * h * v_inf[r]
        _geometry(q_mid, points, normals, true_null, rot, mid_gaps, mid_w)
        _loads(q_mid, currents, disturbance, scalars[K_WEIGHT_TRUE], scalars[K_C_TRUE], mid_gaps, mid_w, constants, b, force)
        _exact_step_matrices(b, mass, h, phi, psi, settle)
        for r in range(6):
            acc = 0.0
            for j in range(6):
                acc += settle[r, j] * force[j]
            v_inf[r] = acc
        for j in range(DECIMATION):
            for c in range(N_PROBES):  # the probes at this sample (their geometry linear within the tick)
                g = gaps[N_ACTUATORS + c]
                for a in range(6):
                    g -= w[N_ACTUATORS + c, a] * (q[a] - q0[a])
                value = g - PROBE_GAP + noise_std * noise[i, j * N_PROBES + c]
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
        for c in range(N_PROBES):  # the tick's samples into each probe's history
            fir_push(state[S_FIR + c * n_taps:S_FIR + (c + 1) * n_taps], fresh[c])
        _geometry(q, points, normals, true_null, rot, gaps, w)
        if fault == 0.0 and gaps.min() < TOUCHDOWN_GAP_M:
            fault = raise_flag(fault, FAULT_TOUCHDOWN)
        if fault != 0.0:
            v[:] = 0.0  # touched down: the platen rests on the frame
        state[S_FAULT] = fault
        state[S_LAST_MODE] = mode
        row[C_ALARM] = alarm
