"""LAMSTF: a 5-DOF permanent-magnet cylinder levitated over five coils in a planar array.

Cox & Groom, "Implementation of a decoupled controller for a magnetic suspension system using
electromagnets mounted in a planar array" (``shared/seeds/003_0a978412362e9e58.txt``). The magnetic
model, the bias currents, the linear plant and the pole-placement design are in
``twin.rigs.lamstf_model``; this module is the rig: sensors, controller, timing, catalog.

Map of the rig
--------------
Frame (paper Fig. 1): world x, y, z with z up and the origin at the suspension point, 0.1 m above
the coil array; x along the cylinder at rest. Coil k sits at the angle (k - 1) 72 degrees about
z on the 0.1375 m circle (coil 1 on +x, coils 2/5 and 3/4 mirror pairs about the x-z plane), as
the signs of Table A3 place them (K_y of coil 2 > 0, K_x of coil 1 > 0, K_y/K_x = tan 72 deg).

Axes (the paper's order, eqs. 3-7, 10): pitch theta_y and yaw theta_z (rad) of the cylinder's
axis, translations x, y, z (m). Roll about the cylinder's own axis is not controlled and not a
state (see ``lamstf_model.PLANT_STATE``).

Coil currents (A): the sign of Table A3 (its fields per ampere). A positive current magnetizes
the coil's iron core downward (-z): K_z < 0 at the suspension point and the horizontal field
points toward the coil's axis. The bias currents (eq. 11) are -14.17, -4.38, 11.47, 11.47, -4.38 A.

Sensors: five shadow sensors (Fig. 2 is not in the text; the twin's layout, a choice): two
vertical beams at x = +-a along the cylinder (readings z -+ a sin theta_y), two horizontal
beams at the same stations (y +- a cos theta_y sin theta_z), one axial beam on the end face
(x + l (u_x - 1)). The controller inverts this geometry exactly; each sensor has +-1 mm of
linear range (Sec. 4): beyond it that sensor is lost (a latching fault), its last valid reading
is held, never a NaN.

Modes: ``digital`` (the rig as built: the lead networks discretized by zero-order hold at 1 kHz,
the output 0.43 ms after the sample; the plant integrated in the two segments of each period, one
RK4 step each), ``analog`` (the same design as continuous lead networks, integrated with the plant,
four RK4 steps per millisecond), ``off`` (amplifiers off: the element rests on its support),
``external`` (``twin.external``: an external controller gets the five shadow-sensor readings
measured/s1..s5 and answers the five coil currents, which reach the coils through the same
+-limit, 0.43 ms delay and injected coil failures as digital's; digital runs alongside as a shadow
and takes over bumplessly if the controller is lost). Analog, digital and external share one design: the gains are per-axis omega/zeta or P/R (eqs. 30-34), always in
agreement, and the roll-off omega_r of eq. (35).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numba import njit

from twin.analysis import continuous_closed_loop, sampled_closed_loop, sampled_poles
from twin.blocks import has_flag, raise_flag, saturate
from twin.catalog import ChannelSpec, FlagSpec, ModeSpec, RigInfo, SettingSpec, injection
from twin.commands import Settings
from twin.errors import ConflictError
from twin.external import CONTROLLER_LATE, CONTROLLER_LOST, ExternalSpec
from twin.layout import Layout
from twin.rig import ControllerModel, FaultScenario, OperatingPoint, Rig
from twin.rigs.lamstf_model import (
    AXES,
    PLANT_STATE,
    ROLL_OFF_RAD_S,
    LamstfParams,
    b_tilde,
    bias_currents,
    coil_matrix,
    design_gains,
    designed_omega_zeta,
    lead_controller,
    plant_constants,
    plant_derivative,
    plant_jacobian,
    plant_rhs,
)

MM = 1e-3
SENSOR_ARM_M = 20.0 * MM
"""Choice: the vertical and horizontal shadow sensors read the cylinder 20 mm either side of its
centre (Fig. 2 is not in the text); with +-1 mm of range that sees +-50 mrad of pitch or yaw."""
AXIAL_ARM_M = 25.4 * MM
"""The axial sensor reads the end face, half the core length (Table A1: 50.8 mm) from the centre."""
SENSOR_RANGE_M = 1.0 * MM
"""Linear range of each shadow sensor, +-1 mm (Sec. 4)."""
SUPPORT_Z_M = -0.8 * MM
"""Choice: the element rests on a non-magnetic support 0.8 mm below the suspension point, inside
the sensors' range, so that the controller sees it at rest there and lifts it (as after a reset)."""
LOST_DISTANCE_M = 5.0 * MM
LOST_ANGLE_RAD = 0.1
"""Choice: the Taylor field of Table A3 is trusted within 5 mm and 0.1 rad of the suspension
point; an element beyond is lost (the amplifiers trip and it falls back onto its support)."""
ANALOG_SUBSTEPS = 4
"""RK4 steps per 1 ms tick in ``analog``: 0.25 ms, |lambda| h = 0.19 for the 750 rad/s roll-off."""
CONTACT_M = 1e-9

# State, channels, and the kernel's controller table.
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
C_Q, C_MEASURED, C_SETPOINT, C_ERROR, C_WRENCH, C_CURRENT = 0, C.measured_s1, C.setpoint_theta_y, C.error_theta_y, C.torque_theta_y, C.current_coil1
C_MODE, C_FAULT, C_ALARM = C.mode, C.fault, C.alarm
MODE_DIGITAL, MODE_ANALOG, MODE_OFF, MODE_EXTERNAL = 0.0, 1.0, 2.0, 3.0
# Controller table rows (LamstfRig.prepare): per axis.
R_SETPOINT, R_A, R_B, R_C, R_D = range(5)
# Scalars (LamstfRig.prepare), then the injections: the fault bits of the sensors failed, whether
# any coil failed, and each coil's state; then whether the coil currents come from outside.
K_MODE, K_DT, K_DELAY, K_NOISE, K_IMAX, K_SENSORS_FAILED, K_ANY_COIL = range(7)
K_COIL = 7
K_EXTERNAL = K_COIL + 5
N_SCALARS = K_EXTERNAL + 1
COIL_OK, COIL_OPEN, COIL_AT_LIMIT = 0.0, 1.0, 2.0

SENSOR_PLACES = ("vertical, front", "vertical, rear", "horizontal, front", "horizontal, rear", "axial")
FAULTS = (
    *(FlagSpec(f"sensor_{k}_lost", f"shadow sensor {k} ({where}) lost: beyond its +-1 mm linear range, saturated or dropped out; its last valid reading is held")
      for k, where in enumerate(SENSOR_PLACES, start=1)),
    FlagSpec("element_lost", "element lost: beyond the field model's reach (5 mm, 0.1 rad); amplifiers off, it fell onto its support"),
)
FAULT_ELEMENT_LOST = 1 << 5
ALARMS = (
    FlagSpec("coil_saturated", "a coil current demand outside the amplifiers' +-limit"),
    FlagSpec("on_support", "the element rests on its support (not levitated)"),
    FlagSpec("coil_failed", "a coil current does not follow its demand: the coil open or its amplifier stuck at the limit"),
)
ALARM_COIL_SATURATED, ALARM_ON_SUPPORT, ALARM_COIL_FAILED = 1, 2, 4
INJECTIONS = (
    *(injection(f"coil_{k}_open", f"coil {k} open", f"coil {k} open: its current stays at 0 A whatever the demand", "coil_failed") for k in range(1, 6)),
    *(injection(f"coil_{k}_stuck_at_limit", f"coil {k} amplifier stuck at its limit", f"coil {k}'s amplifier stuck at +params.current_limit_a", "coil_failed") for k in range(1, 6)),
    *(injection(f"sensor_{k}_dropout", f"sensor {k} dropout", f"shadow sensor {k} ({where}) loses its beam: lost at once, its last valid reading held", f"sensor_{k}_lost")
      for k, where in enumerate(SENSOR_PLACES, start=1)),
    *(injection(f"sensor_{k}_saturated", f"sensor {k} saturated", f"shadow sensor {k} ({where}) reads the end of its +-1 mm range: out of range, lost, its last valid reading held", f"sensor_{k}_lost")
      for k, where in enumerate(SENSOR_PLACES, start=1)),
)
NO_COMMAND = np.zeros(5)
"""The external command passed outside mode external (unused there)."""


# ------------------------------------------------------------------------------------- sensors
@njit(cache=True, nogil=True)
def sensor_readings(q, out):
    """The five shadow sensors' exact readings (m) of the pose q = (theta_y, theta_z, x, y, z)."""
    cy, sy, cz, sz = math.cos(q[0]), math.sin(q[0]), math.cos(q[1]), math.sin(q[1])
    ux, uy, uz = cy * cz, cy * sz, -sy
    out[0] = q[4] + SENSOR_ARM_M * uz
    out[1] = q[4] - SENSOR_ARM_M * uz
    out[2] = q[3] + SENSOR_ARM_M * uy
    out[3] = q[3] - SENSOR_ARM_M * uy
    out[4] = q[2] + AXIAL_ARM_M * (ux - 1.0)


def sensor_jacobian(q: np.ndarray) -> np.ndarray:
    """d(readings)/d(pose) of ``sensor_readings`` at the pose q (5 x 5)."""
    cy, sy, cz, sz = math.cos(q[0]), math.sin(q[0]), math.cos(q[1]), math.sin(q[1])
    a, arm = SENSOR_ARM_M, AXIAL_ARM_M
    return np.array([  # columns: theta_y, theta_z, x, y, z
        [-a * cy, 0.0, 0.0, 0.0, 1.0],
        [a * cy, 0.0, 0.0, 0.0, 1.0],
        [-a * sy * sz, a * cy * cz, 0.0, 1.0, 0.0],
        [a * sy * sz, -a * cy * cz, 0.0, 1.0, 0.0],
        [-arm * sy * cz, -arm * cy * sz, 1.0, 0.0, 0.0],
    ])


@njit(cache=True, nogil=True)
def pose_from_readings(s, out):
    """The controller's inverse of ``sensor_readings``: pose (theta_y, theta_z, x, y, z)."""
    theta_y = math.asin(saturate(-(s[0] - s[1]) / (2.0 * SENSOR_ARM_M), -1.0, 1.0))
    cy = math.cos(theta_y)
    theta_z = math.asin(saturate((s[2] - s[3]) / (2.0 * SENSOR_ARM_M * cy), -1.0, 1.0))
    out[0] = theta_y
    out[1] = theta_z
    out[2] = s[4] - AXIAL_ARM_M * (cy * math.cos(theta_z) - 1.0)
    out[3] = 0.5 * (s[2] + s[3])
    out[4] = 0.5 * (s[0] + s[1])


@njit(cache=True, nogil=True)
def _read(q, noise_row, noise_std, held, fault, scratch, reading):
    """Sensor readings as the controller gets them: exact plus noise, the lost ones held.
    Returns the fault word with sensors newly out of range raised; ``held`` keeps the last valid."""
    sensor_readings(q, scratch)
    for k in range(5):
        bit = 1 << k
        value = scratch[k] + noise_std * noise_row[k]
        if not has_flag(fault, bit):
            if abs(value) > SENSOR_RANGE_M:
                fault = raise_flag(fault, bit)
            else:
                held[k] = value
        reading[k] = held[k]
    return fault


# ---------------------------------------------------------------------------------- controller
@njit(cache=True, nogil=True)
def _currents(wrench, disturbance, to_currents, bias, i_max, out):
    """Coil currents (A) for a commanded wrench plus a disturbance wrench through B-tilde^-1
    (eq. 10), about the bias (eq. 11), each within +-i_max. Returns True if any was clamped."""
    clamped = False
    for k in range(5):
        demand = bias[k]
        for j in range(5):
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
    for k in range(5):
        demand = command[k]
        for j in range(5):
            demand += to_currents[k, j] * disturbance[j]
        out[k] = saturate(demand, -i_max, i_max)
        clamped = clamped or out[k] != demand
    return clamped


@njit(cache=True, nogil=True)
def _fail_coils(coil_state, i_max, currents):
    """The injected coil failures over the amplifiers' output: an open coil carries 0 A, a stuck
    amplifier gives +i_max (``coil_state`` per coil: COIL_OK, COIL_OPEN, COIL_AT_LIMIT)."""
    for k in range(5):
        if coil_state[k] == COIL_OPEN:
            currents[k] = 0.0
        elif coil_state[k] == COIL_AT_LIMIT:
            currents[k] = i_max


@njit(cache=True, nogil=True)
def _lead_output(table, lead, pose, wrench):
    """The commanded torques and forces -(C x + D e) of the five lead networks (eqs. 17-21, 35)."""
    for j in range(5):
        wrench[j] = -(table[R_C, j] * lead[j] + table[R_D, j] * (pose[j] - table[R_SETPOINT, j]))


@njit(cache=True, nogil=True)
def _rk4(x, h, currents, coils, constants, disturbance_wrench, k1, k2, k3, k4, stage):
    """One classical RK4 step of the plant (10 states) with the currents held, in place."""
    plant_derivative(x, currents, coils, constants, disturbance_wrench, k1)
    for i in range(10):
        stage[i] = x[i] + 0.5 * h * k1[i]
    plant_derivative(stage, currents, coils, constants, disturbance_wrench, k2)
    for i in range(10):
        stage[i] = x[i] + 0.5 * h * k2[i]
    plant_derivative(stage, currents, coils, constants, disturbance_wrench, k3)
    for i in range(10):
        stage[i] = x[i] + h * k3[i]
    plant_derivative(stage, currents, coils, constants, disturbance_wrench, k4)
    for i in range(10):
        x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(cache=True, nogil=True)
def _analog_rates(xa, table, reading_tick, noise_row, noise_std, fault, to_currents, bias, i_max, coils, constants,
                  disturbance, no_wrench, scratch, pose, wrench, currents, out, coil_state, any_coil):
    """d/dt of plant (10) and continuous lead networks (5): the sensors read continuously (their
    noise held over the tick), a lost sensor its held value, failed coils as injected; returns
    whether a coil clamped."""
    sensor_readings(xa, scratch)
    for k in range(5):
        scratch[k] = reading_tick[k] if has_flag(fault, 1 << k) else scratch[k] + noise_std * noise_row[k]
    pose_from_readings(scratch, pose)
    _lead_output(table, xa[10:15], pose, wrench)
    clamped = _currents(wrench, disturbance, to_currents, bias, i_max, currents)
    if any_coil:
        _fail_coils(coil_state, i_max, currents)
    plant_derivative(xa[0:10], currents, coils, constants, no_wrench, out[0:10])
    for j in range(5):
        out[10 + j] = table[R_A, j] * xa[10 + j] + table[R_B, j] * (pose[j] - table[R_SETPOINT, j])
    return clamped


@njit(cache=True, nogil=True)
def _contact_and_loss(x, fault):
    """The support below (inelastic) and the field model's reach; returns the fault word."""
    if x[4] < SUPPORT_Z_M:
        x[4] = SUPPORT_Z_M
        if x[9] < 0.0:
            x[9] = 0.0
    far = max(abs(x[2]), abs(x[3]), abs(x[4])) > LOST_DISTANCE_M or max(abs(x[0]), abs(x[1])) > LOST_ANGLE_RAD
    if far or not np.all(np.isfinite(x)):
        fault = raise_flag(fault, FAULT_ELEMENT_LOST)
        x[:] = 0.0
        x[4] = SUPPORT_Z_M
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
    sensors_failed, any_coil, coil_state = int(scalars[K_SENSORS_FAILED]), scalars[K_ANY_COIL] != 0.0, scalars[K_COIL:K_COIL + 5]
    x = state[0:10].copy()
    lead = state[S_LEAD:S_LEAD + 5]
    held_i = state[S_HELD_I:S_HELD_I + 5]
    held_s = state[S_HELD_S:S_HELD_S + 5]
    k1, k2, k3, k4, stage = np.empty(15), np.empty(15), np.empty(15), np.empty(15), np.empty(15)
    scratch, reading, pose, wrench, currents = np.empty(5), np.empty(5), np.empty(5), np.empty(5), np.empty(5)
    no_wrench = np.zeros(5)
    xa = np.empty(15)
    h = dt / ANALOG_SUBSTEPS
    for i in range(n_ticks):
        # A dropped-out or saturated sensor is lost from this tick on: _read holds its last valid reading.
        fault = state[S_FAULT] if sensors_failed == 0 else raise_flag(state[S_FAULT], sensors_failed)
        fault = _read(x[0:5], noise[i], noise_std, held_s, fault, scratch, reading)
        pose_from_readings(reading, pose)
        tripped = has_flag(fault, FAULT_ELEMENT_LOST) or mode == MODE_OFF
        clamped = False
        if tripped:
            wrench[:] = 0.0
            currents[:] = 0.0
        elif digital:  # u[k] = C x[k] + D e[k]; x[k+1] = A x[k] + B e[k]
            _lead_output(table, lead, pose, wrench)
            for j in range(5):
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
        on_support = x[4] <= SUPPORT_Z_M + CONTACT_M
        row = out[i]
        row[C_Q:C_Q + 10] = x
        row[C_MEASURED:C_MEASURED + 5] = reading
        for j in range(5):
            row[C_SETPOINT + j] = table[R_SETPOINT, j]
            row[C_ERROR + j] = x[j] - table[R_SETPOINT, j]
        row[C_WRENCH:C_WRENCH + 5] = wrench
        row[C_CURRENT:C_CURRENT + 5] = currents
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
            xa[0:10] = x
            xa[10:15] = lead
            for _ in range(ANALOG_SUBSTEPS):
                _analog_rates(xa, table, reading, noise[i], noise_std, fault, to_currents, bias, i_max, coils, constants, disturbance, no_wrench, scratch, pose, wrench, currents, k1, coil_state, any_coil)
                for m in range(15):
                    stage[m] = xa[m] + 0.5 * h * k1[m]
                _analog_rates(stage, table, reading, noise[i], noise_std, fault, to_currents, bias, i_max, coils, constants, disturbance, no_wrench, scratch, pose, wrench, currents, k2, coil_state, any_coil)
                for m in range(15):
                    stage[m] = xa[m] + 0.5 * h * k2[m]
                _analog_rates(stage, table, reading, noise[i], noise_std, fault, to_currents, bias, i_max, coils, constants, disturbance, no_wrench, scratch, pose, wrench, currents, k3, coil_state, any_coil)
                for m in range(15):
                    stage[m] = xa[m] + h * k3[m]
                _analog_rates(stage, table, reading, noise[i], noise_std, fault, to_currents, bias, i_max, coils, constants, disturbance, no_wrench, scratch, pose, wrench, currents, k4, coil_state, any_coil)
                for m in range(15):
                    xa[m] += h / 6.0 * (k1[m] + 2.0 * k2[m] + 2.0 * k3[m] + k4[m])
            x[:] = xa[0:10]
            lead[:] = xa[10:15]
            held_i[:] = currents
        state[S_FAULT] = _contact_and_loss(x, fault)
        state[S_LAST_MODE] = mode
    state[0:10] = x


# ------------------------------------------------------------------------------------- catalog
P_DEFAULT = LamstfParams()
OMEGA_RANGE_RAD_S = (10.0, 300.0)
"""Design frequencies accepted, rad/s: Table 2 spans 10 to 150; beyond 300 the roll-off (750 rad/s)
and the 1 kHz sampling leave no room."""
ZETA_RANGE = (0.05, 2.0)
DESIGN_OMEGA_RAD_S, DESIGN_ZETA = 75.0, 0.707
"""Sec. 4's design example: every pole pair at 75 rad/s, damping 0.707 (Tables 3, 4)."""
ANGULAR = {"theta_y", "theta_z"}


def _gain_specs() -> tuple[SettingSpec, ...]:
    """Per axis omega, zeta (the design inputs, eqs. 30-34) and P, R (the gains they give), then
    the roll-off; the ranges of P and R are the images of the omega and zeta ranges."""
    (lo_w, hi_w), (lo_z, hi_z) = OMEGA_RANGE_RAD_S, ZETA_RANGE
    p_lo, r_lo = design_gains(P_DEFAULT, lo_w, lo_z)
    p_hi, r_hi = design_gains(P_DEFAULT, hi_w, hi_z)
    p_def, r_def = design_gains(P_DEFAULT, DESIGN_OMEGA_RAD_S, DESIGN_ZETA)
    specs = []
    for k, axis in enumerate(AXES):
        angular = axis in ANGULAR
        p_unit, r_unit = ("N m/rad", "N m s/rad") if angular else ("N/m", "N s/m")
        p_display, r_display = ("mN m/rad", "mN m s/rad") if angular else ("", "")
        eq = "30" if axis == "theta_y" else "32" if axis == "theta_z" else "31" if axis == "x" else "33" if axis == "y" else "34"
        specs += [
            SettingSpec(f"omega_{axis}", "rad/s", lo_w, hi_w, DESIGN_OMEGA_RAD_S, f"{axis} design natural frequency (eq. {eq}; Sec. 4: 75 rad/s)", resolution=0.01),
            SettingSpec(f"zeta_{axis}", "1", lo_z, hi_z, DESIGN_ZETA, f"{axis} design damping ratio (eq. {eq}; Sec. 4: 0.707)", resolution=0.001),
            SettingSpec(f"p_{axis}", p_unit, float(p_lo[k]), float(p_hi[k]), float(p_def[k]), f"{axis} position gain P (eqs. 17-21); set it or omega/zeta: the two always agree", display=p_display, resolution=float(p_def[k]) * 1e-5),
            SettingSpec(f"r_{axis}", r_unit, float(r_lo[k]), float(r_hi[k]), float(r_def[k]), f"{axis} rate gain R (eqs. 17-21); set it or omega/zeta: the two always agree", display=r_display, resolution=float(r_def[k]) * 1e-5),
        ]
    specs.append(SettingSpec("roll_off", "rad/s", 100.0, 5000.0, ROLL_OFF_RAD_S, "roll-off omega_r of each lead network (eq. 35; Sec. 4: 750 rad/s)", resolution=1.0))
    return tuple(specs)


SETPOINTS = (
    SettingSpec("theta_y", "rad", -10e-3, 10e-3, 0.0, "pitch about y (the paper regulates to 0)", display="mrad", resolution=1e-5),
    SettingSpec("theta_z", "rad", -10e-3, 10e-3, 0.0, "yaw about z", display="mrad", resolution=1e-5),
    SettingSpec("x", "m", -0.5 * MM, 0.5 * MM, 0.0, "along the cylinder's axis at rest; +-0.5 mm keeps every sensor in range", display="mm", resolution=1e-6),
    SettingSpec("y", "m", -0.5 * MM, 0.5 * MM, 0.0, "sideways", display="mm", resolution=1e-6),
    SettingSpec("z", "m", -0.5 * MM, 0.5 * MM, 0.0, "up, from the suspension point 0.1 m above the coils", display="mm", resolution=1e-6),
)
GAINS = _gain_specs()
GAIN_UNITS = {g.name: g for g in GAINS}

DIGITAL = ModeSpec(
    "digital",
    "The rig as built (Sec. 4): the lead networks of eq. (35) discretized by zero-order hold at 1 kHz, "
    "the output 0.43 ms after the sample (params.computational_delay_s); the same design as analog.",
    SETPOINTS, GAINS, shares="analog",
)
ANALOG = ModeSpec(
    "analog",
    "The continuous design of Sec. 3 (Fig. 5's analog simulation): the lead networks of eq. (35) "
    "integrated with the plant.",
    SETPOINTS, GAINS,
)
OFF = ModeSpec("off", "Amplifiers off: no coil current, the element rests on its support.", (), ())
EXTERNAL = ModeSpec(
    "external",
    "An external controller (twin.external): each tick it gets the five shadow-sensor readings "
    "measured/s1..s5 (with noise, the lost ones held) and answers the five coil currents, applied "
    "0.43 ms after the sample through the amplifiers' +-limit. Digital's lead networks run alongside "
    "with the shared design and take over if the controller is lost.",
    SETPOINTS, GAINS, shares="analog",  # digital's design, which digital keeps under analog's key
)


def _axis_display(axis: str) -> tuple[str, str]:
    return ("rad", "mrad") if axis in ANGULAR else ("m", "mm")


CHANNELS = (
    ChannelSpec("angle/theta_y", "rad", "pitch of the cylinder's axis about y", display="mrad"),
    ChannelSpec("angle/theta_z", "rad", "yaw of the cylinder's axis about z", display="mrad"),
    ChannelSpec("position/x", "m", "centroid along x from the suspension point", display="mm"),
    ChannelSpec("position/y", "m", "centroid along y from the suspension point", display="mm"),
    ChannelSpec("position/z", "m", "centroid along z (up) from the suspension point", display="mm"),
    ChannelSpec("rate/theta_y", "rad/s", "pitch rate", display="mrad/s"),
    ChannelSpec("rate/theta_z", "rad/s", "yaw rate", display="mrad/s"),
    ChannelSpec("velocity/x", "m/s", "velocity along x", display="mm/s"),
    ChannelSpec("velocity/y", "m/s", "velocity along y", display="mm/s"),
    ChannelSpec("velocity/z", "m/s", "velocity along z", display="mm/s"),
    *(ChannelSpec(f"measured/s{k}", "m", f"shadow sensor {k} ({where}), with noise; held while lost", display="mm")
      for k, where in enumerate(("vertical, front: z - a sin theta_y", "vertical, rear: z + a sin theta_y", "horizontal, front", "horizontal, rear", "axial, end face"), start=1)),
    *(ChannelSpec(f"setpoint/{a}", _axis_display(a)[0], f"{a} setpoint", display=_axis_display(a)[1]) for a in AXES),
    *(ChannelSpec(f"error/{a}", _axis_display(a)[0], f"{a} minus its setpoint", display="µrad" if a in ANGULAR else "µm") for a in AXES),
    ChannelSpec("torque/theta_y", "N m", "commanded torque about y, T_yc (eq. 17)", display="mN m"),
    ChannelSpec("torque/theta_z", "N m", "commanded torque about z, T_zc (eq. 18)", display="mN m"),
    ChannelSpec("force/x", "N", "commanded force along x, F_xc (eq. 19)", display="mN"),
    ChannelSpec("force/y", "N", "commanded force along y, F_yc (eq. 20)", display="mN"),
    ChannelSpec("force/z", "N", "commanded force along z, F_zc (eq. 21), about the weight the bias carries", display="mN"),
    *(ChannelSpec(f"current/coil{k}", "A", f"coil {k} current, Table A3's sign, after the amplifier's limit") for k in range(1, 6)),
    ChannelSpec("mode", "1", "controller mode index: 0 digital, 1 analog, 2 off, 3 external"),
    ChannelSpec("fault", "1", "latched fault bits: 1-16 shadow sensors 1-5 lost, 32 element lost (RigInfo.faults)"),
    ChannelSpec("alarm", "1", "alarm bits: 1 coil saturated, 2 element on its support, 4 coil failed (RigInfo.alarms)"),
)
assert len(CHANNELS) == len(C)

PARAMS = (
    SettingSpec("sensor_noise", "1", 0, 1, 1, "shadow sensor noise on/off", kind="bool"),
    SettingSpec(
        "sensor_noise_std_m", "m", 0.0, 50e-6, 10e-6 / 3,
        "Choice: Gaussian noise with 3 sigma = 10 um, the sensors' 'accurate to about 10 microns' (Sec. 4)",
        display="µm", resolution=1e-8,
    ),
    SettingSpec(
        "computational_delay_s", "s", 0.0, 0.9e-3, 0.43e-3,
        "digital mode: delay between sampling and the analog output (Sec. 4: 0.43 ms)", display="ms", resolution=1e-5,
    ),
    SettingSpec(
        "current_limit_a", "A", 15.0, 100.0, 30.0,
        "Choice: bipolar amplifiers of +-30 A per coil (the paper gives no limit); the bias needs up to "
        "14.17 A (coil 1) and the lift-off from the support 1.46 times the bias",
    ),
)

P_DEFAULT_LIMIT_A = next(p.default for p in PARAMS if p.name == "current_limit_a")
"""The amplifiers' +-range an external controller's commands are checked against (the default)."""

DISTURBANCES = (
    # Sec. 4 applies pulse torques and forces on every axis through B-tilde; Fig. 3's sizes are
    # not in the text. Defaults: ~3 mrad and ~160 um of static deflection at the design stiffness.
    SettingSpec("torque/theta_y", "N m", -2e-3, 2e-3, 1e-4, "pulse torque about y, as coil currents through B-tilde^-1", display="mN m", resolution=1e-6),
    SettingSpec("torque/theta_z", "N m", -2e-3, 2e-3, 1e-4, "pulse torque about z, as coil currents through B-tilde^-1", display="mN m", resolution=1e-6),
    SettingSpec("force/x", "N", -0.5, 0.5, 0.02, "pulse force along x, as coil currents through B-tilde^-1", display="mN", resolution=1e-5),
    SettingSpec("force/y", "N", -0.5, 0.5, 0.02, "pulse force along y, as coil currents through B-tilde^-1", display="mN", resolution=1e-5),
    SettingSpec("force/z", "N", -0.5, 0.5, 0.02, "pulse force along z, as coil currents through B-tilde^-1", display="mN", resolution=1e-5),
)

INFO = RigInfo(
    name="lamstf",
    title="LAMSTF: 5-DOF permanent-magnet cylinder over a planar array of five coils",
    description=(
        "NASA Langley's Large Angle Magnetic Suspension Test Fixture: a cylinder with a permanent-magnet "
        "core levitated 0.1 m above five electromagnets, pitch, yaw, x, y and z under decoupled PD "
        "control designed by pole placement, each loop a lead network, digital at 1 kHz."
    ),
    source="Cox, Groom: Implementation of a Decoupled Controller for a Magnetic Suspension System "
    "Using Electromagnets Mounted in a Planar Array (NASA Langley)",
    tick_rate_hz=1000.0,  # Sec. 4: 1 kHz
    channels=CHANNELS,
    modes=(DIGITAL, ANALOG, OFF, EXTERNAL),
    params=PARAMS,
    disturbances=DISTURBANCES,
    injections=INJECTIONS,
    faults=(*FAULTS, CONTROLLER_LOST),
    alarms=(*ALARMS, CONTROLLER_LATE),
    max_speed=100.0,
)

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
        self._coils = coil_matrix()
        self._constants = plant_constants(self.params)
        self._bias = bias_currents(self.params)
        self._to_currents = np.linalg.inv(b_tilde(self.params))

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
        scalars[K_MODE:K_IMAX + 1] = [mode, dt, par["computational_delay_s"], par["sensor_noise_std_m"] * par["sensor_noise"], par["current_limit_a"]]
        inject = settings.injected  # an open coil carries no current even if its amplifier is also stuck
        scalars[K_SENSORS_FAILED] = sum(1 << (k - 1) for k in range(1, 6) if inject(f"sensor_{k}_dropout") or inject(f"sensor_{k}_saturated"))
        for k in range(1, 6):
            scalars[K_COIL + k - 1] = COIL_OPEN if inject(f"coil_{k}_open") else COIL_AT_LIMIT if inject(f"coil_{k}_stuck_at_limit") else COIL_OK
        scalars[K_ANY_COIL] = float(np.any(scalars[K_COIL:K_COIL + 5] != COIL_OK))
        scalars[K_EXTERNAL] = settings.mode == "external"
        position, rate, roll_off = self._gains(settings)
        table = np.zeros((5, 5))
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
        state[0:10] = x
        state[S_LEAD:S_LEAD + 5] = self._lead_at_rest(settings, x[0:5])
        state[S_HELD_I:S_HELD_I + 5] = currents
        readings = np.empty(5)
        sensor_readings(x[0:5], readings)
        state[S_HELD_S:S_HELD_S + 5] = readings
        state[S_LAST_MODE] = self.info.mode_names.index(settings.mode)
        return state

    def initial_state(self, settings: Settings) -> np.ndarray:
        """At rest on the support, the amplifiers at zero, the controller at rest on that reading."""
        x = np.zeros(10)
        x[4] = SUPPORT_Z_M
        return self._full_state(x, settings, np.zeros(5))

    def on_mode_change(self, state: np.ndarray, settings: Settings) -> tuple[np.ndarray, Settings]:
        """The plant carries on; the controller starts at rest on the last readings (bumpless).
        Between digital and external the lead networks carry on too (external runs them as a
        shadow): nothing changes but who drives the coils."""
        lockstep = (self.info.mode_names.index("digital"), self.info.mode_names.index("external"))
        if settings.mode in ("digital", "external") and state[S_LAST_MODE] in lockstep:
            return state, settings
        state = state.copy()
        pose = np.empty(5)
        pose_from_readings(state[S_HELD_S:S_HELD_S + 5], pose)
        state[S_LEAD:S_LEAD + 5] = self._lead_at_rest(settings, pose)
        return state, settings

    def advance(self, state, settings, disturbance, n_ticks, rng, ideal=False, command=None):
        scalars, table = self.prepared(settings)
        noise, out = self.tick_buffers(n_ticks, 5, rng, ideal)
        if ideal:
            scalars = scalars.copy()
            scalars[K_NOISE] = 0.0
        new_state = state.copy()
        _advance(new_state, n_ticks, scalars, table, self._to_currents, self._bias, self._coils, self._constants,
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
        plant = list(range(10))
        full = plant + list(range(S_LEAD, S_LEAD + 5))
        if settings.mode in ("digital", "external") and settings.active_params["computational_delay_s"] > 0.0:
            full += list(range(S_HELD_I, S_HELD_I + 5))  # the output held over the delay
        return plant, full

    def operating_point(self, settings: Settings) -> OperatingPoint:
        """The levitated equilibrium the PD holds: with a setpoint off the suspension point the
        bias gradients pull the element a little off it (no integral action)."""
        if settings.mode == "off":
            raise ConflictError("operating_point", "mode off: the amplifiers are off and the element rests on its support; analyse digital or analog")
        if settings.mode == "external":
            raise ConflictError("operating_point", "mode external: the controller is elsewhere (its model is not the twin's); "
                                                   "analyse digital for the plant and the fallback")
        position, _, _ = self._gains(settings)
        setpoint = self._setpoint(settings)

        to_currents = -self._to_currents * position  # d(currents)/d(pose): the lead's DC gain is P

        def currents(q: np.ndarray) -> np.ndarray:
            return self._bias + to_currents @ (q - setpoint)

        q = setpoint.copy()
        for _ in range(20):  # Newton on the accelerations, with the plant's exact Jacobian
            x = np.concatenate([q, np.zeros(5)])
            residual = plant_rhs(self.params, x, currents(q))[5:]
            if np.max(np.abs(residual)) < 1e-12:
                break
            a, b = plant_jacobian(self.params, x, currents(q))
            q = q - np.linalg.solve(a[5:, :5] + b[5:] @ to_currents, residual)
        return OperatingPoint(np.concatenate([q, np.zeros(5)]), currents(q))

    def operating_limits(self, point: OperatingPoint, settings: Settings) -> list[str]:
        problems = []
        limit = settings.active_params["current_limit_a"]
        for k, current in enumerate(point.inputs, start=1):
            if abs(current) > limit:
                problems.append(f"amplifier range: coil {k} needs {current:.3f} A, beyond +-{limit:g} A")
        readings = np.empty(5)
        sensor_readings(point.state[0:5], readings)
        for k, reading in enumerate(readings, start=1):
            if abs(reading) > SENSOR_RANGE_M:
                problems.append(f"sensor range: shadow sensor {k} would read {reading * 1e3:.3f} mm, beyond +-1 mm")
        if point.state[4] <= SUPPORT_Z_M + CONTACT_M:
            problems.append("support: the element would rest on it")
        return problems

    def steady_state(self, point: OperatingPoint, settings: Settings) -> np.ndarray:
        return self._full_state(point.state, settings, point.inputs)

    def plant_rhs(self, x, u, settings):
        return plant_rhs(self.params, x, u)

    def plant_jacobian(self, x, u, settings):
        return plant_jacobian(self.params, x, u)

    def controller_model(self, settings: Settings, point: OperatingPoint) -> ControllerModel:
        """The lead networks of eq. (35) as one linear system, from the five shadow-sensor
        readings (what the controller reads, and mode external hands out: ``measured`` is their
        geometry about ``point``) through the exact inverse of that geometry to the pose, to the
        coil currents. The loop is the pose-in one of ``lead_controller``: G^-1 G = I."""
        position, rate, roll_off = self._gains(settings)
        pose_in = lead_controller(self.params, position, rate, roll_off)
        geometry = sensor_jacobian(point.state[0:5])
        to_pose = np.linalg.inv(geometry)
        measured = np.hstack([geometry, np.zeros((5, 5))])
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


def frequency_damping(poles: np.ndarray) -> list[list[float]]:
    """(natural frequency |s| in rad/s, damping -Re s / |s|) per pole pair, as Table 4 lists them
    (one row per conjugate pair, each real pole on its own), by frequency."""
    rows = sorted((abs(s), -s.real / abs(s)) for s in np.asarray(poles, complex) if s.imag >= -1e-9 and abs(s) > 0)
    return [[float(f), float(z)] for f, z in rows]

