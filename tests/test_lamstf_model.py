"""LAMSTF's magnetic model against its paper's appendix and Table 1 (groundwork for the rig)."""

from __future__ import annotations

import numpy as np
import pytest

from twin.rigs.lamstf.model import (
    LamstfParams,
    axis_of,
    b_tilde,
    bias_currents,
    closed_loop_matrix,
    design_gains,
    designed_omega_zeta,
    fields_at,
    laplace_residuals,
    linear_model,
    plant_jacobian,
    plant_rhs,
)

P = LamstfParams()

TABLE_A2 = {  # bias fields and gradients at the suspension point, T, T/m, T/m^2
    "x": -8.1863e-03, "xz": 9.6504e-02, "xxx": 4.9139e-01, "xzx": -2.4689e-04, "xyy": 9.4051e-01, "xzz": -8.9865e-03,
}
TABLE_1 = [  # open-loop eigenvalues, 1/s: compass needle x2, y translation, stable coupling, z translation
    -58.7793, 58.7793, -57.8061, 57.8061, 9.7764, -9.7764, 7.9697j, -7.9697j, 0.9556j, -0.9556j,
]


def test_the_bias_currents_carry_the_weight_and_nothing_else():
    currents = bias_currents(P)
    wrench = b_tilde(P) @ currents
    assert wrench[:4] == pytest.approx(np.zeros(4), abs=1e-12)
    assert wrench[4] == pytest.approx(P.mass_kg * P.g_m_s2)
    # Coils 2 and 5, 3 and 4 are mirror pairs about the x-z plane: equal bias currents (paper Sec. 2).
    assert currents[1] == pytest.approx(currents[4]) and currents[2] == pytest.approx(currents[3])
    assert currents.min() == pytest.approx(-14.17, abs=0.01) and currents.max() == pytest.approx(11.47, abs=0.01)
    assert np.linalg.matrix_rank(b_tilde(P)) == 5


def test_the_bias_fields_and_gradients_are_table_a2():
    fields = fields_at(bias_currents(P))
    for name, printed in TABLE_A2.items():  # 0.04 % low with standard gravity: see G_STANDARD_M_S2
        assert fields[name] == pytest.approx(printed, rel=1e-3), name
    # By the array's symmetry about the x-z plane the y field and its x, z derivatives vanish.
    for name in ("y", "xy", "yz", "xyx", "xyz"):
        assert fields[name] == pytest.approx(0.0, abs=1e-12), name


def test_the_linearized_plant_has_table_1s_eigenvalues():
    a, _ = linear_model(P)
    eigenvalues = np.linalg.eigvals(a)
    for printed in TABLE_1:
        nearest = eigenvalues[np.argmin(np.abs(eigenvalues - printed))]
        assert abs(nearest - printed) <= 1e-4 * abs(printed), (printed, nearest)  # issue: 0.1 %; twin: 0.01 %


def test_the_printed_gradients_are_used_as_printed_though_not_harmonic():
    residuals = laplace_residuals()
    assert np.abs(residuals["first_order"]).max() < 1e-9  # divergence-free
    assert residuals["second_order_bx"][0] == pytest.approx(-1.8228e-2)  # not Laplace: documented


# ------------------------------------------------------------------------------------- design
TABLE_4 = [  # (natural frequency rad/s, damping) of the closed loop, omega = 75, zeta = 0.707, roll-off 750 rad/s
    (85.39, 0.648), (76.91, 0.730), (81.48, 0.703), (81.09, 0.669), (81.50, 0.703),
    (635.2, 1.0), (635.3, 1.0), (635.4, 1.0), (641.4, 1.0), (641.4, 1.0),
]
TABLE_2_AT_75 = [(76.820, 0.690), (73.133, 0.725)]  # the coupled pitch/x poles for a 75 rad/s, 0.707 design


def frequency_damping(matrix: np.ndarray) -> list[tuple[float, float]]:
    """(|s|, -Re s / |s|) of each pole pair (one per conjugate pair, each real pole on its own)."""
    poles = np.linalg.eigvals(matrix)
    return sorted((abs(s), -s.real / abs(s)) for s in poles if s.imag >= -1e-9)


def test_table_4_closed_loop_poles_with_the_lead_network():
    twin = frequency_damping(closed_loop_matrix(P, *design_gains(P, 75.0, 0.707)))
    assert len(twin) == len(TABLE_4)
    for printed in TABLE_4:
        nearest = min(twin, key=lambda fz: abs(fz[0] - printed[0]) + 100 * abs(fz[1] - printed[1]))
        assert nearest[0] == pytest.approx(printed[0], rel=5e-3) and nearest[1] == pytest.approx(printed[1], abs=5e-3), (printed, nearest)


@pytest.mark.parametrize("omega", [20.0, 75.0, 150.0, 400.0])
@pytest.mark.parametrize("zeta", [0.1, 0.5, 0.707, 1.0])
def test_the_designed_gains_place_the_poles_of_every_decoupled_axis(omega, zeta):
    position, rate = design_gains(P, omega, zeta)
    omegas, zetas = designed_omega_zeta(P, position, rate)  # P/R and omega/zeta always agree
    assert np.allclose(omegas, omega) and np.allclose(zetas, zeta)
    pd = frequency_damping(closed_loop_matrix(P, position, rate, roll_off_rad_s=None))
    # yaw, y and z are uncoupled (eqs. 13, 15, 16): their poles are the design's (with zeta = 1
    # a double real pole at -omega, which the eigenvalue solver splits by ~1e-5 of omega).
    at_design = [fz for fz in pd if abs(fz[0] - omega) < 1e-4 * omega and abs(fz[1] - zeta) < 1e-4]
    assert len(at_design) >= 3, pd


def test_table_2_follows_from_a_coupling_without_the_cores_moment():
    """Table 2's coupled poles do not follow from eq. (27) with the paper's own K B_xz = v M B_xz:
    they do when the coupling term is (B_xz)^2 / (I_c m_c), the v M factor left out."""
    position, rate = design_gains(P, 75.0, 0.707)
    omega2 = 75.0**2
    kb_xz = P.vm_a_m2 * fields_at(bias_currents(P))["xz"]
    for coupling, expected in ((kb_xz, "differs"), (kb_xz / P.vm_a_m2, "matches")):
        split = coupling / np.sqrt(P.inertia_kg_m2 * P.mass_kg)  # (s^2 + 2 zeta w s + w^2)^2 = split^2
        frequencies = sorted(np.sqrt([omega2 + split, omega2 - split]))
        matches = np.allclose(frequencies, sorted(f for f, _ in TABLE_2_AT_75), rtol=2e-3)
        assert matches == (expected == "matches"), (coupling, frequencies)
    # The twin's full coupled model (pure PD) agrees with eq. (27) done right: 79.0 and 70.7 rad/s.
    twin = [f for f, _ in frequency_damping(closed_loop_matrix(P, position, rate, roll_off_rad_s=None))]
    assert any(abs(f - 79.035) < 0.01 for f in twin) and any(abs(f - 70.735) < 0.01 for f in twin)


# --------------------------------------------------------------------------- nonlinear plant
def test_the_nonlinear_plant_rests_at_the_bias_currents_and_linearizes_to_eqs_3_to_7():
    currents = bias_currents(P)
    rest = np.zeros(10)
    assert plant_rhs(P, rest, currents) == pytest.approx(np.zeros(10), abs=1e-9)
    a, b = linear_model(P)
    jac_a, jac_b = plant_jacobian(P, rest, currents)
    assert jac_a == pytest.approx(a, rel=1e-9, abs=1e-9 * np.abs(a).max())
    assert jac_b == pytest.approx(b, rel=1e-9, abs=1e-9 * np.abs(b).max())
    # The complex-step Jacobian against central differences of the same plant, away from the point.
    state = np.array([0.02, -0.01, 3e-4, -2e-4, 1e-4, 0.3, -0.2, 1e-3, 2e-3, -1e-3])
    jac_a, jac_b = plant_jacobian(P, state, currents + 0.5)
    fd_a = np.column_stack([(plant_rhs(P, state + h, currents + 0.5) - plant_rhs(P, state - h, currents + 0.5)) / 2e-7 for h in 1e-7 * np.eye(10)])
    assert jac_a == pytest.approx(fd_a, rel=1e-5, abs=1e-6 * np.abs(fd_a).max())
    assert pitch_of(state) == pytest.approx((0.02, -0.01))


def pitch_of(state: np.ndarray) -> tuple[float, float]:
    u = axis_of(state[0], state[1])
    return float(np.arcsin(-u[2])), float(np.arctan2(u[1], u[0]))


def test_the_nonlinear_plant_is_nonlinear_away_from_the_point():
    currents = bias_currents(P)
    a, _ = linear_model(P)
    q = np.zeros(10)
    q[4] = 2e-3  # 2 mm up: the printed field model is linear in z for a level cylinder
    assert plant_rhs(P, q, currents)[9] == pytest.approx((a @ q)[9], rel=1e-6)
    q = np.zeros(10)
    q[0] = 0.3  # 0.3 rad of pitch: the compass-needle torque goes as sin(theta), not theta
    b_z = fields_at(currents)["z"]  # ~0: the bias currents sum to ~0 and K_z is the same for every coil
    compass = P.vm_a_m2 * (-np.sin(0.3) * fields_at(currents)["x"] - np.cos(0.3) * b_z) / P.inertia_kg_m2
    assert plant_rhs(P, q, currents)[5] == pytest.approx(compass, rel=1e-9)
    assert abs(compass - (a @ q)[5] * np.sin(0.3) / 0.3) < 1e-3 * abs(compass)
    # and the magnetic lift falls with cos(theta): the cylinder sinks
    assert plant_rhs(P, q, currents)[9] == pytest.approx(-P.g_m_s2 * (1 - np.cos(0.3)), rel=1e-3)


def test_a_yaw_rate_and_a_pitch_rate_exchange_energy_as_a_rigid_body_does():
    """No field: the free axis turns at constant |u'| (kinetic energy conserved, Lagrange's
    equations of the non-spinning symmetric body), whatever mix of pitch and yaw rates."""
    from scipy.integrate import solve_ivp

    state = np.array([0.2, 0.1, 0, 0, 0, 3.0, 5.0, 0, 0, 0])
    sol = solve_ivp(lambda _t, x: plant_rhs(P, x, np.zeros(5), np.array([0, 0, 0, 0, P.mass_kg * P.g_m_s2])), (0, 0.5), state, rtol=1e-11, atol=1e-12)

    def energy(x):
        return x[5] ** 2 + np.cos(x[0]) ** 2 * x[6] ** 2

    assert energy(sol.y[:, -1]) == pytest.approx(energy(state), rel=1e-8)
