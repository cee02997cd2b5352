"""Batch speed and accuracy of the lamstf rig (digital): numba tick loop vs solve_ivp vs a linearized ZOH loop.

All three run the rig's digital closed loop (lead networks discretized by ZOH at 1 kHz, the output
0.43 ms after the sample, no sensor noise) from its levitated operating point, kicked by a 20 ms
pulse on all five disturbance inputs at once (``small``: the catalog's default sizes, ~90 um and
~2 mrad; ``large``: 5 times that, ~460 um and ~9 mrad, still inside every sensor's range and the
amplifiers' limit). Prints, for one core:

* the twin's kernel: simulated seconds per wall second (nonlinear plant, one RK4 step per delay
  segment, 0.43 ms and 0.57 ms), and its error against a tight reference: the same closed loop,
  each period integrated in its two segments by DOP853 at rtol 1e-12 (``plant_rhs``; controller
  and sensors in Python, the rig's own njit bodies run through ``.py_func``). The Python loop run
  with the kernel's own RK4 step must reproduce the twin (that checks it is the same loop), and
  with two RK4 steps per segment its error must fall ~16x (the kernel's error is RK4's);
* ``scipy.integrate.solve_ivp`` on that loop at equal accuracy: the loosest RK45 rtol (from 0.1)
  at least as accurate as the twin (in position and in angle) against the reference, its speed,
  and the ratio. solve_ivp restarts twice per period; while the element moves its own first step
  is ~1/100 of a segment and it grows at most 10x a step, so it takes 3 steps per segment at any
  loose rtol (1 at rest) and is far more accurate than the twin whatever the rtol: the loosest is
  the equal-accuracy point (the mean steps per segment are printed). Run with
  ``plant_rhs`` itself, with its compiled body called directly (no per-call array building), and
  with that plus first_step = the segment (one step per segment: solve_ivp's best case here);
  the ratio is against the fastest of those as accurate as the twin on both pulses;
* the exact ZOH step of the plant linearized at the operating point (``plant_jacobian``; Phi and
  Gamma of both segments by ``twin.blocks.zoh``, folded into one step per period) under the
  same controller, as a numba loop: its speed and its error for the small and the large pulse
  (linearization error, ~ amplitude squared);
* the numba compile time of a first run with an empty cache.

Goal: >= 300x real time and >= 10x faster than solve_ivp.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit
from numba_timing import compile_time_s
from scipy.integrate import solve_ivp

from twin import Simulator, make_rig
from twin.blocks import zoh
from twin.commands import command_from_dict
from twin.rigs.lamstf.kernel import (
    C_ALARM,
    C_FAULT,
    K_DELAY,
    K_DT,
    K_IMAX,
    R_A,
    R_B,
    R_SETPOINT,
    S_FAULT,
    S_HELD_I,
    S_HELD_S,
    S_LEAD,
    SENSOR_ARM_M,
    _contact_and_loss,
    _currents,
    _lead_output,
    _read,
    _rk4,
    pose_from_readings,
)
from twin.rigs.lamstf.model import coil_matrix, plant_constants, plant_derivative, plant_jacobian, plant_rhs

QUIET = {"params.sensor_noise": False, "mode": "digital"}
PULSE_S = 0.02
SCALES = {"small": 1.0, "large": 5.0}  # times the catalog's default disturbance sizes
CHECK_S = 1.0  # the pulse's response has long decayed by then (design poles at 75 rad/s, zeta 0.707)
UM, URAD = 1e6, 1e6


def levitated() -> Simulator:
    """A twin resting at its operating point (digital, no noise), nothing pending."""
    sim = Simulator(make_rig("lamstf"), settings=QUIET)
    point = sim.rig.operating_point(sim.settings)
    sim._state = sim.rig.steady_state(point, sim.settings)
    return sim


def pulse(sim: Simulator, scale: float) -> np.ndarray:
    """The disturbance vector (the kernel's order: torque y, z, force x, y, z) of the pulse."""
    return np.array([spec.default * scale for spec in sim.info.disturbances])


def twin_trace(scale: float, seconds: float) -> np.ndarray:
    """Pose (theta_y, theta_z, x, y, z) at each sample of the twin, the pulse from tick 0."""
    sim = levitated()
    values = dict(zip((d.name for d in sim.info.disturbances), pulse(sim, scale).tolist()))
    sim.submit(command_from_dict({"disturbance": {**values, "duration_s": PULSE_S}}))
    data = sim.run_for(seconds).data
    if np.any(data[:, C_FAULT]) or np.any(data[:, C_ALARM]):  # a lost sensor, a clamp, the support: not this bench
        raise RuntimeError(f"pulse {scale:g}x raised a fault or an alarm: {sim.faults or sim.alarms or 'during the run'}")
    return data[:, 0:5]


def loop_trace(scale: float, seconds: float, segment) -> np.ndarray:
    """The twin's digital tick in Python: its sensors and controller (the kernel's own njit bodies,
    run as Python through ``.py_func``), the plant advanced over the two segments of each period by
    ``segment(x, h, currents) -> x``: the previous currents until the delay, then the new ones."""
    sim = levitated()
    scalars, table = sim.rig.prepared(sim.settings)
    dt, delay, i_max = scalars[K_DT], scalars[K_DELAY], scalars[K_IMAX]
    to_currents, bias = sim.rig._to_currents, sim.rig._bias
    state = sim.state
    x = state[0:10].copy()
    lead = state[S_LEAD:S_LEAD + 5].copy()
    held_i = state[S_HELD_I:S_HELD_I + 5].copy()
    held_s = state[S_HELD_S:S_HELD_S + 5].copy()
    fault = state[S_FAULT]
    read, to_pose, lead_output, currents_of, contact = (
        _read.py_func, pose_from_readings.py_func, _lead_output.py_func, _currents.py_func, _contact_and_loss.py_func
    )
    kick, no_kick, no_noise = pulse(sim, scale), np.zeros(5), np.zeros(5)
    pulse_ticks = round(PULSE_S / dt)
    scratch, reading, pose, wrench = np.empty(5), np.empty(5), np.empty(5), np.empty(5)
    n = round(seconds / dt)
    out = np.empty((n, 5))
    for i in range(n):
        fault = read(x[0:5], no_noise, 0.0, held_s, fault, scratch, reading)
        to_pose(reading, pose)
        lead_output(table, lead, pose, wrench)
        lead[:] = table[R_A] * lead + table[R_B] * (pose - table[R_SETPOINT])
        currents = np.empty(5)
        currents_of(wrench, kick if i < pulse_ticks else no_kick, to_currents, bias, i_max, currents)
        out[i] = x[0:5]
        x = segment(x, delay, held_i)
        x = segment(x, dt - delay, currents)
        held_i = currents
        fault = contact(x, fault)
    return out


def rk4_segment(steps: int):
    """A delay segment in ``steps`` steps of the kernel's own (compiled) RK4."""
    p = make_rig("lamstf").params
    coils, constants, no_wrench = coil_matrix(), plant_constants(p), np.zeros(5)
    k1, k2, k3, k4, stage = (np.empty(10) for _ in range(5))

    def segment(x, h, currents):
        x = x.copy()
        for _ in range(steps):
            _rk4(x, h / steps, currents, coils, constants, no_wrench, k1, k2, k3, k4, stage)
        return x

    return segment


def ivp_segment(method: str, rtol: float, lean: bool = False, one_step: bool = False):
    """A delay segment by solve_ivp: the plant ``plant_rhs`` or (``lean``) its compiled body
    ``plant_derivative`` called directly, its arrays built once; atol = rtol * 1e-3 (m, rad).
    ``one_step``: first_step = the segment (solve_ivp's own first step is ~1/100 of it)."""
    p = make_rig("lamstf").params
    coils, constants, no_wrench = coil_matrix(), plant_constants(p), np.zeros(5)

    def rhs(_t, y, currents):
        return plant_rhs(p, y, currents)

    def lean_rhs(_t, y, currents):
        out = np.empty(10)
        plant_derivative(y, currents, coils, constants, no_wrench, out)
        return out

    def segment(x, h, currents):
        first = {"first_step": h} if one_step else {}
        sol = solve_ivp(lean_rhs if lean else rhs, (0.0, h), x, method=method, rtol=rtol, atol=rtol * 1e-3, args=(currents,), **first)
        segment.steps.append(len(sol.t) - 1)
        return sol.y[:, -1]

    segment.steps = []  # steps taken, per segment integrated
    return segment


@njit(cache=False, nogil=True)
def _advance_linear(state, n_ticks, scalars, table, to_currents, bias, phi, gamma_held, gamma_new, x_op, u_op,
                    kick, pulse_ticks, out):
    """The kernel's digital tick on the linearized plant: dx[k+1] = Phi dx + Gamma_held (i_held - u_op)
    + Gamma_new (i_new - u_op), exact ZOH over both segments. Rows: plant state (10), currents (5)."""
    i_max = scalars[K_IMAX]
    dx = state[0:10] - x_op
    x = state[0:10].copy()
    lead = state[S_LEAD:S_LEAD + 5].copy()
    held_i = state[S_HELD_I:S_HELD_I + 5].copy()
    held_s = state[S_HELD_S:S_HELD_S + 5].copy()
    fault = state[S_FAULT]
    scratch, reading, pose, wrench, currents = np.empty(5), np.empty(5), np.empty(5), np.empty(5), np.empty(5)
    no_noise, no_kick, nxt = np.zeros(5), np.zeros(5), np.empty(10)
    for i in range(n_ticks):
        fault = _read(x[0:5], no_noise, 0.0, held_s, fault, scratch, reading)
        pose_from_readings(reading, pose)
        _lead_output(table, lead, pose, wrench)
        for j in range(5):
            lead[j] = table[R_A, j] * lead[j] + table[R_B, j] * (pose[j] - table[R_SETPOINT, j])
        _currents(wrench, kick if i < pulse_ticks else no_kick, to_currents, bias, i_max, currents)
        out[i, 0:10] = x
        out[i, 10:15] = currents
        for r in range(10):
            acc = 0.0
            for c in range(10):
                acc += phi[r, c] * dx[c]
            for c in range(5):
                acc += gamma_held[r, c] * (held_i[c] - u_op[c]) + gamma_new[r, c] * (currents[c] - u_op[c])
            nxt[r] = acc
        dx[:] = nxt
        held_i[:] = currents
        for r in range(10):
            x[r] = x_op[r] + dx[r]
    state[0:10] = x


def linear_setup():
    """(run, ZOH matrices): ``run(scale, seconds)`` returns the linear loop's (n, 15) rows."""
    sim = levitated()
    rig = sim.rig
    point = rig.operating_point(sim.settings)
    scalars, table = rig.prepared(sim.settings)
    dt, delay = scalars[K_DT], scalars[K_DELAY]
    a, b = plant_jacobian(rig.params, point.state, point.inputs)
    phi1, gamma1 = zoh(a, b, delay)  # the previous output held over the delay
    phi2, gamma2 = zoh(a, b, dt - delay)  # then the new one
    phi, gamma_held, gamma_new = phi2 @ phi1, phi2 @ gamma1, gamma2
    start = sim.state

    def run(scale: float, seconds: float) -> np.ndarray:
        n = round(seconds / dt)
        out = np.empty((n, 15))
        _advance_linear(start.copy(), n, scalars, table, rig._to_currents, rig._bias, phi, gamma_held, gamma_new,
                        point.state, point.inputs, pulse(sim, scale), round(PULSE_S / dt), out)
        return out

    return run


def errors(trace: np.ndarray, reference: np.ndarray) -> tuple[float, float]:
    """Max |pose - reference| over the run: (translations x, y, z in m; angles in rad)."""
    diff = np.abs(trace[:, 0:5] - reference)
    return float(np.nanmax(diff[:, 2:5])), float(np.nanmax(diff[:, 0:2]))


def as_accurate(error: tuple[float, float], target: tuple[float, float]) -> bool:
    return error[0] <= target[0] and error[1] <= target[1]


def err_text(error: tuple[float, float] | None) -> str:
    return "-" if error is None else f"{error[0] * UM:.2e} um, {error[1] * URAD:.2e} urad"


def timed(fn, *args):
    start = time.perf_counter()
    value = fn(*args)
    return value, time.perf_counter() - start


def best_rate(fn, seconds: float, repeats: int = 3) -> float:
    """Simulated seconds per wall second, best of ``repeats`` (other work shares the machine)."""
    return max(seconds / timed(fn, seconds)[1] for _ in range(repeats))


def measure() -> dict:
    """Prints what the benchmark measures and returns it: ``{"compile_s", "cached_s", "twin_rtf",
    "linear_rtf", "python_loop_rtf", "ivp_rtol", "ivp": {variant: {"rtf", "as_accurate"}}, "ivp_rtf"
    (the fastest as accurate as the twin on both pulses), "speedup", "twin_error": {pulse: [m, rad]}}``."""
    first, cached = compile_time_s('lamstf')
    print(f"numba first run (compile) {first:.2f} s; with the on-disk cache {cached:.2f} s")

    seconds = 60.0
    twin_trace(1.0, 0.01)  # warm up
    twin_rate = best_rate(lambda s: twin_trace(SCALES["small"], s), seconds)
    linear = linear_setup()
    _, linear_compile = timed(linear, 1.0, 0.01)
    linear_rate = best_rate(lambda s: linear(SCALES["small"], s), seconds)
    print(f"twin kernel: {twin_rate:,.0f}x real time; linear ZOH loop: {linear_rate:,.0f}x "
          f"(its numba compile {linear_compile:.2f} s); {seconds:g} s runs, best of 3")

    results: dict[str, dict] = {}
    for name, scale in SCALES.items():
        reference, ref_wall = timed(loop_trace, scale, CHECK_S, ivp_segment("DOP853", 1e-12))
        twin = twin_trace(scale, CHECK_S)
        same = np.max(np.abs(loop_trace(scale, CHECK_S, rk4_segment(1)) - twin))
        halved = errors(loop_trace(scale, CHECK_S, rk4_segment(2)), reference)
        twin_error, linear_error = errors(twin, reference), errors(linear(scale, CHECK_S), reference)
        amplitude = np.max(np.abs(reference), axis=0)
        results[name] = {"reference": reference, "twin": twin_error, "linear": linear_error}
        print(f"[{name}] pulse {scale:g}x defaults for {PULSE_S * 1e3:g} ms: peak |x, y, z| "
              f"{amplitude[2:5].max() * UM:.0f} um, |theta| {amplitude[0:2].max() * URAD:.0f} urad; "
              f"reference DOP853 rtol 1e-12: {CHECK_S / ref_wall:.1f}x real time")
        print(f"[{name}] kernel accuracy (1 RK4 step per segment): {err_text(twin_error)}; with 2 steps per "
              f"segment {err_text(halved)} ({twin_error[0] / halved[0]:.1f}x, {twin_error[1] / halved[1]:.1f}x less); "
              f"the Python loop with the kernel's RK4 matches the twin to {same:.1e}")
        print(f"[{name}] linearized exact ZOH: {err_text(linear_error)} "
              f"({linear_error[0] / amplitude[2:5].max():.1e}, {linear_error[1] / amplitude[0:2].max():.1e} of the peak)")

    small, large = results["small"], results["large"]
    chosen = None
    for rtol in (1e-1, 1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11):
        error = errors(loop_trace(SCALES["small"], CHECK_S, ivp_segment("RK45", rtol)), small["reference"])
        if as_accurate(error, small["twin"]):
            chosen = rtol
            break
    ivp, steps = {}, {}
    if chosen is not None:
        variants = {
            "plant_rhs": ivp_segment("RK45", chosen),
            "compiled rhs": ivp_segment("RK45", chosen, lean=True),
            "compiled rhs, 1 step": ivp_segment("RK45", chosen, lean=True, one_step=True),
        }
        for label, segment in variants.items():
            small_error = errors(loop_trace(SCALES["small"], CHECK_S, segment), small["reference"])
            large_error = errors(loop_trace(SCALES["large"], CHECK_S, segment), large["reference"])
            rate = best_rate(lambda s, seg=segment: loop_trace(SCALES["small"], s, seg), CHECK_S)
            ivp[label] = (rate, small_error, large_error, as_accurate(small_error, small["twin"]) and as_accurate(large_error, large["twin"]))
            steps[label] = np.mean(segment.steps)
        loosest = " (the loosest tried)" if chosen == 1e-1 else ""
        print(f"solve_ivp at equal accuracy: RK45 rtol {chosen:g}{loosest}; mean steps per segment: "
              + ", ".join(f"{label} {n:.2f}" for label, n in steps.items()))
    python_loop = best_rate(lambda s: loop_trace(SCALES["small"], s, rk4_segment(1)), CHECK_S)
    print(f"the Python loop alone (controller in Python, the kernel's compiled RK4 as plant): {python_loop:,.1f}x real time")
    noise = next(p.default for p in make_rig("lamstf").info.params if p.name == "sensor_noise_std_m")
    print(f"for scale: sensor noise (when on) {noise * UM:.1f} um per sensor, ~{noise / np.sqrt(2) * UM:.1f} um in y, z, "
          f"~{noise * np.sqrt(2) / (2 * SENSOR_ARM_M) * URAD:.0f} urad in pitch, yaw")

    # the ratio: against the fastest solve_ivp at least as accurate as the twin on both pulses
    ivp_rate = max((v[0] for v in ivp.values() if v[3]), default=None)
    rows = [
        ("twin kernel (numba, RK4 1 step/segment)", twin_rate, small["twin"], large["twin"]),
        *((f"solve_ivp RK45 rtol {chosen:g} ({label})" + ("" if v[3] else " *"), *v[:3]) for label, v in ivp.items()),
        ("linearized exact ZOH (numba)", linear_rate, small["linear"], large["linear"]),
    ]
    print(f"{'method':50s} {'real time':>10s}  {'small pulse: max error':34s} {'large pulse: max error':34s} {'vs solve_ivp':>12s}")
    for label, rate, small_error, large_error in rows:
        ratio = f"{rate / ivp_rate:,.1f}x" if ivp_rate else "-"
        print(f"{label:50s} {rate:>9,.1f}x  {err_text(small_error):34s} {err_text(large_error):34s} {ratio:>12s}")
    if not ivp_rate:
        print("solve_ivp never reached the twin's accuracy")
    elif not all(v[3] for v in ivp.values()):
        print("* less accurate than the twin on a pulse: not counted in the ratio")
    print(f"goal >= 300x real time: {'met' if twin_rate >= 300 else 'NOT met'}; goal >= 10x solve_ivp "
          f"(its fastest as accurate): {'met' if ivp_rate and twin_rate / ivp_rate >= 10 else 'NOT met'}")
    return {
        "compile_s": first, "cached_s": cached, "twin_rtf": twin_rate, "linear_rtf": linear_rate, "python_loop_rtf": python_loop,
        "ivp_rtol": chosen, "ivp": {label: {"rtf": v[0], "as_accurate": v[3]} for label, v in ivp.items()},
        "ivp_rtf": ivp_rate, "speedup": twin_rate / ivp_rate if ivp_rate else None,
        "twin_error": {name: list(r["twin"]) for name, r in results.items()},
    }


def main() -> None:
    measure()


if __name__ == "__main__":
    main()
