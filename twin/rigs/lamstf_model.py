"""LAMSTF's magnetic model from its paper (Cox & Groom, NASA Langley; seeds/003): the parameter
tables, the bias currents and the linearized plant. Groundwork for the LAMSTF rig (issue 9): the
rig class, its controller, sensors and catalog build on this module; it is not registered yet.

Frames (paper Fig. 1): inertial x, y, z with z up; the cylinder's body axis x-bar is along x at
equilibrium, its core magnetized along x-bar (M_x-bar > 0, aligned 180 degrees from the
suspension field B_x < 0). Pitch theta_y and yaw theta_z rotate about y and z; roll about the
cylinder's own axis (x-bar) is not controlled (the magnet is axisymmetric: no magnetic torque
about its axis) and not modelled.

The coil tables (Table A3) give, per ampere of each coil, the field, its first-order gradients and
its second-order gradients at the suspension point. The field near that point is their Taylor
expansion. The printed second-order gradients do not satisfy Laplace's equation (for coil 1,
K_xxx + K_xyy + K_xzz = 3.434e-3 - 2.1916e-2 + 2.54e-4 = -1.82e-2 T/m^2/A, not 0), while the
first-order ones are divergence-free (K_xx + K_yy + K_zz = 0 for every coil): they are used as
printed, so that Table 1 reproduces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.analysis import continuous_closed_loop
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


def closed_loop_matrix(p: LamstfParams, position_gain: np.ndarray, rate_gain: np.ndarray, roll_off_rad_s: float | None = ROLL_OFF_RAD_S) -> np.ndarray:
    """State matrix of the coupled linear plant (eqs. 3-7) under the decoupled controller: the
    commanded wrench -(P + s R) q per axis, through B-tilde^-1 to coil currents (eq. 10); each loop
    the lead network of eq. (35) with ``roll_off_rad_s`` (one state per axis), or the pure PD of
    eqs. (17)-(21) when None. States: the plant's 10, then the controller's."""
    a, b = linear_model(p)
    to_currents = np.linalg.inv(b_tilde(p))
    if roll_off_rad_s is None:  # wrench = -(P q + R q'), with q' a state of the plant
        gain = -np.hstack([np.diag(position_gain), np.diag(rate_gain)])
        return continuous_closed_loop(a, b, ControllerModel.static(to_currents @ gain, np.eye(10)))
    ac, bc, cc, dc = lead_network(position_gain, rate_gain, roll_off_rad_s)
    measured = np.hstack([np.eye(5), np.zeros((5, 5))])  # the sensors give positions only
    return continuous_closed_loop(a, b, ControllerModel(ac, bc, -to_currents @ cc, -to_currents @ dc, measured))


# --------------------------------------------------------------------------- nonlinear plant
PLANT_STATE = ("x", "y", "z", "u_x", "u_y", "u_z", "v_x", "v_y", "v_z", "w_x", "w_y", "w_z")
"""Nonlinear plant state, world frame (z up, origin at the suspension point): position r (m),
the cylinder's axis u (unit vector; the core's moment is vM u), velocity v (m/s) and the angular
velocity w (rad/s) perpendicular to u. The cylinder is axisymmetric and its magnet has no torque
about its own axis (m x B is perpendicular to m), so a roll rate never starts: roll is not a
state, which is how the twin treats the uncontrolled axis."""


def field_model(currents_a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The Taylor model of the field near the suspension point for coil currents (A):
    (B0 (3,) in T, G (3, 3) with G[i, j] = dB_i/dx_j in T/m, H (3, 3) with H[j, k] = d2 B_x /
    dx_j dx_k in T/m^2). Only the second-order gradients of B_x are printed (Table A3); those of
    B_y and B_z would only act through the small transverse moment (angle x offset) and are left out."""
    f = fields_at(np.asarray(currents_a, float))
    b0 = np.array([f["x"], f["y"], f["z"]])
    g = np.array([
        [f["xx"], f["xy"], f["xz"]],
        [f["xy"], f["yy"], f["yz"]],
        [f["xz"], f["yz"], f["zz"]],
    ])
    h = np.array([
        [f["xxx"], f["xyx"], f["xzx"]],
        [f["xyx"], f["xyy"], f["xyz"]],
        [f["xzx"], f["xyz"], f["xzz"]],
    ])
    return b0, g, h


def plant_rhs(p: LamstfParams, state: np.ndarray, currents_a: np.ndarray, wrench_n: np.ndarray | None = None) -> np.ndarray:
    """d(state)/dt of the rigid cylinder in the coils' field (``PLANT_STATE``), gravity along -z.

    The core is a dipole m = vM u. Force F_j = m_i dB_i/dx_j at r (B_x to second order, B_y and
    B_z to first: ``field_model``); torque m x B(r). ``wrench_n``: extra (torque y, torque z in
    N m, force x, y, z in N) in the paper's axes (a disturbance), optional."""
    r, u, v, w = state[0:3], state[3:6], state[6:9], state[9:12]
    b0, g, h = field_model(currents_a)
    grad_bx = g[0] + h @ r  # dB_x/dx_j at r
    grad = np.vstack([grad_bx, g[1], g[2]])  # rows i: dB_i/dx_j
    b_at_r = b0 + g @ r
    b_at_r[0] += 0.5 * r @ h @ r
    moment = p.vm_a_m2 * u
    force = grad.T @ moment + np.array([0.0, 0.0, -p.mass_kg * p.g_m_s2])
    torque = np.cross(moment, b_at_r)
    if wrench_n is not None:
        torque = torque + np.array([0.0, wrench_n[0], wrench_n[1]])
        force = force + np.asarray(wrench_n[2:5], float)
    torque_perp = torque - (torque @ u) * u  # no roll: the axis carries no torque about itself
    w_perp = w - (w @ u) * u
    out = np.empty(12)
    out[0:3] = v
    out[3:6] = np.cross(w_perp, u)
    out[6:9] = force / p.mass_kg
    # L = I w for the non-spinning symmetric body; keep w perpendicular to u as u turns.
    out[9:12] = torque_perp / p.inertia_kg_m2 - (w_perp @ out[3:6]) * u
    return out


def pitch_yaw(u: np.ndarray) -> tuple[float, float]:
    """(theta_y, theta_z) in rad of the axis u: u = (cos ty cos tz, cos ty sin tz, -sin ty)."""
    return float(np.arcsin(np.clip(-u[2], -1.0, 1.0))), float(np.arctan2(u[1], u[0]))


def axis_of(theta_y: float, theta_z: float) -> np.ndarray:
    """The inverse of ``pitch_yaw``: the unit axis for a pitch and a yaw (rad)."""
    return np.array([np.cos(theta_y) * np.cos(theta_z), np.cos(theta_y) * np.sin(theta_z), -np.sin(theta_y)])
