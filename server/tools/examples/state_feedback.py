"""A state-feedback controller for balls (mode single), designed from ``maglev-twin analyze --json``:
a discrete LQR gain on the PM's position and velocity, the velocity from a steady-state Kalman
filter on the noisy laser reading, as an external controller of a twin in mode ``external``.

    python -m server.tools.examples.state_feedback --connect tcp/127.0.0.1:7447 --twin-id twin     # a live twin
    python -m server.tools.examples.state_feedback --listen tcp/127.0.0.1:7450 --twin-id sim &      # a batch run:
    maglev-twin simulate --set mode=external --set setpoint.z1=0.0172 --controller tcp/127.0.0.1:7450 \\
        --twin-id sim --duration 3 --out run.csv

Design (``design``), redone from the twin's ``io/spec`` each time the controller starts:

1. The plant. ``analyze --json --set mode=single`` with the spec's setpoint ``setpoint.z1`` and
   params gives, under ``linearization``, the continuous plant x' = A dx + B du, y = C dx about
   (x_op, u_op) over x = (z1, v1), u = the coil current, y = measured/z1, and the tick dt_s.
   analyze linearizes at the equilibrium of the rig's own PD (eq. (3)), which sits at the
   reference only when ``gains.i0`` is the current that holds the PM there; so analyze is rerun
   with i0 <- u_op - (A[1][0] / B[1][0]) (z_ref - z_op) (a Newton step on the equilibrium, from
   the report's own A and B) until z_op is the reference within 10 nm (two or three runs). Then
   u_op is the current that holds the PM at the setpoint, and a state feedback about x_op has no
   steady-state error of its own: no integrator is needed for the nominal plant.
2. Discretized by zero-order hold at the tick (``scipy.signal.cont2discrete``): the twin samples
   measured/z1 at the start of a tick and holds the reply over it, with no computational delay.
3. LQR (``scipy.linalg.solve_discrete_are``), Bryson's rule: Q = diag(1 / z_max^2, 1 / v_max^2),
   R = 1 / i_max^2 with z_max = 0.2 mm (an excursion worth a whole unit of cost: a tenth of the
   PM's travel budget around its setpoint), v_max = 20 mm/s and i_max = 50 mA (a sixth of the
   0.3 A operating current: stays well inside the amplifier's 0..1 A through a 0.2 mm step).
   At the default operating point this gives K = [-282 A/m, -4.7 A s/m] and closed-loop poles
   near -81 +- 41j rad/s (zeta 0.89): about 1.6 times faster than the built-in PD's
   -49 +- 11j, with only 2.3 times its position gain, so the 10 um sensor noise costs a few mA.
4. Observer: a steady-state Kalman filter (current-estimator form: the tick's reading corrects
   the estimate before the command is computed) with measurement noise
   ``params.sensor_noise_std_m`` (times ``params.sensor_noise``; a 0.1 um floor keeps it
   regular) and process noise an input-equivalent current disturbance of 20 mA per tick
   (Qn = Bd Bd' 0.02^2: the linearization's error over a step and unmodelled forces). Its
   poles (about -183 +- 179j rad/s at 10 um) are twice as fast as the regulator's, so the
   estimate leads the loop, and it filters the noise that a difference quotient would amplify.
5. The command u = u_op - K (x_hat - x_op), clipped to the actuator's range of the spec; the
   observer is propagated with the command actually sent. The estimate starts at rest on the
   first reading.

``--design-out FILE`` writes the design (the linearization it used, Q, R, K, L, the poles) as
JSON, the record of what ran (tests/test_state_feedback.py checks it against analyze).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.linalg import solve_discrete_are
from scipy.signal import cont2discrete

from server.tools.controller import Controller, command_line

Z_MAX_M, V_MAX_M_S, I_MAX_A = 0.2e-3, 20e-3, 0.05
"""Bryson's rule: the excursions that each cost one unit (see the module doc, 3)."""
PROCESS_NOISE_A = 0.02
"""The observer's process noise: an input-equivalent current disturbance per tick, A (4)."""
NOISE_FLOOR_M = 1e-7
"""The smallest measurement noise the observer assumes (a noise-free sensor keeps R > 0), m."""
OPERATING_POINT_TOLERANCE_M = 1e-8
MAX_ANALYSES = 6


def lqr_weights() -> tuple[np.ndarray, np.ndarray]:
    """(Q, R) of the design, Bryson's rule over (z1, v1) and the current."""
    return np.diag([1.0 / Z_MAX_M**2, 1.0 / V_MAX_M_S**2]), np.array([[1.0 / I_MAX_A**2]])


def analysis_settings(settings: Mapping[str, Any]) -> dict[str, Any]:
    """The assignments for ``analyze`` from an ``io/spec`` settings map: mode single (the plant
    the PM alone), the setpoint, the PD's gains and every param (the plant depends on them)."""
    chosen = {name: value for name, value in settings.items()
              if name.startswith(("setpoint.", "gains.", "params.")) and not isinstance(value, str)}
    return {**chosen, "mode": "single"}


def run_analyze(assignments: Mapping[str, Any], in_process: bool = False) -> dict[str, Any]:
    """The ``maglev-twin analyze --json`` report for balls under ``assignments``: by running the
    CLI (default) or in this process (the same function the CLI prints, through JSON)."""
    if in_process:
        from twin.analysis import analyze
        from twin.rigs import make_rig
        from twin.simulator import Simulator

        sim = Simulator(make_rig("balls"), settings=dict(assignments))
        return json.loads(json.dumps(analyze(sim.rig, sim.settings)))
    command = [sys.executable, "-m", "server", "analyze", "--json", "--rig", "balls"]
    for name, value in assignments.items():
        command += ["--set", f"{name}={json.dumps(value) if not isinstance(value, str) else value}"]
    done = subprocess.run(command, capture_output=True, text=True, timeout=120)
    if done.returncode != 0:
        raise RuntimeError(f"analyze failed: {done.stderr.strip() or done.stdout.strip()}")
    return json.loads(done.stdout)


def plant_at_setpoint(settings: Mapping[str, Any], in_process: bool = False) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The ``linearization`` of analyze at the setpoint ``setpoint.z1`` (step 1 of the module
    doc): analyze rerun with gains.i0 corrected until its operating point is the reference.

    Returns:
        The last report's ``linearization`` (with the ``gains.i0`` it was run with, as
        ``i0_a``) and every report read, in order.

    Raises:
        RuntimeError: analyze refused, or did not reach the setpoint in ``MAX_ANALYSES`` runs.
    """
    assignments = analysis_settings(settings)
    reference = float(assignments["setpoint.z1"])
    reports = []
    for _ in range(MAX_ANALYSES):
        report = run_analyze(assignments, in_process)
        reports.append(report)
        lin = report["linearization"]
        z_op, u_op = lin["x_op"][0], lin["u_op"][0]
        if abs(z_op - reference) <= OPERATING_POINT_TOLERANCE_M:
            return {**lin, "i0_a": float(assignments["gains.i0"])}, reports
        a21, b21 = lin["a"][1][0], lin["b"][1][0]
        assignments["gains.i0"] = u_op - a21 / b21 * (reference - z_op)
    raise RuntimeError(f"analyze's operating point did not reach the setpoint {reference} m in {MAX_ANALYSES} runs")


@dataclass(frozen=True)
class Design:
    """The discrete design (module doc): x[k+1] = Ad x[k] + Bd u[k], y = C x (deviations)."""

    ad: np.ndarray
    bd: np.ndarray
    c: np.ndarray
    k: np.ndarray
    l: np.ndarray  # noqa: E741 (the observer gain's usual name)
    x_op: np.ndarray
    u_op: np.ndarray
    q: np.ndarray
    r: np.ndarray
    qn: np.ndarray
    rn: np.ndarray
    dt_s: float

    @property
    def regulator_poles(self) -> np.ndarray:
        """Eigenvalues z of Ad - Bd K."""
        return np.linalg.eigvals(self.ad - self.bd @ self.k)

    @property
    def observer_poles(self) -> np.ndarray:
        """Eigenvalues z of the estimator's error dynamics, (I - L C) Ad."""
        return np.linalg.eigvals((np.eye(len(self.ad)) - self.l @ self.c) @ self.ad)

    def as_dict(self) -> dict[str, Any]:
        def pairs(z: np.ndarray) -> list[list[float]]:
            return [[float(v.real), float(v.imag)] for v in sorted(np.asarray(z, complex), key=lambda v: (v.real, v.imag))]

        s = np.log(self.regulator_poles.astype(complex)) / self.dt_s
        so = np.log(self.observer_poles.astype(complex)) / self.dt_s
        return {"q": self.q.tolist(), "r": self.r.tolist(), "qn": self.qn.tolist(), "rn": self.rn.tolist(),
                "k": self.k.tolist(), "l": self.l.tolist(), "ad": self.ad.tolist(), "bd": self.bd.tolist(),
                "regulator_poles_z": pairs(self.regulator_poles), "regulator_poles_rad_s": pairs(s),
                "observer_poles_z": pairs(self.observer_poles), "observer_poles_rad_s": pairs(so)}


def design(linearization: Mapping[str, Any], noise_std_m: float) -> Design:
    """LQR gain and steady-state Kalman gain for an ``analyze --json`` ``linearization``."""
    a, b, c = (np.array(linearization[key], dtype=float) for key in ("a", "b", "c"))
    dt = float(linearization["dt_s"])
    ad, bd, _, _, _ = cont2discrete((a, b, c, np.zeros((c.shape[0], b.shape[1]))), dt, method="zoh")
    q, r = lqr_weights()
    p = solve_discrete_are(ad, bd, q, r)
    k = np.linalg.solve(r + bd.T @ p @ bd, bd.T @ p @ ad)
    qn = bd @ bd.T * PROCESS_NOISE_A**2
    rn = np.eye(c.shape[0]) * max(noise_std_m, NOISE_FLOOR_M) ** 2
    pe = solve_discrete_are(ad.T, c.T, qn, rn)  # the predicted error covariance
    l_gain = pe @ c.T @ np.linalg.inv(c @ pe @ c.T + rn)  # current-estimator (filter) gain
    return Design(ad, bd, c, k, l_gain, np.array(linearization["x_op"], float), np.array(linearization["u_op"], float),
                  q, r, qn, rn, dt)


class BallsStateFeedback(Controller):
    name = "balls state feedback (LQR + Kalman)"

    def __init__(self, in_process: bool = False, design_out: str | None = None) -> None:
        self.in_process, self.design_out = in_process, design_out

    def on_spec(self, spec: dict[str, Any]) -> None:
        s = spec["settings"]
        self.linearization, _ = plant_at_setpoint(s, self.in_process)
        noise = float(s["params.sensor_noise_std_m"]) * float(s.get("params.sensor_noise", 1))
        self.design = d = design(self.linearization, noise)
        actuator = spec["actuators"][0]
        self.u_min, self.u_max = float(actuator["minimum"]), min(float(actuator["maximum"]), float(s["params.current_limit_a"]))
        self.x_pred: np.ndarray | None = None  # the predicted deviation x[k|k-1]
        if self.design_out:
            Path(self.design_out).write_text(json.dumps({"linearization": self.linearization, "noise_std_m": noise, **d.as_dict()}, indent=1))

    def control(self, t: float, sensors: np.ndarray) -> Sequence[float]:
        d = self.design
        y = sensors[:1] - d.c @ d.x_op
        if self.x_pred is None:  # start at rest on the first reading
            self.x_pred = np.array([y[0], 0.0]) if np.isfinite(y[0]) else np.zeros(2)
        x_hat = self.x_pred + (d.l @ (y - d.c @ self.x_pred) if np.all(np.isfinite(y)) else 0.0)
        u = float(np.clip(d.u_op[0] - (d.k @ x_hat)[0], self.u_min, self.u_max))
        self.x_pred = d.ad @ x_hat + d.bd[:, 0] * (u - d.u_op[0])
        return [u]


def main(argv: Sequence[str] | None = None) -> int:
    def add_arguments(parser: argparse.ArgumentParser) -> None:
        parser.add_argument("--in-process", action="store_true", help="call twin.analysis.analyze here instead of running maglev-twin analyze --json")
        parser.add_argument("--design-out", metavar="FILE", help="write the design (linearization, Q, R, K, L, poles) as JSON")

    return command_line(lambda args: BallsStateFeedback(args.in_process, args.design_out), __doc__.split("\n\n")[0], argv, add_arguments)


if __name__ == "__main__":
    raise SystemExit(main())
