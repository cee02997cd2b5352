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

TABLE_1_EIGENVALUE_MAGNITUDES_1_S = (58.7793, 57.8061, 9.7764, 7.9697, 0.9556)
"""Table 1: the open-loop eigenvalues' magnitudes (1/s), one per +- pair: the two compass-needle
modes, y translation, the stable pitch/x coupling, z translation."""

TABLES_A2_1_RTOL = 1e-3
"""Tables A2 and 1 imply different g (A2 fits 9.8137 m/s^2, Table 1 9.8067: ``model.G_STANDARD_M_S2``);
with one g both reproduce within 0.1 %."""

TABLE_4_FREQUENCY_DAMPING = ((85.39, 0.648), (76.91, 0.730), (81.48, 0.703), (81.09, 0.669), (81.50, 0.703), (635.2, 1.0), (641.4, 1.0))
"""Table 4: (natural frequency in rad/s, damping) of the closed-loop poles of the design example
with the lead networks (roll-off 750 rad/s); the three roll-off poles at 635.2-635.4 rad/s and
the two at 641.4 rad/s as one row each."""


class CoupledPoles(NamedTuple):
    """One row of Table 2: the SISO design and the two coupled pitch/x pole frequencies."""

    design_omega_rad_s: float
    design_zeta: float
    coupled_1_rad_s: float
    coupled_2_rad_s: float


TABLE_2_COUPLED_POLES = (
    CoupledPoles(10.0, 0.707, 19.402, 22.117),
    CoupledPoles(30.0, 0.707, 34.299, 24.971),
    CoupledPoles(75.0, 0.707, 76.820, 73.133),
    CoupledPoles(100.0, 0.707, 101.372, 98.608),
    CoupledPoles(150.0, 0.707, 150.918, 149.075),
    CoupledPoles(75.0, 0.1, 76.820, 73.133),
    CoupledPoles(75.0, 0.5, 76.820, 73.133),
    CoupledPoles(75.0, 0.9, 76.820, 73.133),
)
"""Table 2: pitch and x loops closed independently, then analysed coupled (pure PD, eqs. 22-27);
the frequencies only (the coupled dampings are not checked); the rows at damping 0.3 and 0.7
left out (the same frequencies as 0.1, 0.5 and 0.9)."""

FIG_5_CLAIM = "the analog simulation predicts a faster rise time and more overshoot"
"""Sec. 4 on Fig. 5 (digital vs analog simulation vs experiment): qualitative, no numbers printed."""
