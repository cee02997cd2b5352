"""The Angstrom Stage's mechanics from its paper (Ludwick, Trumper, Holmes): the
platen, the squeeze-film dampers, the actuators and the capacitance probes, and the 6x6 damping
matrix. The model the rig (``twin.rigs.angstrom.rig``) and its analysis share.

Frames: the frame's axes x, y, z (z up); the platen's pose q = (x, y, z, theta_x, theta_y,
theta_z) is its centre's displacement from the nominal (m) and its rotation (rad, small: Euler
angles R = Rz Ry Rx), so that V = q' (eq. 8) and F = (F_x, F_y, F_z, T_x, T_y, T_z) (eq. 7).

Geometry (a choice: the paper's Fig. 3 is not in the text). Every damper is an element k at a
point p_k of the platen's surface (platen frame, about its centre) facing the frame across a
film gap along the unit normal n_k, the direction in which the platen closes that gap. Its
gap is g_k = g0_k - n_k . (t + R p_k - p_k); its wrench direction is w_k = (n_k, (R p_k) x n_k),
so that it damps with -(b_k / g_k^3) w_k w_k^T V and an actuator pulls with + C (i / g)^2 w_k.
The layout is read off the appendix's damping terms (which gaps enter which axis, with which
lever arm), with one lever arm ``ELL_M`` throughout as the appendix has it:

- x: actuators a3 (+x face) and a6 (-x face), centred, an opposing pair; probes c2, c3 on the -x
  face at y = +ell and -ell (b_x_thz = b_c ell (1/g_c3^3 - 1/g_c2^3)). The probes sit on the -x
  face because Fig. 7's damping falls as x grows (135,300 Ns/m at x = +25 um, 369,200 at -20 um):
  their gap is 100 um + x;
- y: actuators a1, a2 on the +y face at x = -ell, +ell, and a4, a5 opposite them on the -y
  face (a_{k+3} opposes a_k, as a10-a12 oppose a7-a9); probe c1 on the -y face, centred;
- z: actuators a7, a8, a9 under the platen pulling down and a10, a11, a12 above it pulling up,
  at the same points of a circle of radius ell (a7/a10 at 60 deg, a8/a11 at -60 deg, a9/a12 at
  180 deg), probes c4, c5, c6 under it at 240, 120 and 0 deg (b_z_thx, b_z_thy);
- horizontal elements at the platen's mid-plane (the appendix has no coupling between
  {x, y, theta_z} and {z, theta_x, theta_y}).

Where the printed appendix is not self-consistent (``appendix_damping`` reproduces it as printed,
tests/test_angstrom_model.py shows where):

- b_y_thz and b_thz_y differ (the signs of a4 and a5), so the printed B is not symmetric; a
  matrix F = B V from dampers is. The twin's geometry gives b_thz_y's form for both;
- b_thy_thy weighs a9, a12 and c6 by 2 ell^2 / 4, but the same elements' lever arm in b_z_thy
  is ell (2 ell / 2), whose square is 4 ell^2 / 4: the twin has 4 ell^2 / 4.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

# --------------------------------------------------------------------------------- parameters
MU_PA_S = 1.323
"""Oil viscosity, kg/(m s) (Dow Corning FS-1265, footnote 1)."""
OIL_DENSITY_KG_M3 = 1280.0
"""Oil density, kg/m^3 (footnote 1)."""
PROBE_RADIUS_M = 0.01
"""Capacitance probe radius R (eq. 2)."""
PAD_WIDTH_M = 0.06
"""Actuator damping pad width b (eq. 4)."""
PAD_LENGTH_M = 0.025
"""Actuator damping pad length l (eq. 4)."""
FORCE_CONSTANT_N_M2_A2 = 2.5e-6
"""C of eq. (1), N m^2/A^2."""
ACTUATOR_GAP_M = 300e-6
"""Nominal actuator gap g_a (300 um)."""
PROBE_GAP_M = 100e-6
"""Nominal probe gap g_c (100 um)."""
PLATEN_SIZE_M = (0.17, 0.17, 0.08)
"""The platen's outer size, x y z (17 x 17 x 8 cm)."""
FRAME_SIZE_M = (0.30, 0.30, 0.20)
"""The frame's exterior (30 x 30 x 20 cm)."""
PLATEN_MASS_KG = 3.09
ALUMINIUM_DENSITY_KG_M3 = 2700.0
"""6061-T6, for the platen's hollow shell (its inertia)."""
BUOYANCY_FRACTION = 0.98
"""Fraction of the weight the oil carries. The paper: 'better than 98 %'; the twin takes 98 %
(the platen's outer volume alone displaces 2.96 kg of oil, 95.8 %: the rest is the paper's)."""
ELL_M = 0.05
"""Choice: the appendix's single lever arm ell. No result of the paper fixes it (Fig. 7's b_xx
does not depend on it); 50 mm puts the 25 x 60 mm pads and the 20 mm probes inside the platen's
85 mm half-width with room between them."""
G_M_S2 = 9.80665


def probe_damping_constant() -> float:
    """b_c = 3 pi mu R^4 / 2 (eqs. 2-3), N s m^2."""
    return 3.0 * math.pi * MU_PA_S * PROBE_RADIUS_M**4 / 2.0


def pad_damping_constant(terms: int = 0) -> float:
    """b_a of eqs. (4)-(5), N s m^2: the series over odd n, summed until it no longer changes
    (``terms`` > 0: that many odd terms instead)."""
    b, length = PAD_WIDTH_M, PAD_LENGTH_M
    total, n, count = 0.0, 1, 0
    while True:
        term = b / (2.0 * n**4) - length / (n**5 * math.pi) * math.tanh(n * math.pi * b / (2.0 * length))
        total += term
        count += 1
        if (terms and count >= terms) or (not terms and abs(term) < 1e-16 * abs(total)):
            break
        n += 2
    return 192.0 * MU_PA_S * length**3 / math.pi**4 * total


@dataclass(frozen=True)
class Element:
    """One damper: an actuator (``a1``..``a12``) or a capacitance probe (``c1``..``c6``).

    Attributes:
        name: the appendix's index.
        point_m: where it acts on the platen, platen frame about its centre, m.
        normal: the unit direction in which the platen closes its gap.
        nominal_gap_m: its gap with the platen at the nominal pose.
    """

    name: str
    point_m: tuple[float, float, float]
    normal: tuple[float, float, float]
    nominal_gap_m: float


def _elements() -> tuple[Element, ...]:
    hx, hy, hz = (s / 2.0 for s in PLATEN_SIZE_M)
    ell, s3 = ELL_M, math.sqrt(3.0) / 2.0
    ga, gc = ACTUATOR_GAP_M, PROBE_GAP_M
    circle = {60: (ell / 2, ell * s3), -60: (ell / 2, -ell * s3), 180: (-ell, 0.0), 240: (-ell / 2, -ell * s3), 120: (-ell / 2, ell * s3), 0: (ell, 0.0)}
    return (
        Element("a1", (-ell, hy, 0.0), (0.0, 1.0, 0.0), ga),
        Element("a2", (ell, hy, 0.0), (0.0, 1.0, 0.0), ga),
        Element("a3", (hx, 0.0, 0.0), (1.0, 0.0, 0.0), ga),
        Element("a4", (-ell, -hy, 0.0), (0.0, -1.0, 0.0), ga),
        Element("a5", (ell, -hy, 0.0), (0.0, -1.0, 0.0), ga),
        Element("a6", (-hx, 0.0, 0.0), (-1.0, 0.0, 0.0), ga),
        *(Element(f"a{7 + k}", (*circle[angle], -hz), (0.0, 0.0, -1.0), ga) for k, angle in enumerate((60, -60, 180))),
        *(Element(f"a{10 + k}", (*circle[angle], hz), (0.0, 0.0, 1.0), ga) for k, angle in enumerate((60, -60, 180))),
        Element("c1", (0.0, -hy, 0.0), (0.0, -1.0, 0.0), gc),
        Element("c2", (-hx, ell, 0.0), (-1.0, 0.0, 0.0), gc),
        Element("c3", (-hx, -ell, 0.0), (-1.0, 0.0, 0.0), gc),
        *(Element(f"c{4 + k}", (*circle[angle], -hz), (0.0, 0.0, -1.0), gc) for k, angle in enumerate((240, 120, 0))),
    )


ELEMENTS = _elements()
ACTUATORS = ELEMENTS[:12]
PROBES = ELEMENTS[12:]
ACTUATOR_PAIRS = ((2, 5), (0, 3), (1, 4), (9, 6), (10, 7), (11, 8))
"""Opposing actuator pairs (indices into ACTUATORS), each as (pulls +, pulls -) along its axis:
x (a3, a6); y at x = -ell (a1, a4) and +ell (a2, a5); z at 60, -60, 180 deg (a10/a7, a11/a8,
a12/a9)."""


def points() -> np.ndarray:
    """(18, 3) element points, platen frame, m (actuators a1..a12, then probes c1..c6)."""
    return np.array([e.point_m for e in ELEMENTS])


def normals() -> np.ndarray:
    """(18, 3) element normals."""
    return np.array([e.normal for e in ELEMENTS])


def nominal_gaps() -> np.ndarray:
    """(18,) nominal gaps, m."""
    return np.array([e.nominal_gap_m for e in ELEMENTS])


@functools.cache
def damping_constants() -> np.ndarray:
    """(18,) b_k, N s m^2: b_a for the actuators' pads, b_c for the probes. Read-only and computed
    once: the pads' series takes thousands of terms (2.7 ms), and ``plant_rhs`` needs it per call."""
    constants = np.array([pad_damping_constant()] * 12 + [probe_damping_constant()] * 6)
    constants.setflags(write=False)
    return constants


def rotation(theta: np.ndarray) -> np.ndarray:
    """R = Rz(theta_z) Ry(theta_y) Rx(theta_x) (rad)."""
    cx, sx = np.cos(theta[0]), np.sin(theta[0])
    cy, sy = np.cos(theta[1]), np.sin(theta[1])
    cz, sz = np.cos(theta[2]), np.sin(theta[2])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def gaps(pose: np.ndarray, null_gaps_m: np.ndarray | None = None) -> np.ndarray:
    """(18,) film gaps (m) at ``pose`` (x, y, z in m, theta_x..z in rad); ``null_gaps_m``: the
    gaps at the nominal pose (default: nominal; the true ones differ by manufacturing errors)."""
    g0 = nominal_gaps() if null_gaps_m is None else np.asarray(null_gaps_m, float)
    p = points()
    moved = pose[:3] + p @ rotation(pose[3:]).T - p
    return g0 - np.einsum("kj,kj->k", normals(), moved)


def wrench_directions(pose: np.ndarray) -> np.ndarray:
    """(18, 6) w_k = (n_k, (R p_k) x n_k): the wrench (N, N m) of a unit force along n_k."""
    n = normals()
    arm = points() @ rotation(pose[3:]).T
    return np.hstack([n, np.cross(arm, n)])


def damping_matrix(pose: np.ndarray, null_gaps_m: np.ndarray | None = None) -> np.ndarray:
    """B of eq. (6) at ``pose``: sum over the 18 dampers of b_k / g_k^3 w_k w_k^T (N s/m, N s,
    N m s/rad by block), symmetric by construction."""
    w = wrench_directions(pose)
    coefficient = damping_constants() / gaps(pose, null_gaps_m) ** 3
    b = (w * coefficient[:, None]).T @ w
    return 0.5 * (b + b.T)  # exactly symmetric (the product is, up to rounding)


def appendix_damping(gap_a: np.ndarray, gap_c: np.ndarray, ell: float = ELL_M) -> np.ndarray:
    """The appendix's B exactly as printed, from actuator gaps a1..a12 and probe gaps c1..c6 (m)."""
    ba, bc = pad_damping_constant(), probe_damping_constant()
    a = {k + 1: 1.0 / gap_a[k] ** 3 for k in range(12)}
    c = {k + 1: 1.0 / gap_c[k] ** 3 for k in range(6)}
    r3 = math.sqrt(3.0)
    bxx = ba * (a[3] + a[6]) + bc * (c[2] + c[3])
    bx_tz = bc * ell * (c[3] - c[2])
    byy = ba * (a[1] + a[2] + a[4] + a[5]) + bc * c[1]
    by_tz = ba * ell * (-a[1] + a[2] + a[4] - a[5])
    bzz = ba * sum(a[k] for k in range(7, 13)) + bc * (c[4] + c[5] + c[6])
    bz_tx = ba * ell * r3 / 2 * (a[7] - a[8] + a[10] - a[11]) + bc * ell * r3 / 2 * (-c[4] + c[5])
    bz_ty = ba * ell / 2 * (-a[7] - a[8] + 2 * a[9] - a[10] - a[11] + 2 * a[12]) + bc * ell / 2 * (c[4] + c[5] - 2 * c[6])
    btx_tx = 3 * ba * ell**2 / 4 * (a[7] + a[8] + a[10] + a[11]) + 3 * bc * ell**2 / 4 * (c[4] + c[5])
    btx_ty = ba * ell**2 * r3 / 4 * (-a[7] + a[8] - a[10] + a[11]) + bc * ell**2 * r3 / 4 * (-c[4] + c[5])
    bty_ty = ba * ell**2 / 4 * (a[7] + a[8] + 2 * a[9] + a[10] + a[11] + 2 * a[12]) + bc * ell**2 / 4 * (c[4] + c[5] + 2 * c[6])
    btz_x = bc * ell * (-c[2] + c[3])
    btz_y = ba * ell * (-a[1] + a[2] - a[4] + a[5])
    btz_tz = ba * ell**2 * (a[1] + a[2] + a[4] + a[5]) + bc * ell**2 * (c[2] + c[3])
    return np.array([
        [bxx, 0, 0, 0, 0, bx_tz],
        [0, byy, 0, 0, 0, by_tz],
        [0, 0, bzz, bz_tx, bz_ty, 0],
        [0, 0, bz_tx, btx_tx, btx_ty, 0],
        [0, 0, bz_ty, btx_ty, bty_ty, 0],
        [btz_x, btz_y, 0, 0, 0, btz_tz],
    ])


# ------------------------------------------------------------------------------------ inertia
def shell_wall_m() -> float:
    """The uniform wall thickness (m) of an aluminium box of the platen's outer size and mass
    (the paper: 'designed with a hollow interior')."""
    sx, sy, sz = PLATEN_SIZE_M
    solid = sx * sy * sz
    target = PLATEN_MASS_KG / ALUMINIUM_DENSITY_KG_M3

    def metal(t: float) -> float:
        return solid - (sx - 2 * t) * (sy - 2 * t) * (sz - 2 * t) - target

    return brentq(metal, 1e-5, sz / 2 - 1e-6)


def platen_inertia() -> np.ndarray:
    """(3,) principal moments of inertia about x, y, z, kg m^2: the hollow shell of
    ``shell_wall_m`` (outer solid minus the void), scaled to the platen's mass."""
    t = shell_wall_m()

    def box(sx: float, sy: float, sz: float) -> np.ndarray:
        mass = ALUMINIUM_DENSITY_KG_M3 * sx * sy * sz
        return mass / 12.0 * np.array([sy**2 + sz**2, sx**2 + sz**2, sx**2 + sy**2])

    sx, sy, sz = PLATEN_SIZE_M
    inertia = box(sx, sy, sz) - box(sx - 2 * t, sy - 2 * t, sz - 2 * t)
    return inertia


def mass_matrix() -> np.ndarray:
    """diag(m, m, m, Ixx, Iyy, Izz) (kg, kg m^2). The oil's added mass is left out: next to
    damping of ~1e5 N s/m it only scales the ~15 us time constant."""
    return np.diag([PLATEN_MASS_KG] * 3 + list(platen_inertia()))


def net_weight_n(buoyancy_fraction: float = BUOYANCY_FRACTION) -> float:
    """What the actuators carry: the weight the oil's buoyancy leaves, N (downward)."""
    return (1.0 - buoyancy_fraction) * PLATEN_MASS_KG * G_M_S2
