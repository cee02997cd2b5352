"""The Angstrom Stage's catalog: its constants, modes, channels, params, disturbances, fault
injections, faults and alarms, and ``INFO`` (the ``RigInfo``). No numba here: the kernel
(``kernel.py``) and the rig (``rig.py``) read these.

Ludwick, Trumper, Holmes, "Feedback linearization in a six degree-of-freedom mag-lev stage".
"""

from __future__ import annotations

import numpy as np

from twin.catalog import ChannelSpec, FlagSpec, ModeSpec, RigInfo, SettingSpec, injection
from twin.external import CONTROLLER_LATE, CONTROLLER_LOST
from twin.rigs.angstrom import model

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
MODE_POSITION, MODE_VELOCITY, MODE_AUTO, MODE_EXTERNAL = 0.0, 1.0, 2.0, 3.0
SUB_VELOCITY, SUB_POSITION = 0.0, 1.0
FAULT_TOUCHDOWN = 1
ALARM_CURRENT_LIMITED, ALARM_PROBE_AT_RANGE, ALARM_ACTUATOR_FAILED, ALARM_SENSOR_DROPOUT = 1, 2, 4, 8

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
        out.append(SettingSpec(a, unit, -limit, limit, 0.0, f"{a} target; +-{limit * 1e6:g} {'urad' if a in ANGULAR else 'um'} travel",
                               display=display, resolution=step))
    return tuple(out)


def _velocity_setpoints() -> tuple[SettingSpec, ...]:
    out = []
    for v in RATES:
        angular = v in ANGULAR
        limit = VMAX_RAD_S / 4 if angular else 50e-6
        unit, display = ("rad/s", "µrad/s") if angular else ("m/s", "µm/s")
        out.append(SettingSpec(v, unit, -limit, limit, 0.0, f"commanded {'rate' if angular else 'velocity'} {v} (open loop: eq. 9 alone)",
                               display=display, resolution=1e-9 if angular else 1e-9))
    return tuple(out)


def _position_gains() -> tuple[SettingSpec, ...]:
    out = []
    for a in AXES:
        out.append(SettingSpec(f"bandwidth_{a}", "Hz", 0.1, 50.0, 5.0, f"{a} loop bandwidth: V_d = 2 pi f e on the linearized 1/s plant (Fig. 9: 5 Hz)",
                               resolution=0.01))
    for a in AXES:
        out.append(SettingSpec(f"integral_{a}", "Hz", 0.0, 5.0, 0.0,
                               f"{a} integral corner: V_d = 2 pi f_bw (e + 2 pi f_i int e); 0: P only ('a proportional controller is sufficient')",
                               resolution=0.01))
    out.append(SettingSpec("scan_speed", "m/s", 0.1 * UM, VMAX_M_S, 2 * UM,
                           "auto: the constant scan velocity towards the target (Fig. 7: 2 um/s); rotations at its travel-scaled equivalent",
                           display="µm/s", resolution=1e-9))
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
    *(ChannelSpec(f"setpoint/{v}", "rad/s" if v in ANGULAR else "m/s", f"commanded {v} (velocity mode)", display="µrad/s" if v in ANGULAR else "µm/s")
      for v in RATES),
    *(ChannelSpec(f"error/{v}", "rad/s" if v in ANGULAR else "m/s", f"{v}: the platen's minus the commanded (velocity mode)",
                  display="µrad/s" if v in ANGULAR else "µm/s") for v in RATES),
    *(ChannelSpec(f"current/a{k}", "A", f"actuator a{k} coil current (after the 12-bit DAC and the amplifier)", display="mA") for k in range(1, 13)),
    *(ChannelSpec(f"submode/{a}", "1", f"{a}: 0 constant velocity, 1 position control", levels=("velocity", "position")) for a in AXES),
    ChannelSpec("mode", "1", "controller mode index: 0 position, 1 velocity, 2 auto, 3 external"),
    ChannelSpec("fault", "1", "latched fault bits: 1 touchdown (RigInfo.faults)"),
    ChannelSpec("alarm", "1", "alarm bits: 1 a current clipped at the amplifier's limit, 2 a probe at the end of its ADC range, "
                "4 an actuator failed, 8 a probe dropped out (RigInfo.alarms)"),
)

PARAMS = (
    SettingSpec("sensor_noise", "1", 0, 1, 1, "probe noise on/off", kind="bool"),
    SettingSpec(
        "probe_noise_std_m", "m", 0.0, 50 * NM, 4.2 * NM,
        "Choice, derived from the paper's result: white noise of 4.2 nm rms per 22.3 kHz sample (0.040 nm/sqrt(Hz)) "
        "puts an axis read by one probe (y), through a 1 Hz filter and the 5 Hz loop, at 0.046 nm rms, the paper's "
        "'about 0.05 nm' (x, read by two probes, 0.033 nm; z by three, 0.027 nm)",
        display="nm", resolution=0.1 * NM,
    ),
    SettingSpec("dac_quantization", "1", 0, 1, 1,
                "the 12-bit DAC's quantization of the actuator currents on/off (its code: 2 current_limit_a / 4096, "
                "0.49 mA at 1 A); off, the currents are exact and the ADC and the probe noise stay as they are "
                "(the paper's rig has the DAC: on)", kind="bool"),
    SettingSpec("adc_quantization", "1", 0, 1, 1,
                "the 16-bit ADC's rounding of the probe readings to its 1.53 nm code on/off; off, the readings are exact "
                "(the paper's rig has the ADC: on; maglev-twin fit's model runs without it, so that it is smooth in the params)",
                kind="bool"),
    SettingSpec("current_limit_a", "A", 0.1, 2.0, 1.0, "Choice: amplifiers of 0..1 A, the low-current region of eq. (1) ('less than about 1 A')"),
    SettingSpec("preload_n", "N", 0.05, 2.0, 0.25,
                "Choice: every actuator pair pulls with at least this force, so that eq. (10)'s square root stays smooth "
                "('normal operating forces are less than 1 N')", display="mN", resolution=1e-4),
    SettingSpec("actuator_null_gap_error_m", "m", -30 * UM, 30 * UM, 0.0,
                "model mismatch: the true actuator null gaps are 300 um + this x a fixed pattern of +-1, +-0.5 (the model keeps 300 um)",
                display="µm", resolution=0.01 * UM, calibrated=True),
    SettingSpec("probe_null_gap_error_m", "m", -20 * UM, 20 * UM, 0.0,
                "model mismatch: the true probe null gaps are 100 um + this x a fixed pattern (the model keeps 100 um)",
                display="µm", resolution=0.01 * UM, calibrated=True),
    SettingSpec("buoyancy_fraction", "1", 0.9, 0.999, model.BUOYANCY_FRACTION,
                "the fraction of the platen's weight the oil carries, as built ('better than 98 %'; the controller assumes 98 %)",
                resolution=1e-4, calibrated=True),
    SettingSpec("force_constant_n_m2_a2", "N m^2/A^2", 1.25e-6, 5e-6, model.FORCE_CONSTANT_N_M2_A2,
                "C of eq. (1) as built (the paper: 2.5e-6 N m^2/A^2; the controller's C_hat keeps it)", display="µN m^2/A^2",
                resolution=1e-10, calibrated=True),
)

DISTURBANCES = (
    # Up to 50 N and 2.5 N m: beyond what the loop holds (its V_d cap limits the controller's force
    # to B_hat V_d, ~13 N along x at the nominal pose; an actuator gives ~28 N at 1 A), so that a
    # disturbance can push the platen off its probes' range (alarm probe_at_range) or down.
    *(SettingSpec(f"force/{a}", "N", -50.0, 50.0, 0.01, f"external force along {a}", display="mN", resolution=1e-5) for a in AXES[:3]),
    *(SettingSpec(f"torque/{a}", "N m", -2.5, 2.5, 1e-3, f"external torque about {a[-1]}", display="mN m", resolution=1e-6) for a in AXES[3:]),
)
INJECTIONS = (
    *(injection(f"actuator_{k}_open", f"actuator a{k} open", f"actuator a{k}'s coil open: its current stays at 0 A whatever the demand", "actuator_failed")
      for k in range(1, 13)),
    *(injection(f"actuator_{k}_stuck_at_limit", f"actuator a{k} stuck at its limit", f"actuator a{k}'s amplifier stuck at params.current_limit_a",
                "actuator_failed")
      for k in range(1, 13)),
    *(injection(f"probe_{k}_dropout", f"probe c{k} dropout", f"probe c{k} loses its signal: the ADC keeps its last sample", "sensor_dropout")
      for k in range(1, 7)),
    *(injection(f"probe_{k}_saturated", f"probe c{k} saturated", f"probe c{k} reads the far end of its +-50 um ADC range", "probe_at_range")
      for k in range(1, 7)),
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
