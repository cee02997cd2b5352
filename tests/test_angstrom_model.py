"""The Angstrom Stage's dampers and geometry against its paper (Ludwick, Trumper, Holmes)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from twin.rigs.angstrom import model as m

TRAVEL_M = 50e-6  # +-50 um per axis (the paper's 100 um cube)


def test_damping_constants_and_nominal_dampings_are_the_papers():
    assert m.probe_damping_constant() == pytest.approx(6.2e-8, rel=1e-2)  # b_c, eq. (3)
    assert m.pad_damping_constant() == pytest.approx(9.1e-7, rel=1e-2)  # b_a, eq. (5)
    assert m.probe_damping_constant() / 100e-6**3 == pytest.approx(6.2e4, rel=1e-2)  # B_c at 100 um
    assert m.pad_damping_constant() / 300e-6**3 == pytest.approx(3.4e4, rel=1e-2)  # B_a at 300 um


def test_the_series_of_eq_4_is_converged():
    converged = m.pad_damping_constant()
    assert abs(m.pad_damping_constant(terms=1) - converged) > 1e-2 * converged  # one term is not enough
    assert m.pad_damping_constant(terms=200) == pytest.approx(converged, rel=1e-12)


def test_the_mechanical_time_constant_is_about_15_us():
    b = m.damping_matrix(np.zeros(6))
    tau = np.diag(m.mass_matrix()) / np.diag(b)
    assert tau[:2] == pytest.approx(16e-6, rel=0.1)  # m / b, 'about 15 us' (z: twice the dampers, 8 us)
    assert np.all(tau < 40e-6)


def poses_in_travel():
    corners = itertools.product((-TRAVEL_M, 0.0, TRAVEL_M), repeat=3)
    for x, y, z in corners:
        for angles in ((0, 0, 0), (2e-4, -2e-4, 2e-4), (-2e-4, 2e-4, -2e-4)):
            yield np.array([x, y, z, *angles])


def test_the_damping_matrix_is_symmetric_positive_definite_everywhere_in_the_travel():
    for pose in poses_in_travel():
        b = m.damping_matrix(pose)
        assert np.array_equal(b, b.T)
        assert np.linalg.eigvalsh(b).min() > 0, pose
        assert m.gaps(pose).min() > 0


def test_the_geometry_reproduces_the_appendix_where_it_is_self_consistent():
    """Entry by entry against the appendix as printed, over translations through the travel (the
    appendix keeps the lever arms fixed; the twin turns them with the platen, a 1e-4 effect):
    equal except b_y_thz (printed unlike its transpose b_thz_y) and b_thy_thy (printed with half
    the square of the lever arm that b_z_thy gives a9, a12 and c6)."""
    for pose in (p for p in poses_in_travel() if not p[3:].any()):
        b = m.damping_matrix(pose)
        g = m.gaps(pose)
        printed = m.appendix_damping(g[:12], g[12:])
        mismatch = ~np.isclose(b, printed, rtol=1e-9, atol=1e-9 * np.abs(b).max())
        allowed = np.zeros((6, 6), bool)
        allowed[1, 5] = True  # b_y_thz
        allowed[4, 4] = True  # b_thy_thy
        assert not np.any(mismatch & ~allowed), (pose, np.argwhere(mismatch))
    b0 = m.damping_matrix(np.zeros(6))
    printed0 = m.appendix_damping(m.gaps(np.zeros(6))[:12], m.gaps(np.zeros(6))[12:])
    # With a4's true null gap 10 um short (a manufacturing error) the printed pair parts.
    null = m.nominal_gaps()
    null[3] -= 10e-6
    g = m.gaps(np.zeros(6), null)
    printed = m.appendix_damping(g[:12], g[12:])
    assert printed[1, 5] == pytest.approx(-printed[5, 1])  # not symmetric as printed
    assert m.damping_matrix(np.zeros(6), null)[1, 5] == pytest.approx(printed[5, 1], rel=1e-9)
    ell, ba, bc = m.ELL_M, m.pad_damping_constant(), m.probe_damping_constant()
    # b_thy_thy at the nominal pose: the twin's px^2 sum, 4 ell^2/4 for a9, a12, c6.
    expected = ba * ell**2 / 4 * (1 + 1 + 4 + 1 + 1 + 4) / 300e-6**3 + bc * ell**2 / 4 * (1 + 1 + 4) / 100e-6**3
    assert b0[4, 4] == pytest.approx(expected, rel=1e-9) and printed0[4, 4] < b0[4, 4]


def test_fig_7s_damping_along_the_scan_beside_the_papers():
    """Fig. 7: b_xx rises 'over 2.7 times from 135,300 Ns/m to 369,200 Ns/m' as x goes from +25
    to -20 um. The twin, from eqs. (3), (5) and the nominal gaps: 134,490 (0.6 % off) and 313,140
    Ns/m (15 % off), a factor 2.33. The paper's end values do not follow from one set of
    nominal gaps; its text says its true gaps differed (Fig. 8)."""
    values = []
    for x in (25e-6, -20e-6):
        pose = np.zeros(6)
        pose[0] = x
        values.append(m.damping_matrix(pose)[0, 0])
    print(f"b_xx at x = +25 um: twin {values[0]:,.0f} N s/m, paper 135,300; at -20 um: twin {values[1]:,.0f}, paper 369,200")
    assert values[0] == pytest.approx(135_300, rel=0.01)
    assert values[1] == pytest.approx(313_140, rel=1e-3) and values[1] / values[0] > 2.3


def test_actuator_pairs_oppose_and_span_the_six_axes():
    w = m.wrench_directions(np.zeros(6))[:12]
    pairs = np.array([w[a] for a, _ in m.ACTUATOR_PAIRS])
    for a, b in m.ACTUATOR_PAIRS:
        assert np.allclose(w[a], -w[b])  # attract-only: each axis has a pulling actuator either way
    assert np.linalg.matrix_rank(pairs) == 6
    probes = m.wrench_directions(np.zeros(6))[12:]
    assert np.linalg.matrix_rank(probes) == 6  # six probes see the six axes


def test_the_platen_is_hollow_and_the_oil_carries_98_percent():
    assert 0.005 < m.shell_wall_m() < 0.04
    assert m.net_weight_n() == pytest.approx(0.02 * 3.09 * 9.80665)
    displaced = m.OIL_DENSITY_KG_M3 * np.prod(m.PLATEN_SIZE_M)
    assert displaced / m.PLATEN_MASS_KG == pytest.approx(0.958, abs=1e-3)  # the outer volume alone: 95.8 %
