"""The published numbers that ``maglev-twin reproduce`` checks the balls rig against.

Paper: Yamamoto, Kimura, Hikihara, "A Study on Indirect Suspension of Magnetic Target by
Actively Controlled Permanent Magnet". Lengths in m, currents in A, gains in the units of
``INDIRECT`` (K2 dimensionless, K3 in s). Pure data: no I/O.
"""

from __future__ import annotations

from typing import NamedTuple

FIG3_Z1_M = 17.61e-3
"""Sec. III-B, Fig. 3: the PM released near the EM settles at 17.61 mm."""
FIG3_SETTLE_S = 0.1
"""Fig. 3: it settles within about 0.1 s."""
SENSOR_ERROR_M = 30e-6
"""Sec. III-B: the laser sensors' detection error, +-30 um."""
SINGLE_I0_A = 0.30
"""Sec. III-B: the single-PM experiment's equilibrium current, A (Figs. 5-7)."""

FIG5_K1_A_M = 125.0
"""Fig. 5: the PM's equilibrium against the reference at K1 = 125 A/m."""
FIG6_REFERENCE_M = 17.35e-3
"""Fig. 6: the PM's equilibrium against K1 at the reference 17.35 mm."""
FIG6_K1_KNEE_A_M = 60.0
"""Sec. III-D, Fig. 6: the equilibrium changes much less for K1 >= 60 A/m than below."""
FIG6_SUSPENDED_K1_A_M = (33.0, 150.0)
"""Sec. III-D, Fig. 6: the experiment suspended the PM at every K1 in 33..150 A/m."""
FIG7_REFERENCE_M = 18.1e-3
"""Fig. 7: the reference at which the PM could not be suspended for some K1."""
FIG7_NO_SUSPENSION_K1_A_M = (31.0, 67.0)
"""Fig. 7: the experiment could not suspend the PM for 31 < K1 < 67 A/m."""
EQ3_K1_RANGE_A_M = (30.0, 150.0)
"""Sec. III-C, III-D: the K1 range over which eq. (3) gives the equilibrium."""
EQ3_REFERENCE_RANGE_M = (16e-3, 19e-3)
"""Sec. III-C, III-D: the reference range over which eq. (3) gives the equilibrium."""


class Row(NamedTuple):
    """One row of Table 2 (I0, Z~10, Z~20) with Table 3's gains for it."""

    i0_a: float
    z10_m: float
    z20_m: float
    k1_a_m: float
    k2: float
    k3_s: float
    k4_a_s_m: float


ROWS = {
    "alpha": Row(0.40, 17.41e-3, 35.89e-3, 70.0, 6.50, 0.13, -2.5),
    "beta": Row(0.40, 17.41e-3, 36.37e-3, 48.2, 4.83, 0.13, -2.2),
    "gamma": Row(0.40, 17.44e-3, 35.80e-3, 53.0, 5.30, 0.13, -3.3),
}
"""Tables 2-3, rows alpha (the simulation, Figs. 8-9), beta (the experiment) and gamma (the
simulation fitted to the experiment, Figs. 13-14)."""

BETA_AT_0_22_S = (16.50e-3, 35.40e-3, 0.337)
"""Sec. IV-D: in the experiment (row beta), at t = 0.22 s: z1 (m), z2 (m), I (A)."""
GAMMA_Z1_EPS_M = -1.07e-3
"""Sec. IV-E, Fig. 13: row gamma's PM settles 1.07 mm above its reference (z1^eps)."""
GAMMA_Z2_EPS_M = -1.08e-3
"""Sec. IV-E, Fig. 13: row gamma's target settles 1.08 mm above its reference (z2^eps)."""
GAMMA_CURRENT_A = BETA_AT_0_22_S[2]
"""Sec. IV-E, Fig. 14: gamma was computed so that I matches the experiment's 0.337 A."""

# Half a unit of the last printed digit of the values the masses come from (17.61 mm, 0.30 A;
# 17.41 mm, 0.40 A): how far their rounding may move a result.
CURRENT_ROUNDING_A = 0.005
"""Half of 0.01 A, the last digit of 0.30 A and 0.40 A (Sec. III-B, Table 2)."""
POSITION_ROUNDING_M = 5e-6
"""Half of 0.01 mm, the last digit of 17.61 mm and 17.41 mm (Sec. III-B, Table 2)."""
