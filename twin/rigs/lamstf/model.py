"""LAMSTF's magnetic model from its paper (Cox & Groom, NASA Langley): the parameter
tables, the bias currents, the linearized plant, the pole-placement design and the nonlinear
plant. The rig (``twin.rigs.lamstf``: catalog, kernel, rig) builds on this module.

Frames (paper Fig. 1): inertial x, y, z with z up; the cylinder's body axis x-bar is along x at
equilibrium, its core magnetized along x-bar (M_x-bar > 0, aligned 180 degrees from the
suspension field B_x < 0). Pitch theta_y and yaw theta_z rotate about y and z; roll about the
cylinder's own axis (x-bar) is not controlled (the magnet is axisymmetric: no magnetic torque
about its axis) and not modelled (``PLANT_STATE``).

The coil tables (Table A3) give, per ampere of each coil, the field, its first-order gradients and
its second-order gradients at the suspension point. The field near that point is their Taylor
expansion. The printed second-order gradients do not satisfy Laplace's equation (for coil 1,
K_xxx + K_xyy + K_xzz = 3.434e-3 - 2.1916e-2 + 2.54e-4 = -1.82e-2 T/m^2/A, not 0), while the
first-order ones are divergence-free (K_xx + K_yy + K_zz = 0 for every coil): they are used as
printed, so that Table 1 reproduces.
"""

from __future__ import annotations

from collections import namedtuple
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np
from numba import njit

from twin.analysis import complex_step_jacobian, continuous_closed_loop
from twin.blocks import lead_network
from twin.rig import ControllerModel

G_STANDARD_M_S2 = 9.80665
"""Standard gravity. The paper does not give g. The bias fields scale with g and the eigenvalues
with sqrt(g), and the paper's two tables do not quite agree: with 9.80665 the eigenvalues match
Table 1 to 0.002 % and the bias fields are 0.038 % below Table A2; with 9.81 the fields match Table
A2 to 0.005 % and the eigenvalues are 0.015 % above Table 1 (Table A2 fits g = 9.8137, Table 1
g = 9.8067). Both agree within 0.1 % either way; the twin takes standard gravity."""

COIL_TABLE: dict[str, tuple[float, float, float, float, float]] = {
    # Table A3, coils 1..5. Fields, T/A:
    "x": (2.3100e-04, 7.1000e-05, -1.8700e-04, -1.8700e-04, 7.1000e-05),
    "y": (0.0, 2.2000e-04, 1.3600e-04, -1.3600e-04, -2.2000e-04),
    "z": (-9.4000e-05, -9.4000e-05, -9.4000e-05, -9.4000e-05, -9.4000e-05),
    # first-order gradients, T/m/A:
    "xx": (2.1790e-03, -1.5030e-03, 7.7200e-04, 7.7200e-04, -1.5030e-03),
    "xy": (0.0, 1.1960e-03, -1.9360e-03, 1.9360e-03, -1.1960e-03),
    "xz": (-2.7230e-03, -8.4100e-04, 2.2030e-03, 2.2030e-03, -8.4100e-04),
    "yy": (-1.8920e-03, 1.7900e-03, -4.8500e-04, -4.8500e-04, 1.7900e-03),
    "yz": (0.0, -2.5900e-03, -1.6000e-03, 1.6000e-03, 2.5900e-03),
    "zz": (-2.8700e-04, -2.8700e-04, -2.8700e-04, -2.8700e-04, -2.8700e-04),
    # second-order gradients, T/m^2/A (B_ijk = B_ikj; only these are printed):
    "xxx": (3.4340e-03, -1.8276e-02, 1.6559e-02, 1.6559e-02, -1.8276e-02),
    "xyx": (0.0, -1.4560e-02, 1.3733e-02, -1.3733e-02, 1.4560e-02),
    "xzx": (-5.3466e-02, 1.6371e-02, -2.6790e-02, -2.6790e-02, 1.6371e-02),
    "xyy": (-2.1916e-02, -1.1938e-02, 2.2896e-02, 2.2896e-02, -1.1938e-02),
    "xyz": (0.0, 8.7350e-03, -1.4134e-02, 1.4134e-02, -8.7350e-03),
    "xzz": (2.5400e-04, 7.8000e-05, -2.0500e-04, -2.0500e-04, 7.8000e-05),
}
COMPONENTS = tuple(COIL_TABLE)
AXES = ("theta_y", "theta_z", "x", "y", "z")
"""The five controlled degrees of freedom, in the paper's order (eqs. 3-7, 10)."""


@dataclass(frozen=True)
class LamstfParams:
    """Table A1 (SI units)."""

    mass_kg: float = 22.124e-3
    inertia_kg_m2: float = 5.508e-6
    """I_c about the pitch and yaw axes, kg m^2 (the paper prints no unit; a solid cylinder of the
    core's size and the element's mass has m (L^2/12 + r^2/4) = 4.86e-6 kg m^2: the element is a
    little longer than its core)."""
    core_volume_m3: float = 2.889e-6
    magnetization_a_m: float = 7.785e5
    suspension_height_m: float = 0.1
    core_diameter_m: float = 8.509e-3
    core_length_m: float = 5.08e-2
    coil_outer_radius_m: float = 0.0825
    coil_inner_radius_m: float = 0.0475
    coil_height_m: float = 0.105
    iron_core_radius_m: float = 0.038
    coil_location_radius_m: float = 0.1375
    g_m_s2: float = G_STANDARD_M_S2
    table_scales: tuple[float, ...] = (1.0,) * len(COMPONENTS)
    """Table A3 as built, per row (``COMPONENTS``): the field the coils make there is the printed
    row times this (1: as printed). The plant's only (``coil_matrix``); the paper's design, B-tilde
    and the bias currents, keep the printed table."""

    @property
    def vm_a_m2(self) -> float:
        """v M_x-bar: the core's magnetic moment, A m^2."""
        return self.core_volume_m3 * self.magnetization_a_m


def coil_table() -> dict[str, np.ndarray]:
    """Table A3 as arrays: component -> (5,) per-ampere values of coils 1..5."""
    return {k: np.array(v) for k, v in COIL_TABLE.items()}


def b_tilde(p: LamstfParams) -> np.ndarray:
    """Eq. (9): (5, 5) map from coil currents (A) to the controlled torques (N m) about y and z and
    forces (N) along x, y, z: vM [-K_z; K_y; K_xx; K_xy; K_xz]."""
    k = coil_table()
    return p.vm_a_m2 * np.array([-k["z"], k["y"], k["xx"], k["xy"], k["xz"]])


def bias_currents(p: LamstfParams) -> np.ndarray:
    """Eq. (11): the suspension currents I_o (A, coils 1..5) whose force carries the weight and
    whose torques and other forces vanish."""
    return np.linalg.solve(b_tilde(p), np.array([0.0, 0.0, 0.0, 0.0, p.mass_kg * p.g_m_s2]))


def fields_at(currents_a: np.ndarray) -> dict[str, float]:
    """Field (T), gradients (T/m) and second-order gradients (T/m^2) at the suspension point for
    the given coil currents (A): every component of Table A3, summed over the coils."""
    return {name: float(values @ currents_a) for name, values in coil_table().items()}


def linear_model(p: LamstfParams, currents_a: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. (2)-(7): the plant linearized about the suspension point with bias currents
    ``currents_a`` (default: eq. 11). State (10,): theta_y, theta_z (rad), x, y, z (m), then their
    rates (rad/s, m/s); input (5,): coil currents about the bias (A). Returns (A, B)."""
    bias = bias_currents(p) if currents_a is None else np.asarray(currents_a, dtype=float)
    b = fields_at(bias)
    b_xxy, b_xxz = b["xyx"], b["xzx"]  # B_ijk = B_ikj
    stiffness = np.array([
        [-b["x"], 0.0, -b["xz"], -b["yz"], -b["zz"]],  # eq. (3): I_c d(Omega_y)/dt
        [0.0, -b["x"], b["xy"], b["yy"], b["yz"]],  # eq. (4)
        [-b["xz"], 2.0 * b["xy"], b["xxx"], b_xxy, b_xxz],  # eq. (5): m_c dV_x/dt
        [b["yz"], b["yy"] - b["xx"], b["xyx"], b["xyy"], b["xyz"]],  # eq. (6)
        [b["xx"] - b["zz"], b["yz"], b["xzx"], b["xyz"], b["xzz"]],  # eq. (7)
    ])
    inertia = axis_inertia(p)
    a = np.zeros((10, 10))
    a[:5, 5:] = np.eye(5)
    a[5:, :5] = p.vm_a_m2 * stiffness / inertia[:, None]
    bm = np.zeros((10, 5))
    bm[5:] = b_tilde(p) / inertia[:, None]
    return a, bm


def laplace_residuals() -> dict[str, np.ndarray]:
    """Per coil, the divergence of the printed first-order gradients (T/m/A, zero) and the
    Laplacian of B_x from the printed second-order ones (T/m^2/A, not zero: see the docstring)."""
    k = coil_table()
    return {"first_order": k["xx"] + k["yy"] + k["zz"], "second_order_bx": k["xxx"] + k["xyy"] + k["xzz"]}


# ------------------------------------------------------------------------------------- design
ROLL_OFF_RAD_S = 750.0
"""Eq. (35)'s roll-off frequency omega_r (Sec. 4: 750 rad/s, a decade above the design poles)."""


BIAS_SIGN = np.array([-1.0, -1.0, 1.0, 1.0, 1.0])
"""How the bias stiffness enters each axis's loop (eqs. 25-29): pitch and yaw I s^2 + R s + P + K B_x,
translations m s^2 + R s + P - K B."""


def axis_inertia(p: LamstfParams) -> np.ndarray:
    """Per axis (theta_y, theta_z, x, y, z): I_c (kg m^2) for pitch and yaw, m_c (kg) for x, y, z."""
    return np.array([p.inertia_kg_m2, p.inertia_kg_m2, p.mass_kg, p.mass_kg, p.mass_kg])


def bias_stiffness(p: LamstfParams) -> np.ndarray:
    """Per axis (theta_y, theta_z, x, y, z) the KB term of eqs. (30)-(34): K B_x (N m/rad) for
    pitch and yaw, K B_xxx, K B_xyy, K B_xzz (N/m) for x, y, z."""
    b = fields_at(bias_currents(p))
    return p.vm_a_m2 * np.array([b["x"], b["x"], b["xxx"], b["xyy"], b["xzz"]])


def design_gains(p: LamstfParams, omega_rad_s: np.ndarray | float, zeta: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """Eqs. (30)-(34): position and rate gains (P, R) per axis for the decoupled pole placement
    at natural frequency ``omega_rad_s`` and damping ``zeta`` (scalars or one per axis).
    Units: P in N m/rad and N/m, R in N m s/rad and N s/m (pitch, yaw; x, y, z). Eq. (34) prints
    omega_x for the z loop: a typo for omega_z (its R_z uses omega_z)."""
    omega = np.broadcast_to(np.asarray(omega_rad_s, float), (5,))
    zeta = np.broadcast_to(np.asarray(zeta, float), (5,))
    inertia = axis_inertia(p)
    return omega**2 * inertia + BIAS_SIGN * bias_stiffness(p), 2.0 * zeta * omega * inertia


def designed_omega_zeta(p: LamstfParams, position_gain: np.ndarray, rate_gain: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of ``design_gains`` (eqs. 28-29): (omega in rad/s, zeta) per axis; NaN where the
    position gain does not overcome the bias stiffness (no oscillatory design)."""
    inertia = axis_inertia(p)
    stiffness = np.asarray(position_gain, float) - BIAS_SIGN * bias_stiffness(p)
    with np.errstate(invalid="ignore"):
        omega = np.where(stiffness > 0, np.sqrt(np.abs(stiffness) / inertia), np.nan)
        zeta = np.asarray(rate_gain, float) / (2.0 * np.sqrt(np.abs(stiffness) * inertia))
    return omega, np.where(stiffness > 0, zeta, np.nan)


def lead_controller(p: LamstfParams, position_gain: np.ndarray, rate_gain: np.ndarray, roll_off_rad_s: float = ROLL_OFF_RAD_S) -> ControllerModel:
    """The decoupled controller as a linear system from the five measured positions (theta_y,
    theta_z, x, y, z; rad, m) to the coil currents about the bias (A): per axis the lead network
    of eq. (35), (P + s R) / (s / omega_r + 1), one state each, its torque or force commanded
    with the sign of eqs. (17)-(21) and turned into currents by B-tilde^-1 (eq. 10). ``measured``
    picks the positions out of the 10 plant states."""
    ac, bc, cc, dc = lead_network(position_gain, rate_gain, roll_off_rad_s)
    to_currents = np.linalg.inv(b_tilde(p))
    measured = np.hstack([np.eye(5), np.zeros((5, 5))])
    return ControllerModel(ac, bc, -to_currents @ cc, -to_currents @ dc, measured, state_names=tuple(f"lead_{a}" for a in AXES))


def closed_loop_matrix(p: LamstfParams, position_gain: np.ndarray, rate_gain: np.ndarray, roll_off_rad_s: float | None = ROLL_OFF_RAD_S) -> np.ndarray:
    """State matrix of the coupled linear plant (eqs. 3-7) under the decoupled controller
    (``lead_controller``), or under the pure PD of eqs. (17)-(21) when ``roll_off_rad_s`` is None.
    States: the plant's 10, then the controller's."""
    a, b = linear_model(p)
    if roll_off_rad_s is None:  # wrench = -(P q + R q'), with q' a state of the plant
        gain = -np.hstack([np.diag(position_gain), np.diag(rate_gain)])
        return continuous_closed_loop(a, b, ControllerModel.static(np.linalg.inv(b_tilde(p)) @ gain, np.eye(10)))
    return continuous_closed_loop(a, b, lead_controller(p, position_gain, rate_gain, roll_off_rad_s))


# --------------------------------------------------------------------------- nonlinear plant
PLANT_STATE = ("theta_y", "theta_z", "x", "y", "z", "omega_y", "omega_z", "v_x", "v_y", "v_z")
"""The paper's state X (eq. 1): pitch and yaw (rad), position of the centroid from the suspension
point (m, world frame, z up), and their time derivatives (rad/s, m/s).

The attitude is the cylinder's axis u = Rz(theta_z) Ry(theta_y) x = (cos ty cos tz, cos ty sin tz,
-sin ty). Roll about that axis is not controlled and is not a state: the core is magnetized along
its axis, so the field exerts no torque about it (m x B is perpendicular to m), and a roll rate
that is zero stays zero (Euler's equation of the symmetric body about its axis). The kinetic
energy is then 1/2 m |v|^2 + 1/2 I_c |u'|^2 = ... + 1/2 I_c (theta_y'^2 + cos^2 ty theta_z'^2), and
Lagrange's equations give the exact rigid-body motion in these coordinates (singular only at
theta_y = +-90 degrees, far outside the field model's reach)."""



def index_tuple(typename: str, names: Iterable[str]) -> tuple:
    """A namedtuple holding each name's index (``/`` read as ``_``). Bound to a module-level name
    it is a compile-time constant inside numba kernels (``X.v_z``), where a ``twin.layout.Layout``'s
    attributes cannot be read."""
    fields = tuple(n.replace("/", "_") for n in names)
    return namedtuple(typename, fields)(*range(len(fields)))


X = index_tuple("PlantIndex", PLANT_STATE)
"""Index of each plant state in a (10,) plant vector (``PLANT_STATE``)."""
N_PLANT = len(PLANT_STATE)
WRENCH = index_tuple("WrenchIndex", ("torque_y", "torque_z", "force_x", "force_y", "force_z"))
"""Index of each entry of a wrench: torques about y, z (N m), forces along x, y, z (N); the order of ``AXES``."""
PLANT_CONSTANTS = ("vm_a_m2", "mass_kg", "inertia_kg_m2", "g_m_s2")
CONST = index_tuple("ConstantIndex", PLANT_CONSTANTS)
"""Index of each entry of ``plant_constants``."""
(
    _BX, _BY, _BZ, _BXX, _BXY, _BXZ, _BYY, _BYZ, _BZZ, _BXXX, _BXYX, _BXZX, _BXYY, _BXYZ, _BXZZ,
) = range(len(COMPONENTS))


def coil_matrix(scales: tuple[float, ...] | None = None) -> np.ndarray:
    """(len(COMPONENTS), 5): Table A3's rows (per ampere of coils 1..5), each times its
    ``scales`` entry (``LamstfParams.table_scales``; None: as printed)."""
    table = np.array([COIL_TABLE[name] for name in COMPONENTS])
    return table if scales is None else table * np.asarray(scales)[:, None]


def plant_constants(p: LamstfParams) -> np.ndarray:
    """The constants ``plant_derivative`` reads (``PLANT_CONSTANTS``): [vM (A m^2), m_c (kg), I_c (kg m^2), g (m/s^2)]."""
    return np.array([getattr(p, name) for name in PLANT_CONSTANTS])


@njit(cache=True, nogil=True)
def plant_derivative(state, currents, coils, constants, wrench, out):
    """d(state)/dt of the rigid cylinder in the coils' field (``PLANT_STATE``), into ``out``.

    The core is a dipole m = vM u at r. The field near the suspension point is the Taylor
    expansion of Table A3 summed over the coils (``currents`` in A, ``coils`` from
    ``coil_matrix``): B_x to second order (the printed second-order gradients), B_y and B_z to
    first (their second-order gradients are not printed; they act only through the transverse
    moment, angle times offset). Force F_j = m_i dB_i/dx_j at r, torque m x B(r); the torque's
    generalized components are tau . (u x du/dtheta). ``wrench``: an extra torque about y, z (N m)
    and force along x, y, z (N), world axes (a disturbance). Gravity along -z.

    Written on scalars, with no type of its own: it runs in the tick kernels on floats and, for
    the exact Jacobian (``plant_jacobian``), on complex numbers (complex-step derivative)."""
    vm, mass, inertia, g = constants[CONST.vm_a_m2], constants[CONST.mass_kg], constants[CONST.inertia_kg_m2], constants[CONST.g_m_s2]
    ty, tz, x, y, z = state[X.theta_y], state[X.theta_z], state[X.x], state[X.y], state[X.z]
    wy, wz = state[X.omega_y], state[X.omega_z]
    f = np.zeros(coils.shape[0], dtype=out.dtype)
    for j in range(coils.shape[0]):
        for k in range(coils.shape[1]):
            f[j] += coils[j, k] * currents[k]
    # B at r and its gradient J[i][j] = dB_i/dx_j.
    bx = f[_BX] + f[_BXX] * x + f[_BXY] * y + f[_BXZ] * z + 0.5 * (
        f[_BXXX] * x * x + f[_BXYY] * y * y + f[_BXZZ] * z * z
        + 2.0 * (f[_BXYX] * x * y + f[_BXZX] * x * z + f[_BXYZ] * y * z)
    )
    by = f[_BY] + f[_BXY] * x + f[_BYY] * y + f[_BYZ] * z
    bz = f[_BZ] + f[_BXZ] * x + f[_BYZ] * y + f[_BZZ] * z
    jxx = f[_BXX] + f[_BXXX] * x + f[_BXYX] * y + f[_BXZX] * z
    jxy = f[_BXY] + f[_BXYX] * x + f[_BXYY] * y + f[_BXYZ] * z
    jxz = f[_BXZ] + f[_BXZX] * x + f[_BXYZ] * y + f[_BXZZ] * z
    cy, sy, cz, sz = np.cos(ty), np.sin(ty), np.cos(tz), np.sin(tz)
    ux, uy, uz = cy * cz, cy * sz, -sy
    mx, my, mz = vm * ux, vm * uy, vm * uz
    fx = mx * jxx + my * f[_BXY] + mz * f[_BXZ] + wrench[WRENCH.force_x]
    fy = mx * jxy + my * f[_BYY] + mz * f[_BYZ] + wrench[WRENCH.force_y]
    fz = mx * jxz + my * f[_BYZ] + mz * f[_BZZ] + wrench[WRENCH.force_z] - mass * g
    tx = my * bz - mz * by
    t_y = mz * bx - mx * bz + wrench[WRENCH.torque_y]
    t_z = mx * by - my * bx + wrench[WRENCH.torque_z]
    # u x du/dtheta_y = (-sz, cz, 0) and u x du/dtheta_z = (sy cy cz, sy cy sz, cy^2).
    q_y = -sz * tx + cz * t_y
    q_z = cy * (sy * (cz * tx + sz * t_y) + cy * t_z)
    out[X.theta_y] = wy
    out[X.theta_z] = wz
    out[X.x] = state[X.v_x]
    out[X.y] = state[X.v_y]
    out[X.z] = state[X.v_z]
    out[X.omega_y] = q_y / inertia - sy * cy * wz * wz
    out[X.omega_z] = (q_z / inertia + 2.0 * sy * cy * wy * wz) / (cy * cy)
    out[X.v_x] = fx / mass
    out[X.v_y] = fy / mass
    out[X.v_z] = fz / mass


def plant_rhs(p: LamstfParams, state: np.ndarray, currents_a: np.ndarray, wrench_n: np.ndarray | None = None) -> np.ndarray:
    """``plant_derivative`` as a function: d(state)/dt for coil currents (A) and an optional
    wrench (torque y, z in N m, force x, y, z in N)."""
    state = np.asarray(state)
    currents = np.asarray(currents_a)
    dtype = np.result_type(state.dtype, currents.dtype, float)
    wrench = np.zeros(5, dtype) if wrench_n is None else np.asarray(wrench_n, dtype)
    out = np.empty(N_PLANT, dtype)
    plant_derivative(state.astype(dtype), currents.astype(dtype), coil_matrix(p.table_scales), plant_constants(p), wrench, out)
    return out


def plant_jacobian(p: LamstfParams, state: np.ndarray, currents_a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) = d(rhs)/d(state), d(rhs)/d(currents) at (state, currents), exact to rounding: the
    complex-step derivative of ``plant_derivative`` (``twin.analysis.complex_step_jacobian``).
    At the suspension point it is the paper's eqs. (3)-(7) (tests/test_lamstf_model.py)."""
    return complex_step_jacobian(lambda x, i: plant_rhs(p, x, i), state, currents_a)


def axis_of(theta_y: float, theta_z: float) -> np.ndarray:
    """The cylinder's unit axis for a pitch and a yaw (rad): (cos ty cos tz, cos ty sin tz, -sin ty)."""
    return np.array([np.cos(theta_y) * np.cos(theta_z), np.cos(theta_y) * np.sin(theta_z), -np.sin(theta_y)])
