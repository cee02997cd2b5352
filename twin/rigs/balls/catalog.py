"""The balls rig's catalog: its physical parameters, modes, channels, params, disturbances,
faults, alarms and fault injections, and ``INFO`` (the ``RigInfo`` clients read).

Values come from Yamamoto, Kimura, Hikihara, "A Study on Indirect Suspension of Magnetic Target
by Actively Controlled Permanent Magnet" unless marked as a choice (each choice documented
beside its value).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from twin.catalog import ChannelSpec, FlagSpec, ModeSpec, RigInfo, SettingSpec, injection
from twin.external import CONTROLLER_LATE, CONTROLLER_LOST
from twin.rigs.balls.kernel import (
    ALARM_COIL_FAILED,
    ALARM_COIL_SATURATED,
    ALARM_PM_AT_FACE,
    ALARM_PM_ON_TARGET,
    ALARM_REFERENCES_NOT_EQUILIBRIUM,
    ALARM_SENSOR_AT_RANGE,
    ALARM_SENSOR_DROPOUT,
    ALARM_TARGET_ON_STAND,
    FAULT_PM_DROPPED,
    FAULT_TARGET_DROPPED,
    C,
    pm_target_force,
)

MM = 1e-3


@dataclass(frozen=True)
class BallsParams:
    """Physical parameters. Values from the paper unless marked as a choice. The masses are
    derived when not given: ``dataclasses.replace`` keeps them (a plant as built), a new
    ``BallsParams`` derives them again from its own values."""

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

    m1_kg: float = math.nan
    """PM mass, kg. Derived when not given: the paper gives none, but its simulated PM rests at
    z1 = 17.61 mm with I = I0 = 0.30 A (Sec. III-B), so eq. (1) with z1'' = 0 gives
    M1 = -m4 p0 I0 / (4 pi mu0 g (z10 - r1)^2) = 2.62 g."""
    m2_kg: float = math.nan
    """Target mass, kg. Derived when not given: in Table 2 row alpha both bodies rest at their
    references with I = I0 = 0.40 A, so the target's row of eq. (4) gives M2 = -(F2 + f) / g =
    1.27 g. (The PM's row then balances to 1.5e-5 N, 0.06 % of its weight: the paper's numbers
    are consistent.)"""

    def __post_init__(self) -> None:
        if math.isnan(self.m1_kg):
            gap = self.single_z10_m - self.r1_m
            object.__setattr__(self, "m1_kg", -self.pm_em_coefficient_n_m2_a * self.single_i0_a / (self.g_m_s2 * gap**2))
        if math.isnan(self.m2_kg):
            z1, z2, current = self.alpha_z10_m, self.alpha_z20_m, self.alpha_i0_a
            f2 = self.target_em_coefficient_n_m2_a * current / (z2 - self.r2_m) ** 2
            f = pm_target_force(z1, z2, self.r1_m, self.r2_m, self.pm_target_coefficient_n_m2, 0.0)
            object.__setattr__(self, "m2_kg", -(f2 + f) / self.g_m_s2)


PAPER = BallsParams()
"""The paper's rig: its charges, and the masses they give (above)."""
CALIBRATED = ("p0_wb_a", "m4_wb", "m5_wb", "m1_kg", "m2_kg")
"""The params that are ``BallsParams`` fields: the plant as built (``BallsRig.plant``)."""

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
REFERENCES_NOT_EQUILIBRIUM = FlagSpec(
    "references_not_equilibrium",
    "free references (gains.free_references) that are not the equilibrium for setpoint.z2: the bodies settle off them, "
    "as in Table 2 rows beta and gamma; the offset is the model's, not a fault",
)
"""After CONTROLLER_LATE, so that the bits of the alarms before it keep their values."""
INJECTIONS = (
    injection("coil_open", "EM coil open", "the EM coil open: its current stays at 0 A whatever the demand", "coil_failed"),
    injection("coil_stuck_at_limit", "amplifier stuck at its limit", "the amplifier stuck at its limit: the coil current stays at params.current_limit_a",
              "coil_failed"),
    injection("sensor_z1_dropout", "PM sensor (z1) dropout", "the PM's laser sensor loses its beam: the controller gets its last reading, held",
              "sensor_dropout"),
    injection("sensor_z2_dropout", "target sensor (z2) dropout", "the target's laser sensor loses its beam: its last reading is held", "sensor_dropout"),
    injection("sensor_z1_saturated", "PM sensor (z1) saturated", "the PM's laser sensor reads the far edge of its window, 30 mm", "sensor_at_range"),
    injection("sensor_z2_saturated", "target sensor (z2) saturated", "the target's laser sensor reads the far edge of its window, 45 mm", "sensor_at_range"),
)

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

FREE_REFERENCES = "gains.free_references"
"""The switch that makes indirect's Z~10 and I0 settable (Table 2 rows beta and gamma)."""

INDIRECT = ModeSpec(
    name="indirect",
    description=(
        "PM holds the target: plant eqs. (4)-(5), control eq. (6), Tables 2-3 row alpha. The user "
        "commands the target's position z2; the PM's reference Z~10 and the current I0 are the "
        "equilibrium that holds the target there (eq. 4 with both bodies at rest), as the paper's "
        "Table 2 pairs them: z2 = 35.89 mm gives 17.41 mm and 0.40 A. With gains.free_references "
        "on, Z~10 and I0 are set instead, as in Table 2 rows beta and gamma (not equilibria: the "
        "bodies settle off their references, Sec. IV-E, and the alarm references_not_equilibrium says so)."
    ),
    setpoints=(
        SettingSpec(
            "z1", "m", _mm(12.0), _mm(22.0), _mm(17.41),
            "PM reference Z~10, derived from setpoint.z2: the PM position of the equilibrium (Table 2)",
            derived=True, freed_by=FREE_REFERENCES, display="mm",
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
            freed_by=FREE_REFERENCES,
        ),
        SettingSpec(
            "free_references", "1", 0.0, 1.0, 0.0,
            "off: setpoint.z1 and gains.i0 are derived from setpoint.z2 (the equilibrium of eq. 4); on: "
            "both are set, and keep their values, as Table 2's rows beta and gamma (references that are "
            "not an equilibrium: the bodies settle off them, Sec. IV-E)",
            kind="bool", resolution=1.0,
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
                "16 coil failed, 32 sensor dropout, 64 sensor at range, 128 controller late, 256 references not an equilibrium "
                "(RigInfo.alarms)"),
)
# The kernel writes the channels in its layout C and the flag bits by these names.
assert C.names == tuple(spec.name for spec in CHANNELS)

def _calibrated(name: str, unit: str, description: str, display: str = "") -> SettingSpec:
    """A constant of the plant as built, from half to twice the paper's value (a calibration,
    not a redesign; a charge keeps its sign)."""
    value = getattr(PAPER, name)
    low, high = sorted((value / 2, value * 2))
    return SettingSpec(name, unit, low, high, value, description, display=display, resolution=abs(value) * 1e-4, calibrated=True)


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
    _calibrated("p0_wb_a", "Wb/A", "EM charge per ampere p0 (Sec. III-B: 3.20e-5 Wb/A, from the measured flux distribution)", "µWb/A"),
    _calibrated("m4_wb", "Wb", "PM magnetic charge m4 (Sec. III-B: -6.72e-6 Wb)", "µWb"),
    _calibrated("m5_wb", "Wb", "target magnetic charge m5 (Sec. IV-C: -3.47e-6 Wb)", "µWb"),
    _calibrated("m1_kg", "kg", "PM mass M1 (derived from the paper's single-PM rest: 2.62 g)", display="g"),
    _calibrated("m2_kg", "kg", "target mass M2 (derived from Table 2 row alpha: 1.27 g)", display="g"),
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
    alarms=(*ALARMS, CONTROLLER_LATE, REFERENCES_NOT_EQUILIBRIUM),
    max_speed=100.0,
)


_KERNEL_FLAGS = (
    (FAULTS, {"pm_dropped": FAULT_PM_DROPPED, "target_dropped": FAULT_TARGET_DROPPED}),
    (ALARMS, {"pm_at_face": ALARM_PM_AT_FACE, "pm_on_target": ALARM_PM_ON_TARGET, "target_on_stand": ALARM_TARGET_ON_STAND,
              "coil_saturated": ALARM_COIL_SATURATED, "coil_failed": ALARM_COIL_FAILED, "sensor_dropout": ALARM_SENSOR_DROPOUT,
              "sensor_at_range": ALARM_SENSOR_AT_RANGE}),
)
assert RigInfo.flag_bit(INFO.alarms, REFERENCES_NOT_EQUILIBRIUM.name) == ALARM_REFERENCES_NOT_EQUILIBRIUM
assert all(RigInfo.flag_bit(flags, name) == bit for flags, bits in _KERNEL_FLAGS for name, bit in bits.items())
