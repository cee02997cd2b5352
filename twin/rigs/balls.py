"""Indirect suspension of a magnetic target through an actively controlled permanent magnet.

Yamamoto, Kimura, Hikihara, "A Study on Indirect Suspension of Magnetic Target by Actively
Controlled Permanent Magnet" (``shared/seeds/004_f12d751fd0561d42.txt``).

Map of the rig
--------------
Axis: one vertical axis ``z``, **positive downward**, origin at the electromagnet's (EM) charge
``m1a = p0 I`` on its pole face (Fig. 2). ``z1``/``z2`` are the centres of the permanent-magnet
ball (PM, radius r1) and the target ball (radius r2).

State (``BallsRig.state_names``): z1, z2 (m), v1, v2 (m/s, downward), the controller's last
measured positions zm1_prev, zm2_prev (m), its velocity estimates v1_est, v2_est (m/s), fault.

Input: the coil current I (A), output of the PD law, held over the controller period.

Outputs: positions, velocities, laser-sensor readings, setpoints, errors, gaps, current.

Modes (configurations):
- ``single``: the EM holds the PM alone. Plant eq. (1), controller eq. (2). The target is not
  on the rig: its channels are NaN.
- ``indirect``: the PM holds the target. Plant eqs. (4)-(5) including the EM-target term F2,
  controller eq. (6). Switching mode changes the rig's configuration, so it re-initializes the
  bodies (as a reset would); each mode keeps its own gains and setpoints.

Where the paper is silent (each choice documented beside its value below): the masses (derived
from the paper's own equilibria), the controller rate (1 kHz), the velocity estimate (a filtered
backward difference), the sensor noise (Gaussian, 3 sigma = the paper's +-30 um), the current
range, the sensor windows, the start positions and the contacts.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np
from numba import njit
from scipy.optimize import brentq, fsolve

from twin.blocks import has_flag, lowpass_alpha, lowpass_step, raise_flag, saturate
from twin.catalog import ChannelSpec, FlagSpec, ModeSpec, RigInfo, SettingSpec, injection
from twin.commands import Settings
from twin.errors import ConflictError
from twin.external import CONTROLLER_LATE, CONTROLLER_LOST, ExternalSpec
from twin.integrators import rk4_finish, rk4_position
from twin.layout import Layout
from twin.rig import ControllerModel, FaultScenario, OperatingPoint, Rig

MM = 1e-3


@dataclass(frozen=True)
class BallsParams:
    """Physical parameters. Values from the paper unless marked as a choice."""

    g_m_s2: float = 9.80665
    """Gravity, m/s^2 (standard gravity; the paper gives only the symbol g)."""
    mu0_h_m: float = 4e-7 * math.pi
    """Permeability of vacuum, H/m."""
    p0_wb_a: float = 3.20e-5
    """EM charge per ampere, Wb/A (Sec. III-B, from the measured flux distribution)."""
    m4_wb: float = -6.72e-6
    """PM magnetic charge, Wb (Sec. III-B)."""
    m5_wb: float = -3.47e-6
    """Target magnetic charge, Wb (Sec. IV-C)."""
    r1_m: float = 5.0 * MM
    """PM radius, m (Sec. III-B)."""
    r2_m: float = 4.0 * MM
    """Target radius, m (Sec. IV-C)."""
    single_i0_a: float = 0.30
    """Equilibrium current of the single-PM experiment, A (Sec. III-B)."""
    single_z10_m: float = 17.61 * MM
    """Equilibrium (= reference) PM position of Sec. III-B, m: the simulated PM rests there."""
    alpha_i0_a: float = 0.40
    """Equilibrium current of Table 2 row alpha, A."""
    alpha_z10_m: float = 17.41 * MM
    """PM reference of Table 2 row alpha, m."""
    alpha_z20_m: float = 35.89 * MM
    """Target reference of Table 2 row alpha, m."""
    charge_distance_min_m: float = 1.0 * MM
    """Choice: the point-charge forces (1/d^2) diverge at contact, so charge distances are
    floored at 1 mm (the force holds its 1 mm value closer in, as a real pole face's pull
    saturates). The paper's operating points never come closer than 9.5 mm."""
    pm_sensor_max_m: float = 30.0 * MM
    """Choice: far edge of the PM's laser sensor window, m. Beyond it the PM is dropped."""
    target_sensor_max_m: float = 45.0 * MM
    """Choice: far edge of the target's laser sensor window, m."""
    tray_z_m: float = 60.0 * MM
    """Choice: where a dropped ball comes to rest (a catch tray below the sensors), m."""

    @property
    def pm_em_coefficient_n_m2_a(self) -> float:
        """m4 p0 / (4 pi mu0), N m^2/A: F1 = this * I / (z1 - r1)^2 (eqs. 1, 5)."""
        return self.m4_wb * self.p0_wb_a / (4 * math.pi * self.mu0_h_m)

    @property
    def target_em_coefficient_n_m2_a(self) -> float:
        """m5 p0 / (4 pi mu0), N m^2/A: F2 = this * I / (z2 - r2)^2 (eq. 5)."""
        return self.m5_wb * self.p0_wb_a / (4 * math.pi * self.mu0_h_m)

    @property
    def pm_target_coefficient_n_m2(self) -> float:
        """m4 m5 / (4 pi mu0), N m^2: the scale of f1..f4 (eq. 5)."""
        return self.m4_wb * self.m5_wb / (4 * math.pi * self.mu0_h_m)

    @property
    def m1_kg(self) -> float:
        """PM mass, kg. Derived: the paper gives none, but its simulated PM rests at
        z1 = 17.61 mm with I = I0 = 0.30 A (Sec. III-B), so eq. (1) with z1'' = 0 gives
        M1 = -m4 p0 I0 / (4 pi mu0 g (z10 - r1)^2) = 2.62 g."""
        gap = self.single_z10_m - self.r1_m
        return -self.pm_em_coefficient_n_m2_a * self.single_i0_a / (self.g_m_s2 * gap**2)

    @property
    def m2_kg(self) -> float:
        """Target mass, kg. Derived: in Table 2 row alpha both bodies rest at their references
        with I = I0 = 0.40 A, so the target's row of eq. (4) gives M2 = -(F2 + f) / g = 1.27 g.
        (The PM's row then balances to 1.5e-5 N, 0.06 % of its weight: the paper's numbers
        are consistent.)"""
        z1, z2, current = self.alpha_z10_m, self.alpha_z20_m, self.alpha_i0_a
        f2 = self.target_em_coefficient_n_m2_a * current / (z2 - self.r2_m) ** 2
        f = pm_target_force(z1, z2, self.r1_m, self.r2_m, self.pm_target_coefficient_n_m2, 0.0)
        return -(f2 + f) / self.g_m_s2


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

    ``k`` holds the constants in ``BallsRig._constants`` order; ``f_dist*`` are disturbance
    forces, N, downward.
    """
    g, c4, c5, c45, r1, r2, m1, m2, d_min = k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8]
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
    r1, r2, m1, m2, stand = k[4], k[5], k[6], k[7], k[9]
    if x[0] < r1:
        x[0] = r1
        if v[0] < 0.0:
            v[0] = 0.0
    if not with_target:
        return
    if x[1] > stand:
        x[1] = stand
        if v[1] > 0.0:
            v[1] = 0.0
    overlap = (x[0] + r1 + r2) - x[1]
    if overlap > 0.0:
        pm_held = x[0] <= r1
        target_held = x[1] >= stand
        share_pm = 0.0 if pm_held else (1.0 if target_held else m2 / (m1 + m2))
        x[0] -= overlap * share_pm
        x[1] += overlap * (1.0 - share_pm)
        if x[0] < r1:  # the PM's share would push it through the face: the target takes the rest
            x[1] += r1 - x[0]
            x[0] = r1
            pm_held = True
        elif x[1] > stand:  # the target's share would push it through its stand: the PM takes the rest
            x[0] -= x[1] - stand
            x[1] = stand
            target_held = True
            if v[1] > 0.0:
                v[1] = 0.0
        if v[0] > v[1]:  # closing: the two move on together (momentum kept unless a stop holds)
            together = 0.0 if pm_held or target_held else (m1 * v[0] + m2 * v[1]) / (m1 + m2)
            v[0] = together
            v[1] = together


@njit(cache=True, nogil=True)
def _plant_step(x, v, h, current, with_target, k, dist):
    """One shared-RK4 step of length h (s) of the two bodies, in place, coordinate by coordinate
    (scalars: no allocation in the tick loop)."""
    z1, z2, v1, v2, f1, f2 = x[0], x[1], v[0], v[1], dist[0], dist[1]
    a1, b1 = accelerations(z1, z2, current, with_target, k, f1, f2)
    a2, b2 = accelerations(rk4_position(z1, v1, h, a1, 2), rk4_position(z2, v2, h, b1, 2), current, with_target, k, f1, f2)
    a3, b3 = accelerations(rk4_position(z1, v1, h, a1, 3), rk4_position(z2, v2, h, b1, 3), current, with_target, k, f1, f2)
    a4, b4 = accelerations(rk4_position(z1, v1, h, a2, 4), rk4_position(z2, v2, h, b2, 4), current, with_target, k, f1, f2)
    x[0], v[0] = rk4_finish(z1, v1, h, a1, a2, a3, a4)
    x[1], v[1] = rk4_finish(z2, v2, h, b1, b2, b3, b4)


# ------------------------------------------------------------------------- controller (eqs 2, 6)
@njit(cache=True, nogil=True)
def pd_current(with_target, gains, e1, e2, v1, v2):
    """The PD law, demanded coil current in A: eq. (2) (single) or eq. (6) (indirect).

    gains = [i0 (A), K1 (A/m), K2, K3, K4]; in eq. (6) z* is a length, so K2 is dimensionless and
    K3 in s (see ``INDIRECT``). e = position - reference (m), v: velocities (m/s). Used by the
    tick kernel (with estimated velocities) and by the analysis (with exact ones).
    """
    i0, k1, k2, k3, k4 = gains[0], gains[1], gains[2], gains[3], gains[4]
    if with_target:
        z_star = k2 * (e2 - e1) + k3 * (v2 - v1)  # eq. (6)
        return i0 + k1 * (e1 - z_star) + k4 * v1
    return i0 + k1 * e1 + k2 * v1  # eq. (2)


@njit(cache=True, nogil=True)
def controller_tick(c, zm1, zm2, memory):
    """One period of the digital controller: velocity estimates from the measured positions
    (m) by a backward difference through a first-order low-pass, then the PD law. Updates
    ``memory`` = [zm1_prev, zm2_prev, v1_est, v2_est] in place; returns the demanded current, A."""
    with_target = c[K_MODE] == 1.0
    dt, alpha = c[K_DT], c[K_ALPHA]
    memory[2] = lowpass_step(memory[2], (zm1 - memory[0]) / dt, alpha)
    memory[3] = lowpass_step(memory[3], (zm2 - memory[1]) / dt, alpha)
    memory[0] = zm1
    memory[1] = zm2
    return pd_current(with_target, c[K_GAINS:K_GAINS + 5], zm1 - c[K_SP1], zm2 - c[K_SP2], memory[2], memory[3])


# Controller vector layout (BallsRig.prepare): the 5 gains from K_GAINS on, then the injections.
K_MODE, K_DT, K_ALPHA, K_SP1, K_SP2, K_NOISE, K_IMAX, K_GAINS = range(8)
K_COIL, K_SENSOR1, K_SENSOR2, K_EXTERNAL = K_GAINS + 5, K_GAINS + 6, K_GAINS + 7, K_GAINS + 8
N_CONTROLLER = K_GAINS + 9
# Injected states (codes in the controller vector): coil, then each laser sensor.
COIL_OK, COIL_OPEN, COIL_AT_LIMIT = 0.0, 1.0, 2.0
SENSOR_OK, SENSOR_DROPOUT, SENSOR_SATURATED = 0.0, 1.0, 2.0

# State and channel layouts.
S = Layout(("z1", "z2", "v1", "v2", "zm1_prev", "zm2_prev", "v1_est", "v2_est", "fault"))
C = Layout((
    "position/z1", "position/z2", "velocity/z1", "velocity/z2", "measured/z1", "measured/z2",
    "setpoint/z1", "setpoint/z2", "error/z1", "error/z2", "gap/em_pm", "gap/pm_target",
    "current/coil", "mode", "fault", "alarm",
))
S_FAULT, S_MEMORY = S.fault, S.zm1_prev  # memory: 4 entries from zm1_prev on
(C_Z1, C_Z2, C_V1, C_V2, C_ZM1, C_ZM2, C_SP1, C_SP2, C_E1, C_E2, C_GAP_EM, C_GAP_PT, C_I, C_MODE, C_FAULT, C_ALARM) = range(len(C))
N_CHANNELS = len(C)

FAULTS = (
    FlagSpec("pm_dropped", "dropped: PM left its sensor window"),
    FlagSpec("target_dropped", "dropped: target left its sensor window"),
)
ALARMS = (
    FlagSpec("pm_at_face", "PM pinned to the EM pole face"),
    FlagSpec("pm_on_target", "PM resting on the target (the balls touch)"),
    FlagSpec("target_on_stand", "target resting on its stand"),
    FlagSpec("coil_saturated", "coil current demand outside the amplifier's 0..limit range"),
    FlagSpec("coil_failed", "the coil current does not follow the amplifier's demand: coil open or stuck at the limit"),
    FlagSpec("sensor_dropout", "a laser sensor lost its beam: its last reading is held"),
    FlagSpec("sensor_at_range", "a laser sensor reading at the far edge of its window (saturated)"),
)
FAULT_PM_DROPPED, FAULT_TARGET_DROPPED = 1, 2
ALARM_PM_AT_FACE, ALARM_PM_ON_TARGET, ALARM_TARGET_ON_STAND, ALARM_COIL_SATURATED = 1, 2, 4, 8
ALARM_COIL_FAILED, ALARM_SENSOR_DROPOUT, ALARM_SENSOR_AT_RANGE = 16, 32, 64
INJECTIONS = (
    injection("coil_open", "EM coil open", "the EM coil open: its current stays at 0 A whatever the demand", "coil_failed"),
    injection("coil_stuck_at_limit", "amplifier stuck at its limit", "the amplifier stuck at its limit: the coil current stays at params.current_limit_a", "coil_failed"),
    injection("sensor_z1_dropout", "PM sensor (z1) dropout", "the PM's laser sensor loses its beam: the controller gets its last reading, held", "sensor_dropout"),
    injection("sensor_z2_dropout", "target sensor (z2) dropout", "the target's laser sensor loses its beam: its last reading is held", "sensor_dropout"),
    injection("sensor_z1_saturated", "PM sensor (z1) saturated", "the PM's laser sensor reads the far edge of its window, 30 mm", "sensor_at_range"),
    injection("sensor_z2_saturated", "target sensor (z2) saturated", "the target's laser sensor reads the far edge of its window, 45 mm", "sensor_at_range"),
)
NO_COMMAND = np.zeros(1)
"""The external command passed outside mode external (unused there)."""
CONTACT_M = 1e-9
"""A stop is 'touched' within this distance, m (contacts are resolved exactly to the stop)."""


@njit(cache=True, nogil=True)  # nogil: experiments may run beside the live twin
def _advance(state, n_ticks, substeps, k, c, dist, noise, out, command):
    """Run n_ticks controller ticks in place on ``state``; write one row of ``out`` per tick.
    Mode external: ``command[0]`` (A) is the amplifier's demand instead of the PD's, which
    still runs on the readings (a shadow: its velocity estimates stay current)."""
    mode = c[K_MODE]
    with_target = mode == 1.0
    external = c[K_EXTERNAL] != 0.0
    dt, sp1, sp2, noise_std, i_max = c[K_DT], c[K_SP1], c[K_SP2], c[K_NOISE], c[K_IMAX]
    r1, r2, stand, pm_max, target_max, tray = k[4], k[5], k[9], k[10], k[11], k[12]
    nan = np.nan
    h = dt / substeps
    x = state[0:2].copy()
    v = state[2:4].copy()
    memory = state[S_MEMORY:S_MEMORY + 4]
    coil, sensor1, sensor2 = c[K_COIL], c[K_SENSOR1], c[K_SENSOR2]
    for i in range(n_ticks):
        fault = state[S_FAULT]
        # Laser sensors (eq. 2, 6 inputs), with seeded detection error (drawn even when a sensor
        # has failed: the random stream does not depend on the injections).
        zm1 = x[0] + noise_std * noise[i, 0]
        zm2 = x[1] + noise_std * noise[i, 1]
        if sensor1 != SENSOR_OK:  # held at the controller's last reading, or at the window's edge
            zm1 = memory[0] if sensor1 == SENSOR_DROPOUT else pm_max
        if sensor2 != SENSOR_OK:
            zm2 = memory[1] if sensor2 == SENSOR_DROPOUT else target_max
        demand = controller_tick(c, zm1, zm2, memory)
        if external:
            demand = command[0]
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
            if x[0] <= r1 + CONTACT_M:
                alarm = raise_flag(alarm, ALARM_PM_AT_FACE)
            if with_target and x[1] - x[0] <= r1 + r2 + CONTACT_M:
                alarm = raise_flag(alarm, ALARM_PM_ON_TARGET)
            if with_target and x[1] >= stand - CONTACT_M:
                alarm = raise_flag(alarm, ALARM_TARGET_ON_STAND)
        row = out[i]
        row[C_Z1] = x[0]
        row[C_V1] = v[0]
        row[C_ZM1] = zm1
        row[C_SP1] = sp1
        row[C_E1] = x[0] - sp1
        row[C_GAP_EM] = x[0] - r1
        row[C_I] = current
        row[C_MODE] = mode
        row[C_FAULT] = fault
        row[C_ALARM] = alarm
        if with_target:
            row[C_Z2] = x[1]
            row[C_V2] = v[1]
            row[C_ZM2] = zm2
            row[C_SP2] = sp2
            row[C_E2] = x[1] - sp2
            row[C_GAP_PT] = (x[1] - r2) - (x[0] + r1)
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
        if x[0] > pm_max:
            state[S_FAULT] = raise_flag(state[S_FAULT], FAULT_PM_DROPPED)
        elif with_target and x[1] > target_max:
            state[S_FAULT] = raise_flag(state[S_FAULT], FAULT_TARGET_DROPPED)
        if state[S_FAULT] != 0.0:
            if has_flag(state[S_FAULT], FAULT_PM_DROPPED):  # to the tray, or onto the target below
                x[0] = min(tray, x[1] - r1 - r2) if with_target else tray
            if has_flag(state[S_FAULT], FAULT_TARGET_DROPPED):
                x[1] = tray
            v[:] = 0.0
    state[0:2] = x
    state[2:4] = v


def _mm(value: float) -> float:
    return value * MM


SINGLE = ModeSpec(
    name="single",
    description="EM holds the PM alone: plant eq. (1), PD control eq. (2), gains of Sec. III-B.",
    setpoints=(
        SettingSpec("z1", "m", _mm(12.0), _mm(22.0), _mm(17.61), "PM reference Z~10 (Sec. III-B: 17.61 mm)", display="mm"),
    ),
    absent=("position/z2", "velocity/z2", "measured/z2", "setpoint/z2", "error/z2", "gap/pm_target"),
    absent_inputs=("force/target",),
    gains=(
        SettingSpec("i0", "A", 0.0, 1.0, 0.30, "equilibrium current I0 (Sec. III-B)"),
        SettingSpec("k1", "A/m", 0.0, 400.0, 125.0, "position gain K1 (Sec. III-B)"),
        SettingSpec("k2", "A s/m", 0.0, 20.0, 3.0, "velocity gain K2 (Sec. III-B)"),
    ),
)

EXTERNAL = ModeSpec(
    name="external",
    description=(
        "The PM alone (plant eq. 1) under an external controller (twin.external): each tick it "
        "gets the laser readings measured/z1 and measured/z2 and answers the coil current. The "
        "PD of eq. (2) runs alongside with single's setpoint and gains, and takes over if the "
        "controller is lost."
    ),
    setpoints=SINGLE.setpoints,
    gains=SINGLE.gains,
    shares="single",
    absent=SINGLE.absent,
    absent_inputs=SINGLE.absent_inputs,
)

INDIRECT = ModeSpec(
    name="indirect",
    description=(
        "PM holds the target: plant eqs. (4)-(5), control eq. (6), Tables 2-3 row alpha. The user "
        "commands the target's position z2; the PM's reference Z~10 and the current I0 are the "
        "equilibrium that holds the target there (eq. 4 with both bodies at rest), as the paper's "
        "Table 2 pairs them: z2 = 35.89 mm gives 17.41 mm and 0.40 A."
    ),
    setpoints=(
        SettingSpec(
            "z1", "m", _mm(12.0), _mm(22.0), _mm(17.41),
            "PM reference Z~10, derived from setpoint.z2: the PM position of the equilibrium (Table 2)",
            derived=True, display="mm",
        ),
        SettingSpec(
            "z2", "m", _mm(30.5), _mm(36.8), _mm(35.89),
            "target reference Z~20 (Table 2 alpha); travel chosen so that the derived PM reference stays in its 12..22 mm",
            display="mm",
        ),
    ),
    gains=(
        SettingSpec(
            "i0", "A", 0.0, 1.0, 0.40, "equilibrium current I0, derived from setpoint.z2 (Table 2)", derived=True,
        ),
        SettingSpec("k1", "A/m", 0.0, 400.0, 70.0, "K1 (Table 3 alpha)"),
        # Table 3 prints K2 in A/m and K3 in A s/m, but in eq. (6) z* is a length that K1
        # turns into amperes, so K2 is dimensionless and K3 is in s. Only this reading
        # stabilizes the pair (tests/test_balls.py shows both readings).
        SettingSpec("k2", "1", 0.0, 50.0, 6.50, "K2, PM-target distance gain of z* (Table 3 alpha; dimensionless)"),
        SettingSpec("k3", "s", 0.0, 1.0, 0.13, "K3, PM-target relative-velocity gain of z* (Table 3 alpha)"),
        SettingSpec("k4", "A s/m", -20.0, 20.0, -2.5, "K4, PM velocity gain (Table 3 alpha)"),
    ),
)

CHANNELS = (
    ChannelSpec("position/z1", "m", "PM centre below the EM face charge", display="mm"),
    ChannelSpec("position/z2", "m", "target centre below the EM face charge (NaN in single)", display="mm"),
    ChannelSpec("velocity/z1", "m/s", "PM velocity, downward", display="mm/s"),
    ChannelSpec("velocity/z2", "m/s", "target velocity, downward", display="mm/s"),
    ChannelSpec("measured/z1", "m", "PM laser sensor reading, with detection error (held while dropped out)", display="mm"),
    ChannelSpec("measured/z2", "m", "target laser sensor reading, with detection error (held while dropped out)", display="mm"),
    ChannelSpec("setpoint/z1", "m", "PM reference Z~10", display="mm"),
    ChannelSpec("setpoint/z2", "m", "target reference Z~20", display="mm"),
    ChannelSpec("error/z1", "m", "PM position minus its reference (z1^eps)", display="µm"),
    ChannelSpec("error/z2", "m", "target position minus its reference (z2^eps)", display="µm"),
    ChannelSpec("gap/em_pm", "m", "EM face to PM surface, z1 - r1", display="mm"),
    ChannelSpec("gap/pm_target", "m", "PM surface to target surface, (z2 - r2) - (z1 + r1)", display="mm"),
    ChannelSpec("current/coil", "A", "EM coil current I, after the amplifier's limits", display="mA"),
    ChannelSpec("mode", "1", "controller mode index: 0 single, 1 indirect, 2 external"),
    ChannelSpec("fault", "1", "latched fault bits: 1 PM dropped, 2 target dropped (RigInfo.faults)"),
    ChannelSpec("alarm", "1", "alarm bits: 1 PM at the face, 2 PM on the target, 4 target on its stand, 8 coil saturated, "
                "16 coil failed, 32 sensor dropout, 64 sensor at range (RigInfo.alarms)"),
)
assert len(CHANNELS) == N_CHANNELS

PARAMS = (
    SettingSpec("sensor_noise", "1", 0, 1, 1, "laser sensor detection error on/off", kind="bool"),
    SettingSpec(
        "sensor_noise_std_m", "m", 0.0, 1e-4, 10e-6,
        "Choice: Gaussian detection error, sigma 10 um, so that 3 sigma is the paper's +-30 um "
        "(Sec. III-B) and the PM's jitter matches the 10 um seen in Fig. 3",
        display="µm", resolution=1e-7,
    ),
    SettingSpec(
        "velocity_filter_hz", "Hz", 10.0, 500.0, 200.0,
        "Choice: the paper uses velocities without saying how they are measured; the twin "
        "differentiates the sensor reading and low-passes it at this cut-off",
    ),
    SettingSpec(
        "current_limit_a", "A", 0.1, 3.0, 1.0,
        "Choice: unipolar amplifier 0..1 A (the paper's currents stay within 0.02-0.45 A)",
    ),
    SettingSpec(
        "initial_z1_m", "m", _mm(6.0), _mm(25.0), _mm(17.0),
        "Choice: PM held at rest here and released at t = 0 ('near the magnet', Fig. 3)",
        display="mm",
    ),
    SettingSpec(
        "target_stand_z_m", "m", _mm(28.0), _mm(50.0), _mm(36.89),
        "Choice: the target rests on a stand 1 mm below its alpha reference until lifted (Fig. 8); "
        "a stand beyond the target's sensor window (45 mm) leaves a falling target out of sight: dropped",
        display="mm",
    ),
)

DISTURBANCES = (
    # The default is the pulse a client offers first: 5 mN, a fifth of the PM's weight (25.7 mN)
    # and 0.4 of the target's (12.4 mN): a visible kick that the PD rejects in ~0.2 s.
    SettingSpec("force/pm", "N", -0.05, 0.05, 0.005, "external force on the PM, downward", display="mN"),
    SettingSpec("force/target", "N", -0.05, 0.05, 0.005, "external force on the target, downward", display="mN"),
)

INFO = RigInfo(
    name="balls",
    title="Indirect suspension (EM - PM ball - target ball)",
    description=(
        "An electromagnet levitates a permanent-magnet ball by PD control; in 'indirect' the "
        "PM ball in turn holds a magnetic target ball. Magnetic-charge model, one vertical axis."
    ),
    source="Yamamoto, Kimura, Hikihara: A Study on Indirect Suspension of Magnetic Target by "
    "Actively Controlled Permanent Magnet",
    # Choice: 1 kHz, a common rate for such lab rigs; 20x the fastest closed-loop pole (98 rad/s).
    tick_rate_hz=1000.0,
    channels=CHANNELS,
    modes=(SINGLE, INDIRECT, EXTERNAL),
    params=PARAMS,
    disturbances=DISTURBANCES,
    injections=INJECTIONS,
    faults=(*FAULTS, CONTROLLER_LOST),
    alarms=(*ALARMS, CONTROLLER_LATE),
    max_speed=100.0,
)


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

    def __init__(self, params: BallsParams | None = None, indirect_references: tuple[float, float] | None = None) -> None:
        """``indirect_references``: (Z~10 in m, I0 in A) held fixed in indirect mode instead of the
        equilibrium derived from the target's setpoint. Table 2's rows beta and gamma are such
        pairs: the experiment's references (beta) and the ones the paper computed to match it
        (gamma) are not equilibria of eqs. (4)-(5), so the bodies settle off them (Sec. IV-E).
        The REST service always derives them; ``maglev-twin reproduce`` uses this."""
        self.params = params or BallsParams()
        self.indirect_references = indirect_references
        p = self.params
        self._constants = np.array(
            [
                p.g_m_s2, p.pm_em_coefficient_n_m2_a, p.target_em_coefficient_n_m2_a,
                p.pm_target_coefficient_n_m2, p.r1_m, p.r2_m, p.m1_kg, p.m2_kg,
                p.charge_distance_min_m, 0.0, p.pm_sensor_max_m, p.target_sensor_max_m, p.tray_z_m,
            ]
        )

    # ------------------------------------------------------------------------------ settings
    def complete_settings(self, settings: Settings, changed: frozenset[str], check: bool = True) -> Settings:
        """Indirect: the PM reference and I0 follow the target's setpoint (the equilibrium of
        eq. 4), refused (409) in indirect mode where that equilibrium is not physical with the
        params as they are now and as they will be after the next reset (a switch to indirect
        with such params is refused too)."""
        sp = settings.setpoints["indirect"]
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
        if self.indirect_references is not None:
            z1, current = self.indirect_references
        setpoints = {**settings.setpoints, "indirect": {**sp, "z1": z1}}
        gains = {**settings.gains, "indirect": {**settings.gains["indirect"], "i0": current}}
        return replace(settings, setpoints=setpoints, gains=gains)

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
        k = self._constants.copy()
        k[9] = settings.active_params["target_stand_z_m"]
        mode = self.info.mode_names.index(settings.mode)
        gains, sp, par = settings.gain, settings.setpoint, settings.active_params
        dt = self.info.dt_s
        c = np.zeros(N_CONTROLLER)
        c[K_MODE], c[K_DT], c[K_ALPHA] = mode, dt, lowpass_alpha(par["velocity_filter_hz"], dt)
        c[K_EXTERNAL] = settings.mode == "external"
        c[K_SP1], c[K_SP2] = sp["z1"], sp.get("z2", 0.0)
        c[K_NOISE], c[K_IMAX] = par["sensor_noise_std_m"] * par["sensor_noise"], par["current_limit_a"]
        c[K_GAINS:K_GAINS + 5] = [gains["i0"], gains["k1"], gains["k2"], gains.get("k3", 0.0), gains.get("k4", 0.0)]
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
            stable, unstable = single_equilibria(self.params, sp["z1"], g["k1"], g["i0"])
            return {"eq3": {"stable_z1_m": stable, "unstable_z1_m": unstable}}
        return {"derived": {"setpoint.z1": sp["z1"], "gains.i0": g["i0"]}}

    def current_law(self, x: np.ndarray, settings: Settings) -> float:
        """The PD law with exact velocities (the continuous controller the paper analyses), A."""
        _, c = self.prepared(settings)
        e1, e2 = x[0] - c[K_SP1], x[1] - c[K_SP2]
        return pd_current(c[K_MODE] == 1.0, c[K_GAINS:K_GAINS + 5], e1, e2, x[2], x[3])

    def plant_rhs(self, x, u, settings):
        k, _ = self.prepared(settings)
        a1, a2 = accelerations(x[0], x[1], float(u[0]), settings.mode == "indirect", k, 0.0, 0.0)
        return np.array([x[2], x[3], a1, a2 if settings.mode == "indirect" else 0.0])

    def plant_jacobian(self, x, u, settings):
        p = self.params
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
        if settings.mode == "external":
            raise ConflictError("operating_point", "mode external: the controller is elsewhere (its model is not the twin's); "
                                                   "analyse single for the plant and the fallback")
        sp = settings.setpoint
        if settings.mode == "single":
            try:
                stable, _ = single_equilibria(self.params, sp["z1"], settings.gain["k1"], settings.gain["i0"])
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
            problems.append(f"pole face: the PM's centre at {z1 * 1e3:.3f} mm would be {(p.r1_m - z1) * 1e3:.3f} mm inside the EM (z1 > r1 = {p.r1_m * 1e3:g} mm)")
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
