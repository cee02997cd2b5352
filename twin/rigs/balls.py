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

import math
from dataclasses import dataclass

import numpy as np
from numba import njit
from scipy.optimize import fsolve

from twin.catalog import ChannelSpec, ModeSpec, RigInfo, SettingSpec
from twin.commands import Settings
from twin.errors import ConflictError
from twin.rig import OperatingPoint, Rig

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
@njit(cache=True)
def pm_target_force(z1: float, z2: float, r1: float, r2: float, c45: float, d_min: float) -> float:
    """f1 + f2 + f3 + f4 of eq. (5), N: the PM-target interaction (negative pulls the target up)."""
    d11 = max(z2 - r2 - z1 + r1, d_min)  # PM top charge to target top charge
    d12 = max(z2 + r2 - z1 + r1, d_min)  # PM top to target bottom
    d21 = max(z2 - r2 - z1 - r1, d_min)  # PM bottom to target top
    d22 = max(z2 + r2 - z1 - r1, d_min)  # PM bottom to target bottom
    return c45 * (1.0 / d11**2 - 1.0 / d12**2 - 1.0 / d21**2 + 1.0 / d22**2)


@njit(cache=True)
def accelerations(z1, z2, current, with_target, k, f_dist1, f_dist2):
    """Accelerations (m/s^2, downward) of the PM and the target, eqs. (1) and (4).

    ``k`` holds the constants in ``BallsRig._constants`` order; ``f_dist*`` are disturbance
    forces, N, downward.
    """
    g, c4, c5, c45, r1, r2, m1, m2, d_min = k[0], k[1], k[2], k[3], k[4], k[5], k[6], k[7], k[8]
    f1 = c4 * current / max(z1 - r1, d_min) ** 2
    if not with_target:
        return g + (f1 + f_dist1) / m1, 0.0
    f2 = c5 * current / max(z2 - r2, d_min) ** 2
    f = pm_target_force(z1, z2, r1, r2, c45, d_min)
    return g + (f1 - f + f_dist1) / m1, g + (f2 + f + f_dist2) / m2


@njit(cache=True)
def _resolve_contacts(x, with_target, k):
    """Inelastic stops: the PM at the EM face (z = 0), the target on its stand and against the
    PM. A body held by a stop does not yield; otherwise the overlap is shared by mass."""
    r1, r2, m1, m2, stand = k[4], k[5], k[6], k[7], k[9]
    if x[0] < r1:
        x[0] = r1
        if x[2] < 0.0:
            x[2] = 0.0
    if not with_target:
        return
    if x[1] > stand:
        x[1] = stand
        if x[3] > 0.0:
            x[3] = 0.0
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
        if x[2] > x[3]:  # closing: the two move on together (momentum kept unless a stop holds)
            v = 0.0 if pm_held or target_held else (m1 * x[2] + m2 * x[3]) / (m1 + m2)
            x[2] = v
            x[3] = v


@njit(cache=True)
def _plant_step(x, h, current, with_target, k, fd1, fd2):
    """One RK4 step of length h (s) of the mechanical state x = [z1, z2, v1, v2] in place."""
    z1, z2, v1, v2 = x[0], x[1], x[2], x[3]
    a1, b1 = accelerations(z1, z2, current, with_target, k, fd1, fd2)
    a2, b2 = accelerations(z1 + 0.5 * h * v1, z2 + 0.5 * h * v2, current, with_target, k, fd1, fd2)
    a3, b3 = accelerations(
        z1 + 0.5 * h * (v1 + 0.5 * h * a1), z2 + 0.5 * h * (v2 + 0.5 * h * b1), current, with_target, k, fd1, fd2
    )
    a4, b4 = accelerations(
        z1 + h * (v1 + 0.5 * h * a2), z2 + h * (v2 + 0.5 * h * b2), current, with_target, k, fd1, fd2
    )
    # RK4 for z'' = a(z): position uses v and the first three stages (classic Nystrom form).
    x[0] = z1 + h * v1 + h * h / 6.0 * (a1 + a2 + a3)
    x[1] = z2 + h * v2 + h * h / 6.0 * (b1 + b2 + b3)
    x[2] = v1 + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    x[3] = v2 + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)


# Channel columns, in BallsRig.info.channels order.
(C_Z1, C_Z2, C_V1, C_V2, C_ZM1, C_ZM2, C_SP1, C_SP2, C_E1, C_E2, C_GAP_EM, C_GAP_PT, C_I, C_MODE, C_FAULT) = range(15)
N_CHANNELS = 15
FAULT_PM_DROPPED = 1
FAULT_TARGET_DROPPED = 2


@njit(cache=True, nogil=True)  # nogil: experiments may run beside the live twin
def _advance(state, n_ticks, dt, substeps, k, c, dist, noise, out):
    """Run n_ticks controller ticks in place on ``state``; write one row of ``out`` per tick.

    c = [mode, i0, k1, k2, k3, k4, setpoint1, setpoint2, filter_alpha, noise_std, current_max].
    """
    mode = int(c[0])
    with_target = mode == 1
    i0, k1, k2, k3, k4, sp1, sp2 = c[1], c[2], c[3], c[4], c[5], c[6], c[7]
    alpha, noise_std, i_max = c[8], c[9], c[10]
    r1, r2, pm_max, target_max, tray = k[4], k[5], k[10], k[11], k[12]
    nan = np.nan
    h = dt / substeps
    x = state[0:4].copy()
    for i in range(n_ticks):
        fault = state[8]
        # Laser sensors (eq. 2, 6 inputs), with seeded detection error.
        zm1 = x[0] + noise_std * noise[i, 0]
        zm2 = x[1] + noise_std * noise[i, 1]
        # Velocity estimate: backward difference through a first-order low-pass.
        state[6] += alpha * ((zm1 - state[4]) / dt - state[6])
        state[7] += alpha * ((zm2 - state[5]) / dt - state[7])
        state[4] = zm1
        state[5] = zm2
        e1 = zm1 - sp1
        if with_target:
            e2 = zm2 - sp2
            z_star = k2 * (e2 - e1) + k3 * (state[7] - state[6])  # eq. (6)
            current = i0 + k1 * (e1 - z_star) + k4 * state[6]
        else:
            current = i0 + k1 * e1 + k2 * state[6]  # eq. (2)
        current = min(max(current, 0.0), i_max)
        if fault != 0.0:
            current = 0.0  # a dropped ball trips the amplifier
        row = out[i]
        row[C_Z1] = x[0]
        row[C_V1] = x[2]
        row[C_ZM1] = zm1
        row[C_SP1] = sp1
        row[C_E1] = x[0] - sp1
        row[C_GAP_EM] = x[0] - r1
        row[C_I] = current
        row[C_MODE] = mode
        row[C_FAULT] = fault
        if with_target:
            row[C_Z2] = x[1]
            row[C_V2] = x[3]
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
            _plant_step(x, h, current, with_target, k, dist[0], dist[1])
            _resolve_contacts(x, with_target, k)
        if x[0] > pm_max:
            state[8] = FAULT_PM_DROPPED
        elif with_target and x[1] > target_max:
            state[8] = FAULT_TARGET_DROPPED
        if state[8] != 0.0:
            if state[8] == FAULT_PM_DROPPED:  # falls to the tray, or onto the target if one is below
                x[0] = min(tray, x[1] - r1 - r2) if with_target else tray
            x[1] = tray if state[8] == FAULT_TARGET_DROPPED else x[1]
            x[2] = 0.0
            x[3] = 0.0
    state[0:4] = x


def _mm(value: float) -> float:
    return value * MM


SINGLE = ModeSpec(
    name="single",
    description="EM holds the PM alone: plant eq. (1), PD control eq. (2), gains of Sec. III-B.",
    setpoints=(
        SettingSpec("z1", "m", _mm(12.0), _mm(22.0), _mm(17.61), "PM reference Z~10 (Sec. III-B: 17.61 mm)"),
    ),
    gains=(
        SettingSpec("i0", "A", 0.0, 1.0, 0.30, "equilibrium current I0 (Sec. III-B)"),
        SettingSpec("k1", "A/m", 0.0, 400.0, 125.0, "position gain K1 (Sec. III-B)"),
        SettingSpec("k2", "A s/m", 0.0, 20.0, 3.0, "velocity gain K2 (Sec. III-B)"),
    ),
)

INDIRECT = ModeSpec(
    name="indirect",
    description="PM holds the target: plant eqs. (4)-(5), control eq. (6), Tables 2-3 row alpha.",
    setpoints=(
        SettingSpec("z1", "m", _mm(12.0), _mm(22.0), _mm(17.41), "PM reference Z~10 (Table 2 alpha)"),
        SettingSpec("z2", "m", _mm(28.0), _mm(36.8), _mm(35.89), "target reference Z~20 (Table 2 alpha); below the stand"),
    ),
    gains=(
        SettingSpec("i0", "A", 0.0, 1.0, 0.40, "equilibrium current I0 (Table 2 alpha)"),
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
    ChannelSpec("position/z1", "m", "PM centre below the EM face charge"),
    ChannelSpec("position/z2", "m", "target centre below the EM face charge (NaN in single)"),
    ChannelSpec("velocity/z1", "m/s", "PM velocity, downward"),
    ChannelSpec("velocity/z2", "m/s", "target velocity, downward"),
    ChannelSpec("measured/z1", "m", "PM laser sensor reading, with detection error"),
    ChannelSpec("measured/z2", "m", "target laser sensor reading, with detection error"),
    ChannelSpec("setpoint/z1", "m", "PM reference Z~10"),
    ChannelSpec("setpoint/z2", "m", "target reference Z~20"),
    ChannelSpec("error/z1", "m", "PM position minus its reference (z1^eps)"),
    ChannelSpec("error/z2", "m", "target position minus its reference (z2^eps)"),
    ChannelSpec("gap/em_pm", "m", "EM face to PM surface, z1 - r1"),
    ChannelSpec("gap/pm_target", "m", "PM surface to target surface, (z2 - r2) - (z1 + r1)"),
    ChannelSpec("current/coil", "A", "EM coil current I, after the amplifier's limits"),
    ChannelSpec("mode", "1", "controller mode index: 0 single, 1 indirect"),
    ChannelSpec("fault", "1", "0 ok, 1 PM dropped, 2 target dropped"),
)
assert len(CHANNELS) == N_CHANNELS

PARAMS = (
    SettingSpec("sensor_noise", "1", 0, 1, 1, "laser sensor detection error on/off", kind="bool"),
    SettingSpec(
        "sensor_noise_std_m", "m", 0.0, 1e-4, 10e-6,
        "Choice: Gaussian detection error, sigma 10 um, so that 3 sigma is the paper's +-30 um "
        "(Sec. III-B) and the PM's jitter matches the 10 um seen in Fig. 3",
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
        "initial_z1_m", "m", _mm(8.0), _mm(25.0), _mm(17.0),
        "Choice: PM held at rest here and released at t = 0 ('near the magnet', Fig. 3)",
    ),
    SettingSpec(
        "target_stand_z_m", "m", _mm(28.0), _mm(50.0), _mm(36.89),
        "Choice: the target rests on a stand 1 mm below its alpha reference until lifted (Fig. 8); "
        "a stand beyond the target's sensor window (45 mm) leaves a falling target out of sight: dropped",
    ),
)

DISTURBANCES = (
    SettingSpec("force/pm", "N", -0.05, 0.05, 0.0, "external force on the PM, downward"),
    SettingSpec("force/target", "N", -0.05, 0.05, 0.0, "external force on the target, downward"),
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
    modes=(SINGLE, INDIRECT),
    params=PARAMS,
    disturbances=DISTURBANCES,
)


class BallsRig(Rig):
    """The EM - PM - target rig of the paper, modes ``single`` and ``indirect``."""

    info = INFO
    state_names = ("z1", "z2", "v1", "v2", "zm1_prev", "zm2_prev", "v1_est", "v2_est", "fault")
    plant_state_names = ("z1", "z2", "v1", "v2")
    input_names = ("current",)
    fault_names = {FAULT_PM_DROPPED: "dropped: PM left its sensor window", FAULT_TARGET_DROPPED: "dropped: target left its sensor window"}
    substeps = 2
    """Plant RK4 steps per 1 ms tick: 0.5 ms steps, |lambda| h < 0.05 for the fastest pole."""

    def __init__(self, params: BallsParams | None = None) -> None:
        self.params = params or BallsParams()
        p = self.params
        self._constants = np.array(
            [
                p.g_m_s2, p.pm_em_coefficient_n_m2_a, p.target_em_coefficient_n_m2_a,
                p.pm_target_coefficient_n_m2, p.r1_m, p.r2_m, p.m1_kg, p.m2_kg,
                p.charge_distance_min_m, 0.0, p.pm_sensor_max_m, p.target_sensor_max_m, p.tray_z_m,
            ]
        )

    def _constants_for(self, settings: Settings) -> np.ndarray:
        k = self._constants.copy()
        k[9] = settings.active_params["target_stand_z_m"]
        return k

    def _controller_vector(self, settings: Settings) -> np.ndarray:
        mode = self.info.mode_names.index(settings.mode)
        gains, sp, par = settings.gain, settings.setpoint, settings.active_params
        tau = 1.0 / (2 * math.pi * par["velocity_filter_hz"])
        dt = self.info.dt_s
        return np.array(
            [
                mode, gains["i0"], gains["k1"], gains["k2"], gains.get("k3", 0.0), gains.get("k4", 0.0),
                sp["z1"], sp.get("z2", 0.0), dt / (tau + dt),
                par["sensor_noise_std_m"] * par["sensor_noise"], par["current_limit_a"],
            ]
        )

    def initial_state(self, settings: Settings) -> np.ndarray:
        z2 = settings.active_params["target_stand_z_m"]
        z1 = settings.active_params["initial_z1_m"]
        if settings.mode == "indirect":  # a PM released below the target's top rests on it
            z1 = min(z1, z2 - self.params.r1_m - self.params.r2_m)
        return np.array([z1, z2, 0.0, 0.0, z1, z2, 0.0, 0.0, 0.0])

    def steady_state(self, point: OperatingPoint, settings: Settings) -> np.ndarray:
        z1, z2 = point.state[0], point.state[1]
        return np.array([z1, z2, 0.0, 0.0, z1, z2, 0.0, 0.0, 0.0])

    def analysis_indices(self, settings: Settings) -> tuple[list[int], list[int]]:
        if settings.mode == "single":  # no target: only the PM's states move
            return [0, 2], [0, 2, 4, 6]
        return [0, 1, 2, 3], [0, 1, 2, 3, 4, 5, 6, 7]

    def analysis_extras(self, settings: Settings) -> dict:
        """Eq. (3)'s two equilibria (single mode), m, for the current reference, K1 and I0."""
        if settings.mode != "single":
            return {}
        g = settings.gain  # operating_point has already refused settings without a root
        stable, unstable = single_equilibria(self.params, settings.setpoint["z1"], g["k1"], g["i0"])
        return {"eq3": {"stable_z1_m": stable, "unstable_z1_m": unstable}}

    def on_mode_change(self, state: np.ndarray, settings: Settings) -> np.ndarray:
        return self.initial_state(settings)  # the configuration changed: bodies start afresh

    def advance(self, state, settings, disturbance, n_ticks, rng):
        new_state = state.copy()
        out = np.empty((n_ticks, N_CHANNELS))
        noise = rng.standard_normal((n_ticks, 2))
        _advance(
            new_state, n_ticks, self.info.dt_s, self.substeps, self._constants_for(settings),
            self._controller_vector(settings), np.asarray(disturbance, dtype=float), noise, out,
        )
        return new_state, out

    # ------------------------------------------------------------------------------- analysis
    def current_law(self, x: np.ndarray, settings: Settings) -> float:
        """Continuous PD law of the current mode (eq. 2 or eq. 6) with exact velocities, A."""
        z1, z2, v1, v2 = x
        g, sp = settings.gain, settings.setpoint
        e1 = z1 - sp["z1"]
        if settings.mode == "single":
            return g["i0"] + g["k1"] * e1 + g["k2"] * v1
        z_star = g["k2"] * ((z2 - sp["z2"]) - e1) + g["k3"] * (v2 - v1)
        return g["i0"] + g["k1"] * (e1 - z_star) + g["k4"] * v1

    def plant_rhs(self, x, u, settings):
        k = self._constants_for(settings)
        a1, a2 = accelerations(x[0], x[1], float(u[0]), settings.mode == "indirect", k, 0.0, 0.0)
        return np.array([x[2], x[3], a1, a2])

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

    def feedback_matrix(self, settings):
        g = settings.gain
        if settings.mode == "single":
            return np.array([[g["k1"], 0.0, g["k2"], 0.0]])
        k1, k2, k3, k4 = g["k1"], g["k2"], g["k3"], g["k4"]
        # I = i0 + k1 (1 + k2) e1 - k1 k2 e2 + (k4 + k1 k3) v1 - k1 k3 v2   (eq. 6 expanded)
        return np.array([[k1 * (1 + k2), -k1 * k2, k4 + k1 * k3, -k1 * k3]])

    def operating_point(self, settings):
        sp = settings.setpoint
        if settings.mode == "single":
            try:
                stable, _ = single_equilibria(self.params, sp["z1"], settings.gain["k1"], settings.gain["i0"])
            except ValueError as error:  # e.g. 31 < K1 < 67 A/m at 18.1 mm (Fig. 7)
                raise ConflictError("operating_point", f"{error}: eq. (3) has no real root, the PM cannot be suspended") from None
            x = np.array([stable, settings.active_params["target_stand_z_m"], 0.0, 0.0])
        else:
            def residual(z):
                xx = np.array([z[0], z[1], 0.0, 0.0])
                return self.plant_rhs(xx, [self.current_law(xx, settings)], settings)[2:]

            z = fsolve(residual, [sp["z1"], sp["z2"]], xtol=1e-14)
            x = np.array([z[0], z[1], 0.0, 0.0])
        return OperatingPoint(state=x, inputs=np.array([self.current_law(x, settings)]))


def single_equilibria(params: BallsParams, reference_m: float, k1_a_m: float, i0_a: float) -> tuple[float, float]:
    """Equilibria of eqs. (1)-(2), eq. (3): (Z10^s, Z10^u) in m, stable first.

    Raises:
        ValueError: no equilibrium (negative discriminant), as for 31 < K1 < 67 A/m at
            18.1 mm (Fig. 7).
    """
    a = params.p0_wb_a * params.m4_wb / (8 * math.pi * params.mu0_h_m * params.m1_kg * params.g_m_s2)
    r1 = params.r1_m
    disc = (a * k1_a_m) ** 2 - 2 * a * (i0_a - k1_a_m * reference_m + k1_a_m * r1)
    if disc < 0:
        raise ValueError(f"no equilibrium for reference {reference_m} m, K1 {k1_a_m} A/m, I0 {i0_a} A")
    root = math.sqrt(disc)
    return r1 - a * k1_a_m - root, r1 - a * k1_a_m + root
