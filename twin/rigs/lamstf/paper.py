"""The LAMSTF paper's published numbers that ``maglev-twin reproduce`` checks, as printed.

D. E. Cox, N. J. Groom, "Implementation of a decoupled controller for a magnetic suspension
system using electromagnets mounted in a planar array", NASA Langley Research Center. Pure data: no I/O, nothing of the twin imported.
"""

from __future__ import annotations

from typing import NamedTuple

DESIGN_OMEGA_RAD_S, DESIGN_ZETA = 75.0, 0.707
"""Sec. 4's design example: every pole pair at 75 rad/s, damping 0.707 (Tables 3, 4)."""

TABLE_A2_BIAS_FIELDS: dict[str, float] = {
    # Table A2: fields (T) and gradients (T/m, T/m^2) of the bias currents at the suspension
    # point, keyed by ``model.COIL_TABLE``'s component names.
    "x": -8.1863e-03,
    "xz": 9.6504e-02,
    "xxx": 4.9139e-01,
    "xzx": -2.4689e-04,  # printed as B_xxz (B_ijk = B_ikj)
    "xyy": 9.4051e-01,
    "xzz": -8.9865e-03,
}

TABLE_1_EIGENVALUES_1_S = (-58.7793, 58.7793, -57.8061, 57.8061, 9.7764, -9.7764, 7.9697j, -7.9697j, 0.9556j, -0.9556j)
"""Table 1: the open-loop eigenvalues (1/s), as printed: the two compass-needle modes and y
translation (real pairs, one unstable each), the stable pitch/x coupling and z translation
(imaginary pairs)."""

TABLES_A2_1_RTOL = 1e-3
"""Tables A2 and 1 imply different g (A2 fits 9.8137 m/s^2, Table 1 9.8067: ``model.G_STANDARD_M_S2``);
with one g both reproduce within 0.1 %."""

TABLE_4_FREQUENCY_DAMPING = (
    (85.39, 0.648), (76.91, 0.730), (81.48, 0.703), (81.09, 0.669), (81.50, 0.703),
    (635.2, 1.0), (635.3, 1.0), (635.4, 1.0), (641.4, 1.0), (641.4, 1.0),
)
"""Table 4: (natural frequency in rad/s, damping) of the ten closed-loop poles of the design
example with the lead networks (roll-off 750 rad/s), as printed: five pairs and five real
roll-off poles."""


class CoupledPoles(NamedTuple):
    """One row of Table 2: the SISO design and the two coupled pitch/x poles (frequency, damping)."""

    design_omega_rad_s: float
    design_zeta: float
    coupled_1_rad_s: float
    damping_1: float
    coupled_2_rad_s: float
    damping_2: float


TABLE_2_COUPLED_POLES = (
    CoupledPoles(10.0, 0.707, 19.402, 0.364, 22.117, 1.000),
    CoupledPoles(30.0, 0.707, 34.299, 0.618, 24.971, 0.849),
    CoupledPoles(75.0, 0.707, 76.820, 0.690, 73.133, 0.725),
    CoupledPoles(100.0, 0.707, 101.372, 0.697, 98.608, 0.717),
    CoupledPoles(150.0, 0.707, 150.918, 0.702, 149.075, 0.711),
    CoupledPoles(75.0, 0.1, 76.820, 0.097, 73.133, 0.102),
    CoupledPoles(75.0, 0.3, 76.820, 0.292, 73.133, 0.307),
    CoupledPoles(75.0, 0.5, 76.820, 0.488, 73.133, 0.512),
    CoupledPoles(75.0, 0.7, 76.820, 0.683, 73.133, 0.717),
    CoupledPoles(75.0, 0.9, 76.820, 0.878, 73.133, 0.923),
)
"""Table 2, every row: pitch and x loops closed independently, then analysed coupled (pure PD,
eqs. 22-27)."""

FIG_5_CLAIM = "the analog simulation predicts a faster rise time and more overshoot"
"""Sec. 4 on Fig. 5 (digital vs analog simulation vs experiment): qualitative, no numbers printed."""
