"""Sweeps: validated before anything runs, deterministic wherever a point runs (this process, a
local pool, a Dask cluster on loopback), and the CLI's CSV and heat map."""

from __future__ import annotations

import csv
import subprocess
import sys

import numpy as np
import pytest

from server.tools.sweeps import run_sweep
from twin import ValidationError
from twin.sweep import SweepSpec, run_point

BASE = {"rig": "balls", "duration_s": 0.6, "seed": 3}
GRID = {**BASE, "grid": {"gains.k1": "60:140:3", "setpoint.z1": [0.0165, 0.0175]}, "points": [{"gains.k1": 30.0, "setpoint.z1": 0.0185}]}


@pytest.mark.parametrize("spec,field", [
    ({**BASE, "grid": {"gains.k9": "1:2:3"}}, "grid.gains.k9"),
    ({**BASE, "grid": {"gain.k1": "1:2:3"}}, "grid.gain.k1"),
    ({**BASE, "grid": {}}, "grid"),
    ({**BASE, "grid": {"gains.k1": []}}, "grid.gains.k1"),
    ({**BASE, "grid": {"gains.k1": "20:150:0"}}, "grid.gains.k1"),
    ({**BASE, "grid": {"gains.k1": "20:150:1000", "setpoint.z1": "0.016:0.019:1000"}}, "grid"),
    ({**BASE, "grid": {"gains.k1": "nan:150:3"}}, "grid.gains.k1"),
    ({**BASE, "grid": {"gains.k1": [20, float("inf")]}}, "grid.gains.k1[1]"),
    ({**BASE, "grid": {"gains.k1": "20:500:3"}}, "grid.gains.k1"),  # beyond the gain's range
    ({**BASE, "settings": {"mode": "indirect"}, "grid": {"setpoint.z1": "0.016:0.017:3"}}, "grid.setpoint.z1"),  # derived there
    ({**BASE, "points": [{}]}, "points[0]"),
    ({**BASE, "random": {"n": 10, "ranges": {"params.sensor_noise_std_m": [0, 1]}}}, "random.ranges.params.sensor_noise_std_m"),
    ({**BASE, "duration_s": -1, "grid": {"gains.k1": "20:150:3"}}, "duration_s"),
])
def test_bad_specs_are_refused_naming_the_field_before_anything_runs(spec, field):
    with pytest.raises(ValidationError) as caught:
        SweepSpec.from_dict(spec)
    assert caught.value.field == field


def test_a_grid_is_the_product_then_the_list_then_the_random_samples():
    spec = SweepSpec.from_dict({**GRID, "random": {"n": 4, "seed": 2, "ranges": {"gains.k2": [1.0, 5.0]}}})
    points = spec.settings_points()
    assert spec.count == len(points) == 3 * 2 + 1 + 4
    assert points[:2] == [{"gains.k1": 60.0, "setpoint.z1": 0.0165}, {"gains.k1": 60.0, "setpoint.z1": 0.0175}]
    assert points[6] == {"gains.k1": 30.0, "setpoint.z1": 0.0185}
    assert all(1.0 <= p["gains.k2"] <= 5.0 for p in points[7:])
    assert SweepSpec.from_dict({**GRID, "random": {"n": 4, "seed": 2, "ranges": {"gains.k2": [1.0, 5.0]}}}).settings_points() == points


def same_rows(a: list[dict], b: list[dict]) -> bool:
    def norm(v):
        return "nan" if isinstance(v, float) and np.isnan(v) else v
    return [{k: norm(v) for k, v in r.items()} for r in a] == [{k: norm(v) for k, v in r.items()} for r in b]


def test_the_same_rows_in_this_process_on_a_local_pool_and_point_by_point():
    spec = SweepSpec.from_dict(GRID)
    alone = [run_point(spec.base, p) for p in spec.settings_points()]
    assert same_rows(run_sweep(spec, workers=1), alone)
    assert same_rows(run_sweep(spec, workers=2), alone)
    # The Fig. 7 band: K1 = 30 A/m at 18.5 mm cannot hold the PM; 100 A/m at 17.5 mm does.
    by_point = {(r["gains.k1"], r["setpoint.z1"]): r for r in alone}
    assert by_point[(30.0, 0.0185)]["settled"] is False and by_point[(100.0, 0.0175)]["settled"] is True
    assert by_point[(100.0, 0.0175)]["peak_current_a"] > 0.0


def test_the_same_rows_on_a_dask_cluster_on_loopback():
    from distributed import LocalCluster

    spec = SweepSpec.from_dict(GRID)
    alone = [run_point(spec.base, p) for p in spec.settings_points()]
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None) as cluster:
        assert cluster.scheduler_address.startswith("tcp://127.0.0.1:")
        rows = run_sweep(spec, scheduler=cluster.scheduler_address)
    assert same_rows(rows, alone)


def test_analysis_columns_where_asked():
    spec = SweepSpec.from_dict({**BASE, "grid": {"gains.k1": [100.0, 125.0]}, "analyze": True})
    rows = run_sweep(spec, workers=1)
    assert all(r["max_re_pole"] < 0 and "equilibrium/z1" in r for r in rows)


QUIET = {"rig": "balls", "duration_s": 2.0, "settings": {"mode": "single", "params.sensor_noise": False}}


def test_a_run_that_settles_is_settled_and_its_metrics_are_the_steps():
    row = run_point(QUIET, {"gains.k1": 125.0, "setpoint.z1": 17.61e-3})
    assert row["settled"] and row["fault"] == "" and row["alarm"] == ""
    assert abs(row["steady_error/z1"]) < 1e-7 and 0.0 < row["settling_s/z1"] < 0.5


def test_a_slow_drift_past_a_vanished_equilibrium_is_not_settled():
    # K1 = 55 A/m at 17.8 mm: eq. (3) has no root, and the PM creeps away (dropped after ~4 s);
    # over a 2 s run it moves ~0.3 mm in the last 10 %, a drift, not noise.
    row = run_point(QUIET, {"gains.k1": 55.0, "setpoint.z1": 17.8e-3})
    assert row["fault"] == "" and not row["settled"]
    assert np.isnan(row["settling_s/z1"])


def test_a_body_chattering_on_a_stop_is_not_settled_whatever_tick_the_run_ends_on():
    # K1 = 30 A/m at 16 mm: the sampled loop is unstable at eq. (3)'s root (10 mA); the PM ends
    # bouncing at the EM face with the amplifier toggling at 0 A.
    row = run_point(QUIET, {"gains.k1": 30.0, "setpoint.z1": 16e-3, "params.initial_z1_m": 6.37e-3}, with_analysis=True)
    assert not row["settled"] and "coil_saturated" in row["alarm"]
    assert row["max_re_pole"] < 0 < row["max_re_sampled_pole"]


def test_the_cli_writes_the_rows_and_a_heat_map(tmp_path):
    out, png = tmp_path / "sweep.csv", tmp_path / "map.png"
    done = subprocess.run(
        [sys.executable, "-m", "server.cli", "sweep", "--rig", "balls", "--duration", "0.5", "--grid", "gains.k1=40:140:3",
         "--grid", "setpoint.z1=0.0165,0.0185", "--out", str(out), "--heatmap", str(png), "--workers", "2"],
        capture_output=True, text=True, timeout=120,
    )
    assert done.returncode == 0, done.stderr
    rows = list(csv.DictReader(out.open()))
    assert len(rows) == 6 and rows[0]["gains.k1"] == "40.0" and "settling_s/z1" in rows[0]
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 5000
    assert "6 runs" in done.stdout
    bad = subprocess.run([sys.executable, "-m", "server.cli", "sweep", "--grid", "gains.k9=1:2:3", "--out", str(out)], capture_output=True, text=True)
    assert bad.returncode == 2 and "grid.gains.k9" in bad.stderr and "Traceback" not in bad.stderr


def test_post_sweeps_over_http_runs_beside_the_live_twin_and_gives_the_same_rows():
    import time

    from tests.service import ServiceProcess

    spec = {**BASE, "grid": {"gains.k1": [80.0, 120.0]}}
    alone = [run_point(SweepSpec.from_dict(spec).base, p) for p in SweepSpec.from_dict(spec).settings_points()]
    with ServiceProcess(twin_id="sweeps") as svc:
        status, body = svc.request("POST", "/sweeps", {**BASE, "grid": {"gains.k9": [1.0]}})
        assert (status, body["field"]) == (422, "grid.gains.k9")
        status, body = svc.request("POST", "/sweeps", spec)
        assert status == 202 and body["total"] == 2, body
        deadline = time.monotonic() + 120
        while (summary := svc.get(f"/sweeps/{body['id']}"))["status"] == "running":
            assert time.monotonic() < deadline
            time.sleep(0.2)
        assert summary["status"] == "done" and summary["progress"] == 1.0
        expected = [{k: (None if isinstance(v, float) and np.isnan(v) else v) for k, v in r.items()} for r in alone]
        assert summary["rows"] == expected
        assert svc.request("GET", "/sweeps/nope")[0] == 404
        assert svc.get("/twin")["alive"]


def test_without_the_batch_extra_its_features_are_refused_by_flag_before_any_run(monkeypatch, tmp_path, capsys):
    """The service's image leaves out the ``batch`` extra (matplotlib, Dask): a heat map, a Dask
    cluster or a reproduction then gets one line naming the flag and the install line, exit 2,
    before a single run (no CSV written)."""
    import importlib.util

    from server.cli import main

    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *args: None if name in ("matplotlib", "distributed") else real_find_spec(name, *args))
    out = tmp_path / "rows.csv"
    grid = ["--rig", "balls", "--duration", "0.2", "--grid", "gains.k1=40:140:2", "--grid", "setpoint.z1=0.0165,0.0185", "--out", str(out), "--quiet"]
    cases = [
        (["sweep", *grid, "--heatmap", str(tmp_path / "map.png")], "heatmap: needs matplotlib"),
        (["sweep", *grid, "--scheduler", "tcp://127.0.0.1:1"], "scheduler: needs distributed"),
        (["reproduce", "--rig", "balls", "--quick", "--out", str(tmp_path / "report")], "reproduce: needs matplotlib"),
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        error = capsys.readouterr().err
        assert error.startswith(f"maglev-twin: error: {message}") and "pip install 'maglev-twin[batch]'" in error, error
        assert not out.exists() and not (tmp_path / "report").exists()


def test_a_sweep_too_big_is_refused_readably_before_any_axis_is_built(monkeypatch):
    """Ten refused sweeps of 100,000-value axes cost 0.4-0.8 s of CPU each on the request thread,
    and the refusal printed a 100-digit number (issue 25). Now the points are counted from the
    spec first (0.4 ms here, against 170 ms), and a count too long to read is written ``about 1e+20``."""
    import twin.sweep as sweep
    from twin.errors import ValidationError

    def never(*_args: object) -> None:
        raise AssertionError("an axis was built for a sweep refused by its size")

    monkeypatch.setattr(sweep, "_axis_values", never)
    grid = {"gains.k1": "20:150:100000", "gains.k2": "0:20:100000", "setpoint.z1": "0.016:0.019:100000", "gains.i0": "0.1:0.5:100000"}
    with pytest.raises(ValidationError) as caught:
        sweep.SweepSpec.from_dict({"rig": "balls", "duration_s": 1.0, "grid": grid}, max_points=20_000)
    assert caught.value.field == "grid" and caught.value.message == "about 1e+20 points is more than the 20,000 a sweep may have"
    with pytest.raises(ValidationError) as caught:
        sweep.SweepSpec.from_dict({"rig": "balls", "duration_s": 1.0, "grid": {"gains.k1": "20:150:300", "gains.k2": [1, 2]}}, max_points=200)
    assert caught.value.message == "600 points is more than the 200 a sweep may have"


@pytest.mark.parametrize("field", ["settings", "commands", "grid", "points", "random", "analyze"])
def test_a_null_where_the_spec_takes_an_object_or_a_list_is_refused_not_read_as_absent(field):
    """The API fuzzer's find (issue 25): ``"settings": null`` started a sweep, as if absent, though
    the schema says an object."""
    from twin.errors import ValidationError
    from twin.sweep import SweepSpec

    with pytest.raises(ValidationError) as refused:
        SweepSpec.from_dict({"rig": "balls", "duration_s": 1.0, "grid": {"gains.k1": [10.0]}, field: None})
    assert refused.value.field == field
