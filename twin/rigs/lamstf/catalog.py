"""LAMSTF's catalog: the rig's geometry and choices, its modes, channels, parameters,
disturbances, faults, alarms and injections, and ``INFO`` (the ``RigInfo``).

Cox & Groom, "Implementation of a decoupled controller for a magnetic suspension system using
electromagnets mounted in a planar array"; the map of
the rig (frame, axes, signs, sensors, modes) is ``twin.rigs.lamstf``'s docstring.
"""

from __future__ import annotations

from twin.catalog import ChannelSpec, FlagSpec, ModeSpec, RigInfo, SettingSpec, injection
from twin.external import CONTROLLER_LATE, CONTROLLER_LOST
from twin.rigs.lamstf.model import AXES, COMPONENTS, ROLL_OFF_RAD_S, LamstfParams, design_gains
from twin.rigs.lamstf.paper import DESIGN_OMEGA_RAD_S, DESIGN_ZETA

# ------------------------------------------------------------------------ geometry and choices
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
CONTACT_M = 1e-9
"""Within this of the support (m) the element rests on it (the alarm on_support)."""


# ------------------------------------------------------------------------ faults and alarms
SENSOR_PLACES = ("vertical, front", "vertical, rear", "horizontal, front", "horizontal, rear", "axial")
FAULTS = (
    *(FlagSpec(f"sensor_{k}_lost",
               f"shadow sensor {k} ({where}) lost: beyond its +-1 mm linear range, saturated or dropped out; its last valid reading is held")
      for k, where in enumerate(SENSOR_PLACES, start=1)),
    FlagSpec("element_lost", "element lost: beyond the field model's reach (5 mm, 0.1 rad); amplifiers off, it fell onto its support"),
)
FAULT_ELEMENT_LOST = 1 << 5
"""``fault`` bit of element_lost; bits 0-4 (1 << (k - 1)) are the sensors k lost."""
ALARMS = (
    FlagSpec("coil_saturated", "a coil current demand outside the amplifiers' +-limit"),
    FlagSpec("on_support", "the element rests on its support (not levitated)"),
    FlagSpec("coil_failed", "a coil current does not follow its demand: the coil open or its amplifier stuck at the limit"),
)
ALARM_COIL_SATURATED, ALARM_ON_SUPPORT, ALARM_COIL_FAILED = 1, 2, 4
INJECTIONS = (
    *(injection(f"coil_{k}_open", f"coil {k} open", f"coil {k} open: its current stays at 0 A whatever the demand", "coil_failed") for k in range(1, 6)),
    *(injection(f"coil_{k}_stuck_at_limit", f"coil {k} amplifier stuck at its limit", f"coil {k}'s amplifier stuck at +params.current_limit_a", "coil_failed")
      for k in range(1, 6)),
    *(injection(f"sensor_{k}_dropout", f"sensor {k} dropout", f"shadow sensor {k} ({where}) loses its beam: lost at once, its last valid reading held",
                f"sensor_{k}_lost")
      for k, where in enumerate(SENSOR_PLACES, start=1)),
    *(injection(f"sensor_{k}_saturated", f"sensor {k} saturated",
                f"shadow sensor {k} ({where}) reads the end of its +-1 mm range: out of range, lost, its last valid reading held", f"sensor_{k}_lost")
      for k, where in enumerate(SENSOR_PLACES, start=1)),
)

# ---------------------------------------------------------------------------------- settings
P_DEFAULT = LamstfParams()
OMEGA_RANGE_RAD_S = (10.0, 300.0)
"""Design frequencies accepted, rad/s: Table 2 spans 10 to 150; beyond 300 the roll-off (750 rad/s)
and the 1 kHz sampling leave no room. Accepted is not stable: below about 25 rad/s for pitch and x
together the coupled pitch/x loop has a real pole in the right half plane (Table 2 at 10 rad/s;
``maglev-twin reproduce``). It is a simulator: such a design may be set, and it falls."""
COUPLED_WARNING = "; below about 25 rad/s for theta_y and x the coupled pitch/x loop is unstable (Table 2)"
ZETA_RANGE = (0.05, 2.0)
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
            SettingSpec(f"omega_{axis}", "rad/s", lo_w, hi_w, DESIGN_OMEGA_RAD_S,
                        f"{axis} design natural frequency (eq. {eq}; Sec. 4: 75 rad/s)" + (COUPLED_WARNING if axis in ("theta_y", "x") else ""),
                        resolution=0.01),
            SettingSpec(f"zeta_{axis}", "1", lo_z, hi_z, DESIGN_ZETA, f"{axis} design damping ratio (eq. {eq}; Sec. 4: 0.707)", resolution=0.001),
            SettingSpec(f"p_{axis}", p_unit, float(p_lo[k]), float(p_hi[k]), float(p_def[k]),
                        f"{axis} position gain P (eqs. 17-21); set it or omega/zeta: the two always agree",
                        display=p_display, resolution=float(p_def[k]) * 1e-5),
            SettingSpec(f"r_{axis}", r_unit, float(r_lo[k]), float(r_hi[k]), float(r_def[k]),
                        f"{axis} rate gain R (eqs. 17-21); set it or omega/zeta: the two always agree",
                        display=r_display, resolution=float(r_def[k]) * 1e-5),
        ]
    specs.append(SettingSpec("roll_off", "rad/s", 100.0, 5000.0, ROLL_OFF_RAD_S, "roll-off omega_r of each lead network (eq. 35; Sec. 4: 750 rad/s)",
                             resolution=1.0))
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
      for k, where in enumerate(("vertical, front: z - a sin theta_y", "vertical, rear: z + a sin theta_y", "horizontal, front", "horizontal, rear",
                                 "axial, end face"), start=1)),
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
    SettingSpec("mass_kg", "kg", 11.062e-3, 44.248e-3, 22.124e-3, "the element's mass m_c (Table A1: 22.124 g)", display="g",
                resolution=1e-6, calibrated=True),
    SettingSpec("magnetization_a_m", "A/m", 3.8925e5, 1.557e6, 7.785e5, "the core's magnetization M_x (Table A1: 7.785e5 A/m)",
                resolution=10.0, calibrated=True),
    *(SettingSpec(f"table_scale_{name}", "1", 0.5, 2.0, 1.0,
                  f"Table A3's row {name} as built: the coils' {'field B_' + name if len(name) == 1 else 'gradient B_' + name} there "
                  "is the printed row times this (the printed table is not self-consistent: its second-order gradients leave a "
                  "Laplacian of B_x that is not zero)", resolution=1e-4, calibrated=True)
      for name in COMPONENTS),
)

CALIBRATED = tuple(p.name for p in PARAMS if p.calibrated)
"""The params of the plant as built (``LamstfRig.plant``)."""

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
