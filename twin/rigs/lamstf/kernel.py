"""LAMSTF's tick kernel (numba) and its layouts: the shadow sensors, the lead networks, the coil
amplifiers and the plant's integration over each 1 ms tick.

Every vector the kernel reads has named entries: the rig's state (``S``), the channel columns
(``C``), the scalars of ``LamstfRig.prepare`` (``K``), the controller table's rows (``R``), and,
through namedtuples of indices that numba folds to constants, the plant state (``X``), the pose
(``POSE``) and the sensors (``SENSOR``).

``_advance`` stays one function (92 lines, over the project's 80): split into njit parts (the
sample, the record, the period) it ran ~40 % slower per digital tick (tests/bench; the report).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from twin.blocks import has_flag, raise_flag, saturate
from twin.layout import Layout
from twin.rigs.lamstf.catalog import (
    ALARM_COIL_FAILED,
    ALARM_COIL_SATURATED,
    ALARM_ON_SUPPORT,
    AXIAL_ARM_M,
    CHANNELS,
    CONTACT_M,
    FAULT_ELEMENT_LOST,
    LOST_ANGLE_RAD,
    LOST_DISTANCE_M,
    SENSOR_ARM_M,
    SENSOR_RANGE_M,
    SUPPORT_Z_M,
)
from twin.rigs.lamstf.model import AXES, N_PLANT, PLANT_STATE, X, index_tuple, plant_derivative

ANALOG_SUBSTEPS = 4
"""RK4 steps per 1 ms tick in ``analog``: 0.25 ms, |lambda| h = 0.19 for the 750 rad/s roll-off."""
N_AXES = len(AXES)
N_COILS = 5
N_SENSORS = 5

# ------------------------------------------------------------------------------------ layouts
# The rig's state: the plant, the lead networks, the currents and readings held, the last mode and the fault word.
S = Layout((*PLANT_STATE, *(f"lead_{a}" for a in AXES), *(f"held_i{k}" for k in range(1, 6)), *(f"held_s{k}" for k in range(1, 6)), "last_mode", "fault"))
S_PLANT, S_LEAD, S_HELD_I, S_HELD_S, S_LAST_MODE, S_FAULT = 0, S.lead_theta_y, S.held_i1, S.held_s1, S.last_mode, S.fault
C = Layout((
    "angle/theta_y", "angle/theta_z", "position/x", "position/y", "position/z",
    "rate/theta_y", "rate/theta_z", "velocity/x", "velocity/y", "velocity/z",
    *(f"measured/s{k}" for k in range(1, 6)),
    *(f"setpoint/{a}" for a in AXES), *(f"error/{a}" for a in AXES),
    "torque/theta_y", "torque/theta_z", "force/x", "force/y", "force/z",
    *(f"current/coil{k}" for k in range(1, 6)),
    "mode", "fault", "alarm",
))
assert C.names == tuple(spec.name for spec in CHANNELS)
C_Q, C_MEASURED, C_SETPOINT, C_ERROR, C_WRENCH, C_CURRENT = 0, C.measured_s1, C.setpoint_theta_y, C.error_theta_y, C.torque_theta_y, C.current_coil1
C_MODE, C_FAULT, C_ALARM = C.mode, C.fault, C.alarm
MODE_DIGITAL, MODE_ANALOG, MODE_OFF, MODE_EXTERNAL = 0.0, 1.0, 2.0, 3.0
# Controller table rows (LamstfRig.prepare), one column per axis: the setpoint, then the lead
# network x' = A x + B e, out = C x + D e (continuous, or its ZOH discretization).
R = Layout(("setpoint", "a", "b", "c", "d"))
R_SETPOINT, R_A, R_B, R_C, R_D = R.setpoint, R.a, R.b, R.c, R.d
# Scalars (LamstfRig.prepare), then the injections: the fault bits of the sensors failed, whether
# any coil failed, and each coil's state; then whether the coil currents come from outside.
K = Layout(("mode", "dt_s", "delay_s", "noise_std_m", "i_max_a", "sensors_failed", "any_coil", *(f"coil{k}" for k in range(1, 6)), "external"))
K_MODE, K_DT, K_DELAY, K_NOISE, K_IMAX, K_SENSORS_FAILED, K_ANY_COIL = K.mode, K.dt_s, K.delay_s, K.noise_std_m, K.i_max_a, K.sensors_failed, K.any_coil
K_COIL = K.coil1
K_EXTERNAL = K.external
N_SCALARS = len(K)
COIL_OK, COIL_OPEN, COIL_AT_LIMIT = 0.0, 1.0, 2.0
POSE = index_tuple("PoseIndex", AXES)
"""Index of each axis in a pose (theta_y, theta_z in rad; x, y, z in m), a wrench, a lead-state vector."""
SENSOR = index_tuple("SensorIndex", ("vertical_front", "vertical_rear", "horizontal_front", "horizontal_rear", "axial"))
"""Index of each shadow sensor in a reading vector (sensors 1..5)."""
XA_PLANT, XA_LEAD, N_ANALOG = 0, N_PLANT, N_PLANT + N_AXES
"""Analog's augmented state: the plant, then the five continuous lead networks."""

# ------------------------------------------------------------------------------------ sensors
@njit(cache=True, nogil=True)
def sensor_readings(q, out):
    """The five shadow sensors' exact readings (m) of the pose q = (theta_y, theta_z, x, y, z)."""
    cy, sy, cz, sz = math.cos(q[POSE.theta_y]), math.sin(q[POSE.theta_y]), math.cos(q[POSE.theta_z]), math.sin(q[POSE.theta_z])
    ux, uy, uz = cy * cz, cy * sz, -sy
    out[SENSOR.vertical_front] = q[POSE.z] + SENSOR_ARM_M * uz
    out[SENSOR.vertical_rear] = q[POSE.z] - SENSOR_ARM_M * uz
    out[SENSOR.horizontal_front] = q[POSE.y] + SENSOR_ARM_M * uy
    out[SENSOR.horizontal_rear] = q[POSE.y] - SENSOR_ARM_M * uy
    out[SENSOR.axial] = q[POSE.x] + AXIAL_ARM_M * (ux - 1.0)


def sensor_jacobian(q: np.ndarray) -> np.ndarray:
    """d(readings)/d(pose) of ``sensor_readings`` at the pose q (5 x 5, m/rad and 1)."""
    cy, sy, cz, sz = math.cos(q[POSE.theta_y]), math.sin(q[POSE.theta_y]), math.cos(q[POSE.theta_z]), math.sin(q[POSE.theta_z])
    a, arm = SENSOR_ARM_M, AXIAL_ARM_M
    return np.array([  # rows: SENSOR; columns: theta_y, theta_z, x, y, z
        [-a * cy, 0.0, 0.0, 0.0, 1.0],
        [a * cy, 0.0, 0.0, 0.0, 1.0],
        [-a * sy * sz, a * cy * cz, 0.0, 1.0, 0.0],
        [a * sy * sz, -a * cy * cz, 0.0, 1.0, 0.0],
        [-arm * sy * cz, -arm * cy * sz, 1.0, 0.0, 0.0],
    ])


@njit(cache=True, nogil=True)
def pose_from_readings(s, out):
    """The controller's inverse of ``sensor_readings``: pose (theta_y, theta_z, x, y, z)."""
    theta_y = math.asin(saturate(-(s[SENSOR.vertical_front] - s[SENSOR.vertical_rear]) / (2.0 * SENSOR_ARM_M), -1.0, 1.0))
    cy = math.cos(theta_y)
    theta_z = math.asin(saturate((s[SENSOR.horizontal_front] - s[SENSOR.horizontal_rear]) / (2.0 * SENSOR_ARM_M * cy), -1.0, 1.0))
    out[POSE.theta_y] = theta_y
    out[POSE.theta_z] = theta_z
    out[POSE.x] = s[SENSOR.axial] - AXIAL_ARM_M * (cy * math.cos(theta_z) - 1.0)
    out[POSE.y] = 0.5 * (s[SENSOR.horizontal_front] + s[SENSOR.horizontal_rear])
    out[POSE.z] = 0.5 * (s[SENSOR.vertical_front] + s[SENSOR.vertical_rear])


@njit(cache=True, nogil=True)
def _read(q, noise_row, noise_std, held, fault, scratch, reading):
    """Sensor readings as the controller gets them: exact plus noise, the lost ones held.
    Returns the fault word with sensors newly out of range raised; ``held`` keeps the last valid."""
    sensor_readings(q, scratch)
    for k in range(N_SENSORS):
        bit = 1 << k
        value = scratch[k] + noise_std * noise_row[k]
        if not has_flag(fault, bit):
            if abs(value) > SENSOR_RANGE_M:
                fault = raise_flag(fault, bit)
            else:
                held[k] = value
        reading[k] = held[k]
    return fault


# --------------------------------------------------------------------------------- controller
@njit(cache=True, nogil=True)
def _currents(wrench, disturbance, to_currents, bias, i_max, out):
    """Coil currents (A) for a commanded wrench plus a disturbance wrench through B-tilde^-1
    (eq. 10), about the bias (eq. 11), each within +-i_max. Returns True if any was clamped."""
    clamped = False
    for k in range(N_COILS):
        demand = bias[k]
        for j in range(N_AXES):
            demand += to_currents[k, j] * (wrench[j] + disturbance[j])
        out[k] = saturate(demand, -i_max, i_max)
        clamped = clamped or out[k] != demand
    return clamped


@njit(cache=True, nogil=True)
def _external_currents(command, disturbance, to_currents, i_max, out):
    """Mode external: the coil currents (A) commanded from outside plus the disturbance wrench
    through B-tilde^-1 (as ``_currents`` adds it), each within +-i_max. Returns True if any was
    clamped."""
    clamped = False
    for k in range(N_COILS):
        demand = command[k]
        for j in range(N_AXES):
            demand += to_currents[k, j] * disturbance[j]
        out[k] = saturate(demand, -i_max, i_max)
        clamped = clamped or out[k] != demand
    return clamped


@njit(cache=True, nogil=True)
def _fail_coils(coil_state, i_max, currents):
    """The injected coil failures over the amplifiers' output: an open coil carries 0 A, a stuck
    amplifier gives +i_max (``coil_state`` per coil: COIL_OK, COIL_OPEN, COIL_AT_LIMIT)."""
    for k in range(N_COILS):
        if coil_state[k] == COIL_OPEN:
            currents[k] = 0.0
        elif coil_state[k] == COIL_AT_LIMIT:
            currents[k] = i_max


@njit(cache=True, nogil=True)
def _lead_output(table, lead, pose, wrench):
    """The commanded torques and forces -(C x + D e) of the five lead networks (eqs. 17-21, 35)."""
    for j in range(N_AXES):
        wrench[j] = -(table[R_C, j] * lead[j] + table[R_D, j] * (pose[j] - table[R_SETPOINT, j]))


# ---------------------------------------------------------------------------------- the plant
@njit(cache=True, nogil=True)
def _rk4(x, h, currents, coils, constants, disturbance_wrench, k1, k2, k3, k4, stage):
    """One classical RK4 step of the plant (10 states) over h (s) with the currents held, in place."""
    plant_derivative(x, currents, coils, constants, disturbance_wrench, k1)
    for i in range(N_PLANT):
        stage[i] = x[i] + 0.5 * h * k1[i]
    plant_derivative(stage, currents, coils, constants, disturbance_wrench, k2)
    for i in range(N_PLANT):
        stage[i] = x[i] + 0.5 * h * k2[i]
    plant_derivative(stage, currents, coils, constants, disturbance_wrench, k3)
    for i in range(N_PLANT):
        stage[i] = x[i] + h * k3[i]
    plant_derivative(stage, currents, coils, constants, disturbance_wrench, k4)
    for i in range(N_PLANT):
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True, nogil=True)
def _analog_rates(xa, table, reading_tick, noise_row, noise_std, fault, to_currents, bias, i_max, coils, constants,
                  disturbance, no_wrench, scratch, pose, wrench, currents, out, coil_state, any_coil):
    """d/dt of plant (10) and continuous lead networks (5): the sensors read continuously (their
    noise held over the tick), a lost sensor its held value, failed coils as injected; returns
    whether a coil clamped."""
    sensor_readings(xa, scratch)
    for k in range(N_SENSORS):
        scratch[k] = reading_tick[k] if has_flag(fault, 1 << k) else scratch[k] + noise_std * noise_row[k]
    pose_from_readings(scratch, pose)
    _lead_output(table, xa[XA_LEAD:XA_LEAD + N_AXES], pose, wrench)
    clamped = _currents(wrench, disturbance, to_currents, bias, i_max, currents)
    if any_coil:
        _fail_coils(coil_state, i_max, currents)
    plant_derivative(xa[XA_PLANT:XA_PLANT + N_PLANT], currents, coils, constants, no_wrench, out[XA_PLANT:XA_PLANT + N_PLANT])
    for j in range(N_AXES):
        out[XA_LEAD + j] = table[R_A, j] * xa[XA_LEAD + j] + table[R_B, j] * (pose[j] - table[R_SETPOINT, j])
    return clamped


@njit(cache=True, nogil=True)
def _contact_and_loss(x, fault):
    """The support below (inelastic) and the field model's reach; returns the fault word."""
    if x[X.z] < SUPPORT_Z_M:
        x[X.z] = SUPPORT_Z_M
        if x[X.v_z] < 0.0:
            x[X.v_z] = 0.0
    far = max(abs(x[X.x]), abs(x[X.y]), abs(x[X.z])) > LOST_DISTANCE_M or max(abs(x[X.theta_y]), abs(x[X.theta_z])) > LOST_ANGLE_RAD
    if far or not np.all(np.isfinite(x)):
        fault = raise_flag(fault, FAULT_ELEMENT_LOST)
        x[:] = 0.0
        x[X.z] = SUPPORT_Z_M
    return fault


@njit(cache=True, nogil=True)  # nogil: experiments may run beside the live twin
def _advance(state, n_ticks, scalars, table, to_currents, bias, coils, constants, disturbance, noise, out, command):
    """Run n_ticks controller ticks in place on ``state``; write one row of ``out`` per tick.
    Mode external: ``command`` (5 coil currents, A) replaces the lead networks' output, which
    digital's lead networks still compute on the readings (a shadow: their state stays current);
    the wrench channels are then those the shadow commands."""
    mode, dt, delay, noise_std, i_max = scalars[K_MODE], scalars[K_DT], scalars[K_DELAY], scalars[K_NOISE], scalars[K_IMAX]
    external = scalars[K_EXTERNAL] != 0.0
    digital = mode == MODE_DIGITAL or external
    sensors_failed, any_coil, coil_state = int(scalars[K_SENSORS_FAILED]), scalars[K_ANY_COIL] != 0.0, scalars[K_COIL:K_COIL + N_COILS]
    x = state[S_PLANT:S_PLANT + N_PLANT].copy()
    lead = state[S_LEAD:S_LEAD + N_AXES]
    held_i = state[S_HELD_I:S_HELD_I + N_COILS]
    held_s = state[S_HELD_S:S_HELD_S + N_SENSORS]
    k1, k2, k3, k4, stage = np.empty(N_ANALOG), np.empty(N_ANALOG), np.empty(N_ANALOG), np.empty(N_ANALOG), np.empty(N_ANALOG)
    scratch, reading, pose, wrench, currents = np.empty(N_SENSORS), np.empty(N_SENSORS), np.empty(N_AXES), np.empty(N_AXES), np.empty(N_COILS)
    no_wrench = np.zeros(N_AXES)
    xa = np.empty(N_ANALOG)
    h = dt / ANALOG_SUBSTEPS
    for i in range(n_ticks):
        # A dropped-out or saturated sensor is lost from this tick on: _read holds its last valid reading.
        fault = state[S_FAULT] if sensors_failed == 0 else raise_flag(state[S_FAULT], sensors_failed)
        fault = _read(x[0:N_AXES], noise[i], noise_std, held_s, fault, scratch, reading)
        pose_from_readings(reading, pose)
        tripped = has_flag(fault, FAULT_ELEMENT_LOST) or mode == MODE_OFF
        clamped = False
        if tripped:
            wrench[:] = 0.0
            currents[:] = 0.0
        elif digital:  # u[k] = C x[k] + D e[k]; x[k+1] = A x[k] + B e[k]
            _lead_output(table, lead, pose, wrench)
            for j in range(N_AXES):
                lead[j] = table[R_A, j] * lead[j] + table[R_B, j] * (pose[j] - table[R_SETPOINT, j])
            if external:
                clamped = _external_currents(command, disturbance, to_currents, i_max, currents)
            else:
                clamped = _currents(wrench, disturbance, to_currents, bias, i_max, currents)
        else:  # analog: the output at the sample, for the record (integrated continuously below)
            _lead_output(table, lead, pose, wrench)
            clamped = _currents(wrench, disturbance, to_currents, bias, i_max, currents)
        if any_coil and not tripped:
            _fail_coils(coil_state, i_max, currents)
        on_support = x[X.z] <= SUPPORT_Z_M + CONTACT_M
        row = out[i]
        row[C_Q:C_Q + N_PLANT] = x
        row[C_MEASURED:C_MEASURED + N_SENSORS] = reading
        for j in range(N_AXES):
            row[C_SETPOINT + j] = table[R_SETPOINT, j]
            row[C_ERROR + j] = x[j] - table[R_SETPOINT, j]
        row[C_WRENCH:C_WRENCH + N_AXES] = wrench
        row[C_CURRENT:C_CURRENT + N_COILS] = currents
        row[C_MODE] = mode
        row[C_FAULT] = fault
        alarm = 0.0
        if not tripped:
            if clamped:
                alarm = raise_flag(alarm, ALARM_COIL_SATURATED)
            if on_support:
                alarm = raise_flag(alarm, ALARM_ON_SUPPORT)
            if any_coil:
                alarm = raise_flag(alarm, ALARM_COIL_FAILED)
        row[C_ALARM] = alarm
        # The plant over the period.
        if tripped:
            _rk4(x, dt, currents, coils, constants, disturbance, k1, k2, k3, k4, stage)
            held_i[:] = 0.0
        elif digital:  # the previous output until the delay, then the new one
            if delay > 0.0:
                _rk4(x, delay, held_i, coils, constants, no_wrench, k1, k2, k3, k4, stage)
            _rk4(x, dt - delay, currents, coils, constants, no_wrench, k1, k2, k3, k4, stage)
            held_i[:] = currents
        else:
            xa[XA_PLANT:XA_PLANT + N_PLANT] = x
            xa[XA_LEAD:XA_LEAD + N_AXES] = lead
            for _ in range(ANALOG_SUBSTEPS):
                _analog_rates(xa, table, reading, noise[i], noise_std, fault, to_currents, bias, i_max, coils, constants, disturbance, no_wrench,
                              scratch, pose, wrench, currents, k1, coil_state, any_coil)
                for m in range(N_ANALOG):
                    stage[m] = xa[m] + 0.5 * h * k1[m]
                _analog_rates(stage, table, reading, noise[i], noise_std, fault, to_currents, bias, i_max, coils, constants, disturbance, no_wrench,
                              scratch, pose, wrench, currents, k2, coil_state, any_coil)
                for m in range(N_ANALOG):
                    stage[m] = xa[m] + 0.5 * h * k2[m]
                _analog_rates(stage, table, reading, noise[i], noise_std, fault, to_currents, bias, i_max, coils, constants, disturbance, no_wrench,
                              scratch, pose, wrench, currents, k3, coil_state, any_coil)
                for m in range(N_ANALOG):
                    stage[m] = xa[m] + h * k3[m]
                _analog_rates(stage, table, reading, noise[i], noise_std, fault, to_currents, bias, i_max, coils, constants, disturbance, no_wrench,
                              scratch, pose, wrench, currents, k4, coil_state, any_coil)
                for m in range(N_ANALOG):
                    xa[m] += h / 6.0 * (k1[m] + 2.0 * k2[m] + 2.0 * k3[m] + k4[m])
            x[:] = xa[XA_PLANT:XA_PLANT + N_PLANT]
            lead[:] = xa[XA_LEAD:XA_LEAD + N_AXES]
            held_i[:] = currents
        state[S_FAULT] = _contact_and_loss(x, fault)
        state[S_LAST_MODE] = mode
    state[S_PLANT:S_PLANT + N_PLANT] = x
