"""LAMSTF's magnetic model against its paper's appendix and Table 1 (groundwork for the rig)."""

from __future__ import annotations

import numpy as np
import pytest

from twin.rigs.lamstf_model import LamstfParams, b_tilde, bias_currents, fields_at, laplace_residuals, linear_model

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
