"""LAMSTF: a 5-DOF permanent-magnet cylinder levitated over five coils in a planar array.

Cox & Groom, "Implementation of a decoupled controller for a magnetic suspension system using
electromagnets mounted in a planar array". The magnetic
model, the bias currents, the linear plant and the pole-placement design are in
``model``; the paper's published numbers ``paper``; the catalog (modes, channels, settings, flags)
``catalog``; the tick kernel (sensors, lead networks, amplifiers, integration) ``kernel``; the
rig class ``rig``. This package re-exports their public names.

Map of the rig
--------------
Frame (paper Fig. 1): world x, y, z with z up and the origin at the suspension point, 0.1 m above
the coil array; x along the cylinder at rest. Coil k sits at the angle (k - 1) 72 degrees about
z on the 0.1375 m circle (coil 1 on +x, coils 2/5 and 3/4 mirror pairs about the x-z plane), as
the signs of Table A3 place them (K_y of coil 2 > 0, K_x of coil 1 > 0, K_y/K_x = tan 72 deg).

Axes (the paper's order, eqs. 3-7, 10): pitch theta_y and yaw theta_z (rad) of the cylinder's
axis, translations x, y, z (m). Roll about the cylinder's own axis is not controlled and not a
state (see ``model.PLANT_STATE``).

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
and takes over bumplessly if the controller is lost). Analog, digital and external share one
design: the gains are per-axis omega/zeta or P/R (eqs. 30-34), always in agreement, and the
roll-off omega_r of eq. (35).
"""

from twin.rigs.lamstf.catalog import (
    ALARM_COIL_FAILED,
    ALARM_COIL_SATURATED,
    ALARM_ON_SUPPORT,
    ALARMS,
    ANALOG,
    AXIAL_ARM_M,
    CHANNELS,
    CONTACT_M,
    DESIGN_OMEGA_RAD_S,
    DESIGN_ZETA,
    DIGITAL,
    DISTURBANCES,
    EXTERNAL,
    FAULT_ELEMENT_LOST,
    FAULTS,
    GAIN_UNITS,
    GAINS,
    INFO,
    INJECTIONS,
    LOST_ANGLE_RAD,
    LOST_DISTANCE_M,
    OFF,
    OMEGA_RANGE_RAD_S,
    P_DEFAULT_LIMIT_A,
    PARAMS,
    SENSOR_ARM_M,
    SENSOR_PLACES,
    SENSOR_RANGE_M,
    SETPOINTS,
    SUPPORT_Z_M,
    ZETA_RANGE,
)
from twin.rigs.lamstf.kernel import ANALOG_SUBSTEPS, C, S, pose_from_readings, sensor_jacobian, sensor_readings
from twin.rigs.lamstf.model import (
    AXES,
    COIL_TABLE,
    G_STANDARD_M_S2,
    PLANT_STATE,
    ROLL_OFF_RAD_S,
    LamstfParams,
    axis_of,
    b_tilde,
    bias_currents,
    closed_loop_matrix,
    coil_matrix,
    design_gains,
    designed_omega_zeta,
    fields_at,
    lead_controller,
    linear_model,
    plant_constants,
    plant_derivative,
    plant_jacobian,
    plant_rhs,
)
from twin.rigs.lamstf.rig import AGREEMENT_RTOL, LamstfRig, frequency_damping

__all__ = [
    "AGREEMENT_RTOL", "ALARMS", "ALARM_COIL_FAILED", "ALARM_COIL_SATURATED", "ALARM_ON_SUPPORT", "ANALOG", "ANALOG_SUBSTEPS", "AXES",
    "AXIAL_ARM_M", "C", "CHANNELS", "COIL_TABLE", "CONTACT_M", "DESIGN_OMEGA_RAD_S", "DESIGN_ZETA", "DIGITAL", "DISTURBANCES", "EXTERNAL",
    "FAULTS", "FAULT_ELEMENT_LOST", "GAINS", "GAIN_UNITS", "G_STANDARD_M_S2", "INFO", "INJECTIONS", "LOST_ANGLE_RAD", "LOST_DISTANCE_M",
    "OFF", "OMEGA_RANGE_RAD_S", "PARAMS", "PLANT_STATE", "P_DEFAULT_LIMIT_A", "ROLL_OFF_RAD_S", "S", "SENSOR_ARM_M", "SENSOR_PLACES",
    "SENSOR_RANGE_M", "SETPOINTS", "SUPPORT_Z_M", "ZETA_RANGE", "LamstfParams", "LamstfRig", "axis_of", "b_tilde", "bias_currents",
    "closed_loop_matrix", "coil_matrix", "design_gains", "designed_omega_zeta", "fields_at", "frequency_damping", "lead_controller",
    "linear_model", "plant_constants", "plant_derivative", "plant_jacobian", "plant_rhs", "pose_from_readings", "sensor_jacobian",
    "sensor_readings",
]
