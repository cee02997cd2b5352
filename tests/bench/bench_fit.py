"""``maglev-twin fit`` on 60 s of an Angstrom recording: how long it takes on this machine's cores
(issue 27's target: under a minute on 2 cores).

The recording: ``maglev-twin simulate`` of a mis-built Angstrom (buoyancy 0.978, C 2.55e-6 N m^2/A^2,
actuator null gaps 1 um off), 60 s in mode position with setpoint steps back and forth on z, x and
theta_x every 2 s and force and torque pulses between them (the CSV carries its schedule). Then
``maglev-twin fit`` of those three params, as a user runs it (a fresh process: its imports and its
pool's start-up are in the time), on every core. Prints the wall time, its ratio to the 60 s target,
the model's runs, and each estimate against the truth in its uncertainties.

``python tests/bench/bench_fit.py``
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RECORDING_S = 60.0
TARGET_S = 60.0
TRUTH = {"params.buoyancy_fraction": 0.978, "params.force_constant_n_m2_a2": 2.55e-6, "params.actuator_null_gap_error_m": 1e-6}


def schedule() -> dict:
    steps = [("z", 2e-5), ("x", 2e-5), ("theta_x", 1e-4)]
    commands = [{"t": 1 + 2 * k, "setpoint": {axis: value * (-1) ** (k // 3)}} for k, (axis, value) in enumerate(steps * 10) if 1 + 2 * k < RECORDING_S]
    pulses = [("force/z", 0.5), ("torque/theta_x", 0.02)]
    commands += [{"t": 2 + 2 * k, "disturbance": {name: value, "duration_s": 0.05}} for k, (name, value) in enumerate(pulses * 15) if 2 + 2 * k < RECORDING_S]
    return {"rig": "angstrom", "duration_s": RECORDING_S, "seed": 11, "settings": dict(TRUTH), "commands": commands}


def measure() -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "schedule.json").write_text(json.dumps(schedule()))
        cli = [sys.executable, "-m", "server"]
        subprocess.run([*cli, "simulate", "--schedule", str(folder / "schedule.json"), "--out", str(folder / "run.csv"), "--quiet"], check=True)
        names = ",".join(name.removeprefix("params.") for name in TRUTH)
        started = time.perf_counter()
        done = subprocess.run([*cli, "fit", str(folder / "run.csv"), "--rig", "angstrom", "--params", names, "--out", str(folder / "fit.json")],
                              capture_output=True, text=True, check=True)
        wall = time.perf_counter() - started
        result = json.loads((folder / "fit.json").read_text())
    fitted = result["fit"]
    cores = len(os.sched_getaffinity(0))
    print(done.stdout)
    print(f"fit of {RECORDING_S:g} s of an Angstrom recording, {len(TRUTH)} params: {wall:.1f} s on {cores} cores "
          f"({wall / TARGET_S:.2f} of the {TARGET_S:g} s target), {fitted['evaluations']} runs of the model")
    errors = {}
    for name, true in TRUTH.items():
        estimate, uncertainty = result["params"][name], fitted["uncertainty"][name]
        errors[name] = (estimate - true) / uncertainty
        print(f"  {name.removeprefix('params.')}: {estimate:.6g} (truth {true:.6g}): {errors[name]:+.1f} uncertainties")
    return {"wall_s": wall, "target_s": TARGET_S, "cores": cores, "evaluations": fitted["evaluations"], "errors": errors,
            "recording_s": RECORDING_S}


if __name__ == "__main__":
    measure()
