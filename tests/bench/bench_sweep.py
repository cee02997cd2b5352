"""Sweep throughput: the balls paper's Fig. 7 map (K1 x reference, 100 x 100 runs of 2 s each), end
to end (`maglev-twin sweep` as a user runs it: validation, the pool's start-up, every run, the
CSV) on every core, beside the same runs one after another in one process (a sample of them, scaled).

Goal (issue 11): the 10,000 runs in under 20 s on this machine's two cores. Prints runs per
second per core for both.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from twin.sweep import SweepSpec, run_point

GRID = ["--grid", "gains.k1=20:150:100", "--grid", "setpoint.z1=0.016:0.019:100"]


def measure() -> dict:
    """Prints what the benchmark measures and returns it: ``{"cores", "runs", "wall_s" (end to end),
    "runs_per_s", "serial_runs_per_s" (one process), "speedup" (the pool over one process)}``."""
    cores = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "fig7.csv"
        started = time.perf_counter()
        subprocess.run([sys.executable, "-m", "server.cli", "sweep", "--rig", "balls", "--duration", "2", *GRID, "--out", str(out), "--quiet"], check=True)
        wall = time.perf_counter() - started
        rows = sum(1 for _ in out.open()) - 1
    print(f"end to end: {rows:,} runs of 2 s in {wall:.1f} s on {cores} cores: {rows / wall:.0f} runs/s, {rows / wall / cores:.0f} per core")
    spec = SweepSpec.from_dict({"rig": "balls", "duration_s": 2.0, "grid": {"gains.k1": "20:150:100", "setpoint.z1": "0.016:0.019:100"}})
    points = spec.settings_points()[::50]  # 200 points spread over the map
    run_point(spec.base, points[0])  # warm
    started = time.perf_counter()
    for point in points:
        run_point(spec.base, point)
    serial = len(points) / (time.perf_counter() - started)
    print(f"one process, one run after another: {serial:.0f} runs/s; the 10,000 would take {10_000 / serial:.1f} s")
    print(f"goal: the map end to end under 20 s: {'met' if wall < 20 else 'NOT met'} ({wall:.1f} s); "
          f"pool speed-up {rows / wall / serial:.2f}x on {cores} cores")
    return {"cores": cores, "runs": rows, "wall_s": wall, "runs_per_s": rows / wall, "serial_runs_per_s": serial, "speedup": rows / wall / serial}


def main() -> None:
    measure()


if __name__ == "__main__":
    main()
