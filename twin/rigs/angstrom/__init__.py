"""The Angstrom Stage: a 6-DOF platen floating in oil, 12 attract-only actuators, 6 capacitance
probes, squeeze-film damping, feedback linearization.

Ludwick, Trumper, Holmes, "Feedback linearization in a six degree-of-freedom mag-lev stage".

Map of the package
------------------
- ``model``: the paper's mechanics: geometry, dampers, the damping matrix, the platen's inertia;
- ``catalog``: the rig's constants, modes, channels, params, disturbances, injections, faults,
  alarms and ``INFO``;
- ``kernel``: the numba tick kernel (plant integration, sensor and actuator chain, controller)
  and the Layouts of its state, rows and parameter arrays;
- ``rig``: ``AngstromRig`` (settings into the kernel's arrays, the analysis hooks), ``plant_rhs``
  and ``through_1_hz``;
- ``paper``: the paper's published numbers that ``maglev-twin reproduce`` checks.

The names the rest of the code imports from ``twin.rigs.angstrom`` are re-exported here.
"""

from __future__ import annotations

from twin.rigs.angstrom import model
from twin.rigs.angstrom.catalog import (
    ACTUATOR_ERROR_PATTERN,
    ALARM_CURRENT_LIMITED,
    ALARM_PROBE_AT_RANGE,
    AXES,
    CHANNELS,
    DECIMATION,
    FAULT_TOUCHDOWN,
    FIR_TAPS,
    INFO,
    PROBE_ERROR_PATTERN,
    PROBE_RANGE_M,
    RATES,
    TICK_RATE_HZ,
    TRAVEL_M,
    TRAVEL_RAD,
)
from twin.rigs.angstrom.kernel import (
    K_H,
    K_WEIGHT_TRUE,
    PROBE_GAP,
    S_FIR,
    desired_velocities,
    linearizing_currents,
    probe_filter_outputs,
)
from twin.rigs.angstrom.rig import AngstromRig, plant_rhs, through_1_hz

__all__ = [
    "ACTUATOR_ERROR_PATTERN", "ALARM_CURRENT_LIMITED", "ALARM_PROBE_AT_RANGE", "AXES", "CHANNELS", "DECIMATION",
    "FAULT_TOUCHDOWN", "FIR_TAPS", "INFO", "K_H", "K_WEIGHT_TRUE", "PROBE_ERROR_PATTERN", "PROBE_GAP", "PROBE_RANGE_M",
    "RATES", "S_FIR", "TICK_RATE_HZ", "TRAVEL_M", "TRAVEL_RAD", "AngstromRig", "desired_velocities", "linearizing_currents",
    "model", "plant_rhs", "probe_filter_outputs", "through_1_hz",
]
