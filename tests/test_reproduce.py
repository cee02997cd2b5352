"""`maglev-twin reproduce --quick`: the report, its figures and data, and every "reproduces"
verdict checked against its tolerance here."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from server.tools.reproduce import (
    CALIBRATED,
    CONSISTENT,
    DIFFERS,
    INCONSISTENT,
    INDEPENDENT,
    KINDS,
    NOT_REPRODUCIBLE,
    REPRODUCES,
    reproduce,
    summary_table,
)

README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.fixture(scope="module")
def quick_report(tmp_path_factory):
    """``reproduce --quick`` once for this module, on every core (two jobs at least: the pool's path)."""
    from server.tools.reproduce.jobs import cores

    out = tmp_path_factory.mktemp("quick")
    return out, reproduce(out, quick=True, jobs=max(2, cores()))


def test_reproduce_quick_writes_the_report_and_every_reproducing_verdict_holds(quick_report):
    tmp_path, items = quick_report
    assert {i.rig for i in items} == {"balls", "lamstf", "angstrom"}
    for item in items:
        assert item.kind in KINDS, item.key  # every verdict says what kind of check it is
        assert item.verdict in (REPRODUCES, DIFFERS, NOT_REPRODUCIBLE, CONSISTENT, INCONSISTENT, CALIBRATED)
        if item.verdict == REPRODUCES:  # only an independent check may reproduce a paper's number
            assert item.kind == INDEPENDENT, item.key
        if item.kind == CALIBRATED:
            assert item.reason, item.key  # says what it was calibrated from
        if item.verdict in (REPRODUCES, CONSISTENT, CALIBRATED):
            for twin_value, paper_value, rtol in item.checks:
                assert abs(twin_value - paper_value) <= rtol * abs(paper_value), (item.key, twin_value, paper_value)
        if item.verdict == DIFFERS:
            assert item.reason or item.checks, item.key  # a difference says why, or shows its numbers
        if item.figure:
            png = tmp_path / item.figure
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
            assert png.with_suffix(".csv").read_text().count("\n") >= 7  # the data behind the figure
    report = (tmp_path / "report.md").read_text()
    assert "| lamstf | Table 4" in report and "![" in report and "- kind of check: calibrated" in report
    assert "Built by `maglev-twin reproduce --quick` in " in report and " cores." in report  # says how long it took
    assert sum(i.verdict == REPRODUCES for i in items) >= 8
    # The README's summary is this command's output, not typed: rebuild it when an item changes.
    assert summary_table(items) in README.read_text(), "README's summary table differs from `maglev-twin reproduce --quick`"
    assert all(item.wall_s > 0 and item.task for item in items)  # each item says how long the work behind it took


UNIT = re.compile(r"\[[^\]]+\]")


def test_every_figure_has_units_on_its_axes_and_the_balls_and_lamstf_figures_mark_the_papers_values(quick_report):
    out, items = quick_report
    figures = [item for item in items if item.figure]
    assert len(figures) >= 14
    for item in figures:
        axes = json.loads((out / item.figure).with_suffix(".json").read_text())["axes"]  # as matplotlib drew them
        for ax in axes:
            assert UNIT.search(ax["ylabel"]), (item.figure, ax["ylabel"])
        assert UNIT.search(axes[-1]["xlabel"]), (item.figure, axes[-1]["xlabel"])  # stacked panels share the bottom one's
        if item.rig in ("balls", "lamstf"):
            marks = [label for ax in axes for label in ax["legend"] if label.startswith("paper")]
            assert marks, (item.figure, [ax["legend"] for ax in axes])


def test_quick_curves_have_enough_points_to_be_curves(quick_report):
    out, items = quick_report
    for item in items:
        if item.figure and item.rig in ("balls", "lamstf"):
            for ax in json.loads((out / item.figure).with_suffix(".json").read_text())["axes"]:
                assert all(n >= 50 for n in ax["line_points"]), (item.figure, ax["line_points"])


def test_a_parallel_run_gives_the_serial_runs_items_and_figures(quick_report, tmp_path):
    out, parallel = quick_report
    rigs = ["balls", "lamstf"]  # the balls' sweeps run on the shared pool, the rest in workers
    serial = reproduce(tmp_path, rigs, quick=True, jobs=1)
    assert serial == [item for item in parallel if item.rig in rigs]  # same items, same order, every number
    assert {i.task for i in serial if i.rig == "balls"} == {i.task for i in parallel if i.rig == "balls"}
    for item in serial:
        if item.figure:
            csv = Path(item.figure).with_suffix(".csv")
            assert (tmp_path / csv).read_text() == (out / csv).read_text(), csv


def test_jobs_is_validated(tmp_path):
    from server.cli import build_parser
    from server.tools.reproduce.jobs import check_jobs, cores

    assert check_jobs(None) == cores() >= 1 and check_jobs(3) == 3
    for bad in (0, -1, 1.5, True, "2"):
        with pytest.raises(ValueError, match="jobs must be a whole number >= 1"):
            check_jobs(bad)
    with pytest.raises(ValueError):
        reproduce(tmp_path, ["lamstf"], quick=True, jobs=0)
    assert not (tmp_path / "report.md").exists()  # refused before any work
    assert build_parser().parse_args(["reproduce", "--jobs", "2"]).jobs == 2
    for bad in ("0", "x", "1.5"):
        with pytest.raises(SystemExit):
            build_parser().parse_args(["reproduce", "--jobs", bad])


def test_the_cli_prints_the_summary_table(tmp_path):
    done = subprocess.run([sys.executable, "-m", "server.cli", "reproduce", "--rig", "lamstf", "--out", str(tmp_path), "--quick"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "| lamstf | Table 1" in done.stdout and (tmp_path / "report.md").exists()


def _lamstf_linearization():
    from twin import Simulator, make_rig
    from twin.analysis import linearize

    rig = make_rig("lamstf")
    return linearize(rig, Simulator(rig, settings={"mode": "analog"}).settings)


def test_lamstf_table_1_compares_complex_eigenvalues_so_a_swapped_one_fails():
    import numpy as np

    from server.tools.reproduce.lamstf import _table_1

    poles = np.asarray(_lamstf_linearization().open_loop_poles, complex)
    assert _table_1(poles).verdict == REPRODUCES
    swapped = poles.copy()
    k = int(np.argmax(np.abs(swapped.imag)))  # the pitch/x coupling, +-7.97i: as if its stiffness had the wrong sign
    swapped[k] = complex(swapped[k].imag, swapped[k].real)
    assert _table_1(swapped).verdict == DIFFERS


def test_lamstf_table_4_assigns_all_ten_rows_one_to_one():
    from server.tools.reproduce.lamstf import _table_4, assigned
    from twin.rigs.lamstf.paper import TABLE_4_FREQUENCY_DAMPING

    item = _table_4(_lamstf_linearization().closed_loop_poles)
    assert len(TABLE_4_FREQUENCY_DAMPING) == 10 and len(item.checks) == 20 and item.twin.count("/") == 10
    assert item.verdict == REPRODUCES
    # One to one: nearest-neighbour matching would give both 641.4 rows the same pole; the assignment cannot.
    assert assigned([[1.0, 1.0], [2.0, 1.0]], [[1.1, 1.0], [1.2, 1.0]]) == [0, 1]


def test_lamstf_table_2_lists_every_pole_with_its_damping_and_the_unstable_one_at_10_rad_s(tmp_path):
    from server.tools.reproduce.lamstf import _table_2

    item = _table_2(tmp_path)
    ten = item.twin.split(";")[0]
    assert ten.startswith("10/0.707:") and "right half plane" in ten and ten.count("/") == 3  # two stable poles and the unstable one
    assert "10 rad/s the twin's coupled loop is unstable" in item.reason
    assert item.paper.count(";") == 9  # all ten rows of the paper's table, damping columns included
    rows = (tmp_path / "lamstf-table2.csv").read_text().splitlines()
    assert len(rows) == 11 and float(rows[1].split(",")[-1]) > 0  # 10 rad/s: the largest real part is positive


def test_balls_row_beta_says_whether_its_rest_point_is_stable_and_gamma_rounds_positions_only(tmp_path):
    from server.tools.reproduce.balls import _balls_beta, _balls_gamma

    beta = _balls_beta()
    assert "analysed with the stand out of the way it is unstable (a pole at +" in beta.twin and beta.verdict == DIFFERS
    fig13 = next(i for i in _balls_gamma(tmp_path) if i.key == "fig-13")
    assert "printed positions" in fig13.tolerance  # the set currents are settings: they add no rounding


def test_angstrom_b_xx_gives_both_readings_of_the_scans_end_with_their_numbers():
    from server.tools.reproduce.angstrom_scan import angstrom_fig7_damping, b_xx

    item = angstrom_fig7_damping(b_xx(25e-6), b_xx(-20e-6))
    assert "at the printed end -20 um" in item.twin and "over a symmetric stroke, at -25 um: 366," in item.twin
    assert "symmetric" in item.reason and "null gaps" in item.reason and item.verdict == DIFFERS
    assert "the x probes c2, c3 -5.34 um alone give the end but 143,420 at the start" in item.twin  # the fitted-gap reading
    assert "both ends need c2, c3 -6.10 um and a3, a6 +14.44 um" in item.twin
    assert round(item.data["b_xx_end_n_s_m"]) == 313136 and round(item.data["b_xx_symmetric_n_s_m"]) == 366208


def test_angstrom_scan_reports_the_deviation_with_and_without_the_dac_and_with_null_gap_errors(tmp_path):
    from server.tools.reproduce.angstrom_scan import angstrom_fig7

    item, _ = angstrom_fig7(tmp_path)
    assert "nm with the nominal model with the 12-bit DAC (its only error: the DAC's quantization)" in item.twin
    assert "nm with the nominal model without the DAC's quantization" in item.twin
    assert "with null gaps off by 1 um (actuators), 0.5 um (probes):" in item.twin and "not the paper's mechanism" in item.reason
    data = item.data
    assert data["deviation_no_dac_m"] < 0.2 * data["deviation_dac_m"] < data["deviation_gap_errors_m"]  # the DAC's is most of it
    columns = (tmp_path / "figures" / "angstrom-fig7-8.csv").read_text().splitlines()[0].split(",")
    assert {"deviation_m", "deviation_no_dac_m", "deviation_gap_errors_m"} <= set(columns)


def test_angstrom_b_xx_fitted_null_gaps_are_calibrated_and_say_what_else_they_change(tmp_path):
    from server.tools.reproduce.angstrom_scan import angstrom_fitted_gaps

    item = angstrom_fitted_gaps(tmp_path)
    assert item.kind == CALIBRATED and item.verdict == CALIBRATED and "derived from these two b_xx values" in item.reason
    assert abs(item.data["fitted_probes_c2_c3_m"] + 6.10e-6) < 0.01e-6 and abs(item.data["fitted_actuators_a3_a6_m"] - 14.44e-6) < 0.01e-6
    assert "the x probes c2, c3 -6.10 um and the x actuators a3, a6 +14.44 um" in item.twin
    assert "b_xx +8.8%, b_thz_thz +9.9%" in item.twin and "from its best-fit line" in item.twin  # what else they change
    assert item.data["b_yy_change"] == 0.0 and item.data["scan_deviation_m"] > 0
