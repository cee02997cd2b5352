"""Batch speed of the balls rig: numba tick loop vs the same model under solve_ivp.

Prints simulated seconds per wall-clock second on one core for the twin's own integrator and
for ``scipy.integrate.solve_ivp`` integrating the same plant tick by tick (same sampled PD
controller, same velocity filter, no noise), at equal accuracy: the solve_ivp tolerance is the
loosest that is at least as accurate as the twin against a tight DOP853 reference. Also prints
the numba compile time of a first run with an empty cache.

Goal (issue 2): >= 1000x real time and >= 10x faster than solve_ivp.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time

import numpy as np
from scipy.integrate import solve_ivp

from twin import Simulator, make_rig
from twin.rigs.balls import accelerations

QUIET = {"params.sensor_noise": False}


def levitated(mode: str) -> Simulator:
    """A twin resting at its operating point, then given a 0.05 mm PM setpoint step (so that no
    body touches a stop: contacts are events that neither integrator resolves exactly)."""
    sim = Simulator(make_rig("balls"), settings={**QUIET, "mode": mode})
    point = sim.rig.operating_point(sim.settings)
    sim._state = sim.rig.steady_state(point, sim.settings)
    sim.submit_settings({"setpoint.z1": sim.settings.setpoint["z1"] - 0.05e-3})
    sim.run(1)
    return sim


def twin_trace(mode: str, seconds: float) -> np.ndarray:
    block = levitated(mode).run_for(seconds)
    return block.data[:, [0, 1]]


def ivp_trace(mode: str, seconds: float, method: str, rtol: float) -> np.ndarray:
    """The same rig, integrated per controller tick by solve_ivp; the controller in Python."""
    sim = levitated(mode)
    rig = sim.rig
    k = rig._constants_for(sim.settings)
    c = rig._controller_vector(sim.settings)
    with_target = mode == "indirect"
    i0, k1, k2, k3, k4, sp1, sp2, alpha, _, i_max = c[1:]
    dt = sim.info.dt_s
    x = sim.state[:4]
    prev = sim.state[4:6]
    v_est = sim.state[6:8]
    accel = accelerations.py_func  # the plain-Python body of the twin's force law

    def rhs(_t, y, current):
        a1, a2 = accel(y[0], y[1], current, with_target, k, 0.0, 0.0)
        return [y[2], y[3], a1, a2]

    n = round(seconds / dt)
    out = np.empty((n, 2))
    for i in range(n):
        v_est += alpha * ((x[:2] - prev) / dt - v_est)
        prev = x[:2].copy()
        e1 = x[0] - sp1
        if with_target:
            z_star = k2 * ((x[1] - sp2) - e1) + k3 * (v_est[1] - v_est[0])
            current = i0 + k1 * (e1 - z_star) + k4 * v_est[0]
        else:
            current = i0 + k1 * e1 + k2 * v_est[0]
        current = min(max(current, 0.0), i_max)
        out[i] = x[:2]
        sol = solve_ivp(rhs, (0.0, dt), x, method=method, rtol=rtol, atol=rtol * 1e-3, args=(current,))
        x = sol.y[:, -1]
    return out


def compile_time_s() -> float:
    """Wall time of a first run in a fresh process with an empty numba cache."""
    code = "import time; t=time.perf_counter(); from twin import Simulator, make_rig; Simulator(make_rig('balls')).run(1); print(time.perf_counter()-t)"
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        first = float(subprocess.check_output([sys.executable, "-c", code], env=env))
        cached = float(subprocess.check_output([sys.executable, "-c", code], env=env))
    return first, cached


def main() -> None:
    first, cached = compile_time_s()
    print(f"numba first run (compile) {first:.2f} s; with the on-disk cache {cached:.2f} s")
    twin_trace("single", 0.01)  # warm up
    for mode in ("single", "indirect"):
        seconds = 60.0
        start = time.perf_counter()
        twin_trace(mode, seconds)
        twin_rate = seconds / (time.perf_counter() - start)

        check_s = 1.0
        reference = ivp_trace(mode, check_s, "DOP853", 1e-12)
        twin_error = np.nanmax(np.abs(twin_trace(mode, check_s) - reference))
        chosen = None
        for rtol in (1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10):
            start = time.perf_counter()
            trace = ivp_trace(mode, check_s, "RK45", rtol)
            wall = time.perf_counter() - start
            error = np.nanmax(np.abs(trace - reference))
            if error <= twin_error:
                chosen = (rtol, error, check_s / wall)
                break
        print(
            f"[{mode}] twin: {twin_rate:,.0f}x real time (max |z - reference| {twin_error:.2e} m); "
            + (
                f"solve_ivp RK45 rtol {chosen[0]:g}: {chosen[2]:,.1f}x real time (error {chosen[1]:.2e} m); "
                f"ratio twin/solve_ivp {twin_rate / chosen[2]:,.0f}x"
                if chosen
                else "solve_ivp never reached the twin's accuracy"
            )
        )
        print(f"[{mode}] goal >= 1000x real time: {'met' if twin_rate >= 1000 else 'NOT met'}; "
              f"goal >= 10x solve_ivp: {'met' if chosen and twin_rate / chosen[2] >= 10 else 'NOT met'}")


if __name__ == "__main__":
    main()
