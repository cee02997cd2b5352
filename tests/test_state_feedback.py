"""The example state-feedback controller (server/examples/state_feedback.py) and the plant it is
designed from: ``analyze --json``'s ``linearization`` against a finite difference of the rig's
own ``plant_rhs``; the LQR + Kalman controller over zenoh in lock-step settles the PM at a new
setpoint with no fault or alarm, and its closed-loop poles are the design's."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
from scipy.linalg import solve_discrete_are
from scipy.signal import cont2discrete

from server.tools.examples.state_feedback import lqr_weights
from tests.service import REPO, free_port, interrupt
from twin import make_rig
from twin.analysis import finite_difference_jacobian
from twin.simulator import Simulator

SETPOINT_M = 0.0172


def analyze_json(*assignments: str) -> dict:
    done = subprocess.run([sys.executable, "-m", "server", "analyze", "--json", "--rig", "balls",
                           *[arg for a in assignments for arg in ("--set", a)]],
                          capture_output=True, text=True, cwd=REPO, timeout=120, check=True)
    return json.loads(done.stdout)


def read_csv(path: Path) -> dict[str, np.ndarray]:
    with open(path) as handle:
        rows = [row for row in csv.reader(handle) if not row[0].startswith("#")]
    return {name.split(" [")[0]: np.array([float(r[i]) for r in rows[1:]]) for i, name in enumerate(rows[0])}


def test_the_linearization_in_analyze_json_is_the_plants_finite_difference_at_the_operating_point() -> None:
    report = analyze_json("mode=single", f"setpoint.z1={SETPOINT_M}")
    lin = report["linearization"]
    assert lin["state_names"] == ["z1", "v1"] and lin["input_names"] == ["current"] and lin["output_names"] == ["measured/z1"]
    assert lin["dt_s"] == 0.001 and lin["c"] == [[1.0, 0.0]]
    assert lin["x_op"] == [report["operating_point"]["z1"], report["operating_point"]["v1"]]
    assert lin["u_op"] == [report["operating_point"]["current"]]
    rig = make_rig("balls")
    settings = Simulator(rig, settings={"mode": "single", "setpoint.z1": SETPOINT_M}).settings
    ix = [rig.plant_state_names.index(name) for name in lin["state_names"]]
    x0 = np.zeros(len(rig.plant_state_names))
    x0[ix] = lin["x_op"]
    x0[rig.plant_state_names.index("z2")] = settings.active_params["target_stand_z_m"]  # inert in single
    u0 = np.array(lin["u_op"])
    assert np.max(np.abs(rig.plant_rhs(x0, u0, settings))) < 1e-9  # an equilibrium
    a_fd = finite_difference_jacobian(lambda x: rig.plant_rhs(x, u0, settings), x0)[np.ix_(ix, ix)]
    b_fd = finite_difference_jacobian(lambda u: rig.plant_rhs(x0, u, settings), u0)[ix, :]
    np.testing.assert_allclose(lin["a"], a_fd, rtol=1e-6, atol=1e-6 * np.abs(a_fd).max())
    np.testing.assert_allclose(lin["b"], b_fd, rtol=1e-6, atol=1e-6 * np.abs(b_fd).max())
    # the open-loop poles of the report are this A's
    np.testing.assert_allclose(sorted(np.linalg.eigvals(np.array(lin["a"])).real), [p[0] for p in report["open_loop_poles"]], rtol=1e-9)


def test_lockstep_the_state_feedback_controller_settles_the_pm_at_the_setpoint_with_its_designed_poles(tmp_path: Path) -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    design_file, out = tmp_path / "design.json", tmp_path / "run.csv"
    controller = subprocess.Popen([sys.executable, "-m", "server.tools.examples.state_feedback", "--listen", endpoint, "--twin-id", "sf",
                                   "--design-out", str(design_file)],
                                  cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        run = subprocess.run([sys.executable, "-m", "server", "simulate", "--rig", "balls", "--duration", "3", "--seed", "7",
                              "--set", "mode=external", "--set", f"setpoint.z1={SETPOINT_M}", "--controller", endpoint,
                              "--twin-id", "sf", "--out", str(out)], capture_output=True, text=True, cwd=REPO, timeout=180)
        assert run.returncode == 0, run.stderr
    finally:
        interrupt(controller)
    _, stderr = controller.communicate()
    assert "Traceback" not in stderr, stderr
    assert "0 missed" in run.stderr and "refused none" in run.stderr, run.stderr

    trace = read_csv(out)
    t, z1, current = trace["t"], trace["position/z1"], trace["current/coil"]
    assert len(t) == 3000 and np.all(trace["mode"] == 2)  # external throughout: never lost
    assert np.all(trace["fault"] == 0) and trace["alarm"][-1] == 0
    last = t >= t[-1] - 0.5
    error = z1[last] - SETPOINT_M
    assert abs(error.mean()) < 20e-6 and np.abs(error).max() < 50e-6, (error.mean(), np.abs(error).max())
    band_m = 20e-6  # a tenth of the 0.2 mm step (2 % would be 4 um, inside what the 10 um sensor noise leaves)
    outside = np.flatnonzero(np.abs(z1 - SETPOINT_M) > band_m)
    settling_s = float(t[outside[-1] + 1]) if len(outside) else 0.0
    rms_um = float(np.sqrt(np.mean(error**2)) * 1e6)
    print(f"\nstate feedback: step {z1[0] * 1e3:.3f} -> {SETPOINT_M * 1e3:.3f} mm, settled within {band_m * 1e6:.0f} um after {settling_s * 1e3:.0f} ms, "
          f"last 0.5 s: mean error {error.mean() * 1e6:+.2f} um, RMS {rms_um:.2f} um, current {current[last].mean():.4f} "
          f"+- {current[last].std() * 1e3:.2f} mA")
    assert settling_s < 0.5

    # the design, recomputed here from the same analyze --json the controller read
    used = json.loads(design_file.read_text())
    lin = used["linearization"]
    report = analyze_json("mode=single", f"setpoint.z1={SETPOINT_M}", f"gains.i0={lin['i0_a']!r}")
    assert report["linearization"] == {k: v for k, v in lin.items() if k != "i0_a"}
    assert abs(lin["x_op"][0] - SETPOINT_M) < 1e-8  # linearized at the setpoint
    a, b, c = (np.array(lin[key]) for key in ("a", "b", "c"))
    ad, bd, *_ = cont2discrete((a, b, c, np.zeros((1, 1))), lin["dt_s"], method="zoh")
    q, r = lqr_weights()
    p = solve_discrete_are(ad, bd, q, r)
    k = np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad)
    np.testing.assert_allclose(used["k"], k, rtol=1e-9)
    z = np.linalg.eigvals(ad - bd @ np.array(used["k"]))
    assert np.all(np.abs(z) < 1.0), z
    np.testing.assert_allclose(sorted(z, key=lambda v: (v.real, v.imag)), [complex(*p) for p in used["regulator_poles_z"]], rtol=1e-9)
    assert np.all(np.abs([complex(*p) for p in used["observer_poles_z"]]) < 1.0)
    s = np.log(z.astype(complex)) / lin["dt_s"]
    shown = ", ".join(f"{v.real:.1f}{v.imag:+.1f}j" for v in s)
    observer = ", ".join(f"{re:.1f}{im:+.1f}j" for re, im in used["observer_poles_rad_s"])
    print(f"design: K = {np.array(used['k']).round(2).tolist()}, |z| = {np.abs(z).round(4).tolist()}, regulator poles {shown} rad/s, "
          f"observer poles {observer} rad/s")
