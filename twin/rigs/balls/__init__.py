"""Indirect suspension of a magnetic target through an actively controlled permanent magnet.

Yamamoto, Kimura, Hikihara, "A Study on Indirect Suspension of Magnetic Target by Actively
Controlled Permanent Magnet".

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

Where the paper is silent (each choice documented beside its value in ``catalog``): the masses
(derived from the paper's own equilibria), the controller rate (1 kHz), the velocity estimate (a
filtered backward difference), the sensor noise (Gaussian, 3 sigma = the paper's +-30 um), the
current range, the sensor windows, the start positions and the contacts.

The package: ``catalog`` (parameters, modes, channels, ``INFO``), ``kernel`` (the numba plant,
controller and tick loop, and the layouts of their vectors), ``rig`` (``BallsRig`` and the
equilibria), ``paper`` (the published numbers ``maglev-twin reproduce`` checks).
"""

from __future__ import annotations

from twin.rigs.balls.catalog import (
    ALARMS,
    CALIBRATED,
    CHANNELS,
    DISTURBANCES,
    EXTERNAL,
    FAULTS,
    INDIRECT,
    INFO,
    INJECTIONS,
    MM,
    PAPER,
    PARAMS,
    SINGLE,
    BallsParams,
)
from twin.rigs.balls.kernel import (
    K_IMAX,
    N_CHANNELS,
    N_CONTROLLER,
    C,
    S,
    accelerations,
    coil_force,
    controller_tick,
    pd_current,
    pm_target_force,
)
from twin.rigs.balls.rig import BallsRig, indirect_equilibrium, single_equilibria

__all__ = [
    "CALIBRATED", "PAPER", "ALARMS", "CHANNELS", "DISTURBANCES", "EXTERNAL", "FAULTS", "INDIRECT", "INFO", "INJECTIONS", "MM", "PARAMS", "SINGLE",
    "BallsParams", "C", "K_IMAX", "N_CHANNELS", "N_CONTROLLER", "S", "accelerations", "coil_force", "controller_tick",
    "pd_current", "pm_target_force", "BallsRig", "indirect_equilibrium", "single_equilibria",
]
