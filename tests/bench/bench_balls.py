"""Batch speed of the balls rig: numba tick loop vs the same model under solve_ivp.

Prints simulated seconds per wall-clock second on one core for the twin's own integrator and
for ``scipy.integrate.solve_ivp`` integrating the same plant tick by tick (same sampled PD
controller, same velocity filter, no noise), at equal accuracy: the solve_ivp tolerance is the
loosest that is at least as accurate as the twin against a tight DOP853 reference. Also prints
the numba compile time of a first run with an empty cache.

Goal (issue 2): >= 1000x real time and >= 10x faster than solve_ivp.
"""

from __future__ import annotations

import time

import numpy as np
from numba_timing import compile_time_s
from scipy.integrate import solve_ivp

from twin import Simulator, make_rig
from twin.rigs.balls import K_IMAX, accelerations, controller_tick

QUIET = {"params.sensor_noise": False}


def levitated(mode: str) -> Simulator:
    """A twin resting at its operating point, then given a 0.05 mm setpoint step (so that no
    body touches a stop: contacts are events that neither integrator resolves exactly)."""
    sim = Simulator(make_rig("balls"), settings={**QUIET, "mode": mode})
    point = sim.rig.operating_point(sim.settings)
    sim._state = sim.rig.steady_state(point, sim.settings)
    axis = "z1" if mode == "single" else "z2"  # indirect commands the target (z1 is derived)
    sim.submit_settings({f"setpoint.{axis}": sim.settings.setpoint[axis] - 0.05e-3})
    sim.run(1)
    return sim


def twin_trace(mode: str, seconds: float) -> np.ndarray:
    block = levitated(mode).run_for(seconds)
    return block.data[:, [0, 1]]


def ivp_trace(mode: str, seconds: float, method: str, rtol: float) -> np.ndarray:
    """The same rig, integrated per controller tick by solve_ivp; the controller in Python."""
    sim = levitated(mode)
    rig = sim.rig
    k, c = rig.prepared(sim.settings)  # the twin's own constants and controller vector
    with_target = mode == "indirect"
    dt, i_max = sim.info.dt_s, c[K_IMAX]
    x = sim.state[:4]
    memory = sim.state[4:8].copy()  # zm1_prev, zm2_prev, v1_est, v2_est
    accel = accelerations.py_func  # the plain-Python body of the twin's force law
    law = controller_tick.py_func  # and of its controller: the same law, run in Python

    def rhs(_t, y, current):
        a1, a2 = accel(y[0], y[1], current, with_target, k, 0.0, 0.0)
        return [y[2], y[3], a1, a2]

    n = round(seconds / dt)
    out = np.empty((n, 2))
    for i in range(n):
        current = min(max(law(c, x[0], x[1], memory), 0.0), i_max)
        out[i] = x[:2]
        sol = solve_ivp(rhs, (0.0, dt), x, method=method, rtol=rtol, atol=rtol * 1e-3, args=(current,))
        x = sol.y[:, -1]
    return out


def measure() -> dict:
    """Prints what the benchmark measures and returns it: ``{"compile_s", "cached_s", "modes":
    {mode: {"twin_rtf", "twin_error_m", "ivp_rtol", "ivp_rtf", "ivp_error_m", "speedup"}}}``
    (the ``ivp_*`` and ``speedup`` are None when solve_ivp never reached the twin's accuracy)."""
    first, cached = compile_time_s('balls')
    print(f"numba first run (compile) {first:.2f} s; with the on-disk cache {cached:.2f} s")
    result: dict = {"compile_s": first, "cached_s": cached, "modes": {}}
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
        result["modes"][mode] = {
            "twin_rtf": twin_rate, "twin_error_m": float(twin_error),
            "ivp_rtol": chosen[0] if chosen else None, "ivp_rtf": chosen[2] if chosen else None,
            "ivp_error_m": float(chosen[1]) if chosen else None, "speedup": twin_rate / chosen[2] if chosen else None,
        }
    return result


def main() -> None:
    measure()


if __name__ == "__main__":
    main()
