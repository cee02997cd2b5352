"""Batch and live speed of the Angstrom Stage: numba tick kernel vs the same loop under solve_ivp,
and ``maglev-twin serve --rig angstrom`` at 1x and at the rig's max_speed.

Prints, for one core:

* the numba compile time of a first run with an empty cache (``numba_timing``; the rig is made
  from its class, so this works whether or not it is registered in ``twin.rigs.RIGS``);
* the twin's batch real-time factor (``Simulator.run_for``) with the full chain: 22.3 kHz probes
  with noise, 16-bit ADC, 100-tap FIR decimated by 30, 12-bit DAC; in ``position`` mode with a
  setpoint step and in ``velocity`` mode during a scan (best of 3 runs of 20 s);
* the same closed loop with the plant under ``scipy.integrate.solve_ivp``, at equal accuracy.
  The loop is the kernel's tick in Python: the rig's own compiled njit ``probe_filter_outputs``,
  ``desired_velocities``, ``linearizing_currents`` and ``fir_push`` (not ``.py_func``: the same machine code,
  and the controller is not what is being compared), the currents held over the tick, the six
  probes read at the 30 sensor instants t_k + j / 22.3 kHz (j = 0..29) from the exact geometry
  into the FIR history (newest first), the FIR read at the next tick. Accuracy is compared with
  the chain ideal (no noise, no ADC/DAC rounding; ``AngstromRig.advance(ideal=True)`` for the
  twin): a rounding code that flips between two integrations moves the platen by tens of pm,
  more than the integration errors compared here. Two cases from rest: ``step`` (position, x
  +5 um and theta_z +20 urad: V_d at the controller's 100 um/s limit, 0.06 s) and ``scan``
  (velocity, 40 um/s along x and 0.4 mrad/s about z, open loop, 0.04 s).
  - reference: Radau, rtol 1e-11, with the complex-step Jacobian (as ``complex_step_jacobian``,
    its d/dx columns), restarted at every sensor sample, on ``plant_rhs``'s numpy formula with
    its constant arrays built once (``plant_rhs`` rebuilds them per call, ~2 ms; checked equal to
    it below). It shares no code with the kernel's plant;
  - candidates: LSODA, Radau and BDF, each restarted at every sensor sample (30 calls per tick)
    and once per tick with t_eval at the 30 samples (dense output); the plant's derivative the
    kernel's compiled ``_geometry``/``_loads`` (one njit call, checked equal to ``plant_rhs``) and
    a compiled central-difference Jacobian: solve_ivp's best case. For each, the loosest rtol
    (1e-1 .. 1e-10, atol = rtol x the state's typical sizes) at least as accurate as the twin in
    translation and in angle on both cases, then its speed (best of 3 on the step);
  - the fastest of them once more with ``plant_rhs`` itself and ``complex_step_jacobian`` (a few
    ticks), for scale;
* the live service: ``serve --rig angstrom --no-dashboard`` (``tests/service.py``: free loopback
  ports, zenoh on a free tcp port) for 15 s at 1x, then at the rig's max_speed (lower speeds if
  it does not hold): real-time factor, lag, CPU per frame against the frame budget, overruns,
  slips, the process's CPU (psutil, or /proc/<pid>/stat). Skipped when the rig is not registered.

Goals: >= 100x real time, >= 10x faster than solve_ivp at equal accuracy.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np
from numba import njit
from numba_timing import compile_time_s
from scipy.integrate import solve_ivp

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))
from twin import Simulator  # noqa: E402
from twin.analysis import complex_step_jacobian  # noqa: E402
from twin.blocks import fir_push  # noqa: E402
from twin.rigs.angstrom import (  # noqa: E402
    DECIMATION,
    FIR_TAPS,
    K_H,
    K_WEIGHT_TRUE,
    PROBE_GAP,
    S_FIR,
    AngstromRig,
    desired_velocities,
    linearizing_currents,
    model,  # noqa: E402
    plant_rhs,
    probe_filter_outputs,
)
from twin.rigs.angstrom.kernel import _geometry, _loads  # noqa: E402

C_FORCE = model.FORCE_CONSTANT_N_M2_A2

RIG_TARGET = "twin.rigs.angstrom:AngstromRig"
QUIET = {"params.sensor_noise": False}
CASES = {
    "step": {"mode": "position", "setpoint.x": 5e-6, "setpoint.theta_z": 20e-6},
    "scan": {"mode": "velocity", "setpoint.v_x": 40e-6, "setpoint.w_z": 0.4e-3},
}
CHECK_S = {"step": 0.06, "scan": 0.04}
SCALE = np.array([1e-6] * 3 + [1e-5] * 3 + [1e-4] * 3 + [1e-3] * 3)
"""The state's typical sizes (1 um, 10 urad, 100 um/s, 1 mrad/s): atol = rtol x SCALE."""
RTOLS = tuple(10.0**-k for k in range(1, 11))
LIVE_1X_S, LIVE_FAST_S = 15.0, 10.0
NM = 1e9


# --------------------------------------------------------------------------------- the twin
def start(case: str) -> tuple[AngstromRig, object, np.ndarray]:
    """(rig, settings, state): at rest at the nominal pose, the case's setpoints in force."""
    rig = AngstromRig()
    sim = Simulator(rig, settings={**QUIET, **CASES[case]})
    return rig, sim.settings, rig.initial_state(sim.settings)


def ticks(rig: AngstromRig, seconds: float) -> int:
    return round(seconds * rig.info.tick_rate_hz)


def twin_trace(case: str, seconds: float) -> np.ndarray:
    """The kernel's pose at each tick's start, the chain ideal."""
    rig, settings, state = start(case)
    _, rows = rig.advance(state, settings, np.zeros(6), ticks(rig, seconds), np.random.default_rng(0), ideal=True)
    return rows[:, 0:6]


def twin_rate(mode: str, seconds: float = 20.0, repeats: int = 3) -> float:
    """Simulated s per wall s of ``Simulator.run_for`` with the full chain (noise, ADC, FIR, DAC)."""
    best = 0.0
    for _ in range(repeats):
        if mode == "position":
            sim = Simulator(AngstromRig(), settings={"mode": "position"})
            sim.run_for(0.1)
            sim.submit_settings({"setpoint.x": 5e-6, "setpoint.theta_z": 20e-6})
        else:  # the paper's Fig. 7 scan speed, from the nominal pose to x = -40 um
            sim = Simulator(AngstromRig(), settings={"mode": "velocity", "setpoint.v_x": -2e-6})
            sim.run_for(0.1)
        started = time.perf_counter()
        sim.run_for(seconds)
        best = max(best, seconds / (time.perf_counter() - started))
        assert not sim.faults, sim.faults
    return best


# ------------------------------------------------------------------------------- the plants
class NumpyPlant:
    """``plant_rhs``'s formula with its constant arrays built once; real or complex."""

    def __init__(self, null_gaps: np.ndarray, mass: np.ndarray) -> None:
        self.points, self.normals = model.points(), model.normals()
        self.constants, self.null, self.mass = model.damping_constants(), null_gaps, mass
        self.weight, self.c = model.net_weight_n(), model.FORCE_CONSTANT_N_M2_A2

    def rhs(self, x: np.ndarray, currents: np.ndarray) -> np.ndarray:
        pose, velocity = x[:6], x[6:]
        arm = self.points @ model.rotation(pose[3:]).T
        gaps = self.null - np.einsum("kj,kj->k", self.normals, pose[:3] + arm - self.points)
        w = np.hstack([self.normals, np.cross(arm, self.normals)])
        damping = (w * (self.constants / gaps**3)[:, None]).T @ w
        force = (self.c * (currents / gaps[:12]) ** 2) @ w[:12] - damping @ velocity
        force[2] = force[2] - self.weight
        return np.concatenate([velocity, force / self.mass])

    def jacobian(self, x: np.ndarray, currents: np.ndarray, h: float = 1e-30) -> np.ndarray:
        """d rhs / dx by complex step (``complex_step_jacobian``'s first part)."""
        xc, out = x.astype(complex), np.empty((12, 12))
        for k in range(12):
            xc[k] += 1j * h
            out[:, k] = self.rhs(xc, currents).imag / h
            xc[k] = x[k]
        return out

    def probes(self, poses: np.ndarray) -> np.ndarray:
        return np.array([model.gaps(p, self.null)[12:] - PROBE_GAP for p in poses])


@njit(cache=False, nogil=True)
def _derivative(x, currents, null_gaps, points, normals, constants, mass, weight, out):
    """plant_rhs from the kernel's compiled geometry and loads: V, (F - B V) / M."""
    rot, gaps, w, b, force = np.empty((3, 3)), np.empty(18), np.empty((18, 6)), np.empty((6, 6)), np.empty(6)
    pose = x[:6].copy()
    _geometry(pose, points, normals, null_gaps, rot, gaps, w)
    _loads(pose, currents, np.zeros(6), weight, C_FORCE, gaps, w, constants, b, force)
    for i in range(6):
        out[i] = x[6 + i]
        acc = force[i]
        for j in range(6):
            acc -= b[i, j] * x[6 + j]
        out[6 + i] = acc / mass[i]


@njit(cache=False, nogil=True)
def _fd_jacobian(x, currents, null_gaps, points, normals, constants, mass, weight, out):
    """Central differences of ``_derivative`` (1 nm / 1 nrad, 1 um/s / 1 urad/s)."""
    y, plus, minus = x.copy(), np.empty(12), np.empty(12)
    for k in range(12):
        d = 1e-9 if k < 6 else 1e-6
        y[k] = x[k] + d
        _derivative(y, currents, null_gaps, points, normals, constants, mass, weight, plus)
        y[k] = x[k] - d
        _derivative(y, currents, null_gaps, points, normals, constants, mass, weight, minus)
        y[k] = x[k]
        for i in range(12):
            out[i, k] = (plus[i] - minus[i]) / (2.0 * d)


@njit(cache=False, nogil=True)
def _probe_readings(poses, null_gaps, points, normals, out):
    rot, gaps, w = np.empty((3, 3)), np.empty(18), np.empty((18, 6))
    for j in range(poses.shape[0]):
        _geometry(poses[j].copy(), points, normals, null_gaps, rot, gaps, w)
        for c in range(6):
            out[j, c] = gaps[12 + c] - PROBE_GAP


class CompiledPlant:
    """The same plant from the kernel's compiled pieces (solve_ivp's fastest rhs here)."""

    def __init__(self, rig: AngstromRig, null_gaps: np.ndarray, weight: float) -> None:
        self.args = (null_gaps, rig._points, rig._normals, rig._constants, rig._mass, weight)

    def rhs(self, x: np.ndarray, currents: np.ndarray) -> np.ndarray:
        out = np.empty(12)
        _derivative(x, currents, *self.args, out)
        return out

    def jacobian(self, x: np.ndarray, currents: np.ndarray) -> np.ndarray:
        out = np.empty((12, 12))
        _fd_jacobian(x, currents, *self.args, out)
        return out

    def probes(self, poses: np.ndarray) -> np.ndarray:
        out = np.empty((len(poses), 6))
        _probe_readings(np.ascontiguousarray(poses), self.args[0], self.args[1], self.args[2], out)
        return out


class LiteralPlant(NumpyPlant):
    """``plant_rhs`` and ``complex_step_jacobian`` themselves, as the rig module defines them."""

    def rhs(self, x, currents):
        return plant_rhs(x, currents, self.null, self.mass)

    def jacobian(self, x, currents):
        return complex_step_jacobian(lambda xx, uu: plant_rhs(xx, uu, self.null, self.mass), x, currents)[0]


# ------------------------------------------------------------------------ the loop in Python
class Integrator:
    """One controller tick of the plant by solve_ivp, the currents held: ``per_tick`` one call
    with t_eval at the 30 sensor samples, else one call per sensor period (restarted at each)."""

    def __init__(self, method: str, rtol: float, per_tick: bool, kind: str = "compiled") -> None:
        self.method, self.rtol, self.per_tick, self.kind = method, rtol, per_tick, kind
        self.nfev = self.njev = self.ticks = 0

    @property
    def label(self) -> str:
        calls = "1 call/tick, t_eval" if self.per_tick else "30 calls/tick"
        plant = {"compiled": "", "numpy": ", numpy rhs, complex-step J", "literal": ", plant_rhs + complex_step_jacobian"}[self.kind]
        return f"solve_ivp {self.method} rtol {self.rtol:.0e} ({calls}{plant})"

    def bind(self, plant) -> None:
        self.plant = plant
        self.options = {"method": self.method, "rtol": self.rtol, "atol": self.rtol * SCALE,
                        "jac": lambda _t, y, u: plant.jacobian(y, u)}

    def tick(self, x: np.ndarray, currents: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        """(the probe readings at the 30 samples (30, 6), the state at the tick's end)."""
        rhs = lambda _t, y, u: self.plant.rhs(y, u)  # noqa: E731
        self.ticks += 1
        if self.per_tick:
            sol = solve_ivp(rhs, (0.0, DECIMATION * h), x, t_eval=h * np.arange(DECIMATION + 1), args=(currents,), **self.options)
            if not sol.success:
                raise RuntimeError(sol.message)
            self.nfev, self.njev = self.nfev + sol.nfev, self.njev + sol.njev
            return self.plant.probes(sol.y[:6, :DECIMATION].T), sol.y[:, -1]
        poses = np.empty((DECIMATION, 6))
        for j in range(DECIMATION):
            poses[j] = x[:6]
            sol = solve_ivp(rhs, (0.0, h), x, args=(currents,), **self.options)
            if not sol.success:
                raise RuntimeError(sol.message)
            self.nfev, self.njev = self.nfev + sol.nfev, self.njev + sol.njev
            x = sol.y[:, -1]
        return self.plant.probes(poses), x


def loop_trace(case: str, seconds: float, integrator: Integrator) -> np.ndarray:
    """The kernel's tick in Python (its compiled FIR and controller, the ideal DAC), the plant by
    ``integrator``; the pose at each tick's start, as the twin's rows."""
    rig, settings, state = start(case)
    scalars, table, null_gaps = rig.prepared(settings)
    plant = {"compiled": lambda: CompiledPlant(rig, null_gaps, scalars[K_WEIGHT_TRUE]),
             "numpy": lambda: NumpyPlant(null_gaps, rig._mass), "literal": lambda: LiteralPlant(null_gaps, rig._mass)}
    integrator.bind(plant[integrator.kind]())
    h = scalars[K_H]
    history = state[S_FIR:S_FIR + 6 * FIR_TAPS].reshape(6, FIR_TAPS)  # newest first per channel
    assert np.shares_memory(history, state)  # a view: the pushes land in the state
    filtered, vd, currents = np.empty(6), np.empty(6), np.empty(12)
    scratch = (np.empty((3, 3)), np.empty(18), np.empty((18, 6)), np.empty((6, 6)))
    x = state[0:12].copy()
    n = ticks(rig, seconds)
    out = np.empty((n, 6))
    for i in range(n):
        probe_filter_outputs(state, rig._taps, filtered)
        pose_hat = rig._pose_map @ -filtered
        desired_velocities(pose_hat, scalars, table, state, vd)
        linearizing_currents(pose_hat, vd, scalars, rig._points, rig._normals, rig._nominal, rig._constants,
                             rig._pair_map, rig._pair_elements, True, currents, *scratch)
        out[i] = x[:6]
        readings, x = integrator.tick(x, currents.copy(), h)
        for c in range(6):  # the samples, oldest first, into each probe's history
            fir_push(history[c], np.ascontiguousarray(readings[:, c]))
    return out


def errors(trace: np.ndarray, reference: np.ndarray) -> tuple[float, float]:
    """Max |pose - reference|: (translations, m; angles, rad)."""
    diff = np.abs(trace - reference[:len(trace)])
    return float(diff[:, 0:3].max()), float(diff[:, 3:6].max())


def as_accurate(error: tuple[float, float], target: tuple[float, float]) -> bool:
    return error[0] <= target[0] and error[1] <= target[1]


def err_text(error: tuple[float, float] | None) -> str:
    return "-" if error is None else f"{error[0] * NM:.2e} nm, {error[1] * NM:.2e} nrad"


def timed(fn, *args):
    started = time.perf_counter()
    value = fn(*args)
    return value, time.perf_counter() - started


def check_plants() -> None:
    """The numpy and the compiled derivative against plant_rhs itself (and the Jacobians)."""
    rig, settings, _ = start("step")
    scalars, _, null_gaps = rig.prepared(settings)
    numpy_plant, compiled = NumpyPlant(null_gaps, rig._mass), CompiledPlant(rig, null_gaps, scalars[K_WEIGHT_TRUE])
    rng = np.random.default_rng(1)
    worst = np.zeros(4)
    for _ in range(5):
        x = np.concatenate([rng.normal(0, 5e-6, 3), rng.normal(0, 5e-5, 3), rng.normal(0, 1e-4, 3), rng.normal(0, 1e-3, 3)])
        u = rng.uniform(0.0, 0.5, 12)
        exact = plant_rhs(x, u, null_gaps, rig._mass)
        jac = complex_step_jacobian(lambda xx, uu: plant_rhs(xx, uu, null_gaps, rig._mass), x, u)[0]
        scale, jscale = np.abs(exact).max(), np.abs(jac).max()
        worst = np.maximum(worst, [np.abs(numpy_plant.rhs(x, u) - exact).max() / scale, np.abs(compiled.rhs(x, u) - exact).max() / scale,
                                   np.abs(numpy_plant.jacobian(x, u) - jac).max() / jscale, np.abs(compiled.jacobian(x, u) - jac).max() / jscale])
    print(f"plants vs plant_rhs (relative, 5 random states): numpy formula {worst[0]:.1e}, compiled {worst[1]:.1e}; "
          f"Jacobians vs complex_step_jacobian: complex step {worst[2]:.1e}, compiled central differences {worst[3]:.1e}")
    assert worst[0] < 1e-14 and worst[1] < 1e-11 and worst[2] < 1e-14 and worst[3] < 1e-5


def solve_ivp_part(twin_rates: dict[str, float]) -> list[tuple]:
    check_plants()
    refs, twin_err = {}, {}
    for case, seconds in CHECK_S.items():
        reference = Integrator("Radau", 1e-11, False, "numpy")
        refs[case], wall = timed(loop_trace, case, seconds, reference)
        twin_err[case] = errors(twin_trace(case, seconds), refs[case])
        peak = np.abs(refs[case][-1] - refs[case][0])
        print(f"[{case}] reference {reference.label}: {seconds / wall:.4f}x real time, {reference.nfev / reference.ticks:.0f} rhs "
              f"evaluations per tick; moved {peak[0] * 1e6:.2f} um in x, {peak[5] * 1e6:.2f} urad in theta_z over {seconds:g} s; "
              f"twin (kernel, chain ideal) max error {err_text(twin_err[case])}")
    rows, chosen = [], []
    closest: dict[str, tuple[float, float]] = {}  # per method, the nearest any of its runs came to the reference
    for method in ("LSODA", "Radau", "BDF"):
        for per_tick in (True, False):
            found = None
            for rtol in RTOLS:
                integrator = Integrator(method, rtol, per_tick)
                try:
                    trace, wall = timed(loop_trace, "step", CHECK_S["step"], integrator)
                except RuntimeError:  # a loose tolerance that fails outright
                    continue
                step_err = errors(trace, refs["step"])
                if method not in closest or step_err[0] < closest[method][0]:
                    closest[method] = step_err
                if not as_accurate(step_err, twin_err["step"]):
                    continue
                scan_err = errors(loop_trace("scan", CHECK_S["scan"], Integrator(method, rtol, per_tick)), refs["scan"])
                if as_accurate(scan_err, twin_err["scan"]):
                    found = (integrator, CHECK_S["step"] / wall, step_err, scan_err)
                    break
            if found is None:
                print(f"solve_ivp {method} ({'per tick' if per_tick else 'per sample'}): never as accurate as the twin down to rtol {RTOLS[-1]:g}")
                continue
            integrator, rate, step_err, scan_err = found
            for _ in range(2):  # best of 3 (other work shares the machine)
                rate = max(rate, CHECK_S["step"] / timed(loop_trace, "step", CHECK_S["step"], Integrator(method, integrator.rtol, per_tick))[1])
            loosest = " (the loosest tried)" if integrator.rtol == RTOLS[0] else ""
            print(f"{integrator.label}: the loosest as accurate{loosest}; {rate:.4f}x real time; per tick {integrator.nfev / integrator.ticks:.0f} "
                  f"rhs and {integrator.njev / integrator.ticks:.1f} Jacobian evaluations; step {err_text(step_err)}, scan {err_text(scan_err)}")
            chosen.append((integrator, rate, step_err, scan_err))
    print("reference check, the nearest each method came to it on the step: "
          + ", ".join(f"{m} {err_text(e)}" for m, e in closest.items()) + f" (the twin: {err_text(twin_err['step'])})")
    rows.append(("twin kernel, position (full chain)", twin_rates["position"], twin_err["step"], None))
    rows.append(("twin kernel, velocity (full chain)", twin_rates["velocity"], None, twin_err["scan"]))
    for integrator, rate, step_err, scan_err in sorted(chosen, key=lambda c: -c[1]):
        rows.append((integrator.label, rate, step_err, scan_err))
    if chosen:
        best = max(chosen, key=lambda c: c[1])[0]
        literal = Integrator(best.method, best.rtol, best.per_tick, "literal")
        n_s = 6 / 743.3
        trace, wall = timed(loop_trace, "step", n_s, literal)
        same = np.abs(trace - loop_trace("step", n_s, Integrator(best.method, best.rtol, best.per_tick))).max()
        print(f"{literal.label} over {len(trace)} ticks: {n_s / wall:.5f}x real time ({literal.nfev / literal.ticks:.0f} plant_rhs and "
              f"{literal.njev / literal.ticks:.1f} Jacobian calls per tick); same trace as with the compiled rhs to {same * NM:.1e} nm")
        rows.append((literal.label, n_s / wall, None, None))
    return rows


# ------------------------------------------------------------------------------- live service
def process_cpu_s(pid: int) -> float:
    try:
        import psutil
    except ImportError:
        with open(f"/proc/{pid}/stat") as stat:
            fields = stat.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    times = psutil.Process(pid).cpu_times()
    return times.user + times.system


def live_window(svc, speed: float, seconds: float) -> dict:
    """Poll GET /api/twin every 0.5 s for ``seconds`` at ``speed``."""
    samples = []
    started = time.time()
    while True:
        status, now = svc.get("/twin"), time.time()
        samples.append((now, status["sim_time_s"], process_cpu_s(svc.process.pid), status))
        if now - started >= seconds:
            break
        time.sleep(0.5)
    wall = np.array([s[0] for s in samples]) - samples[0][0]
    sim = np.array([s[1] for s in samples]) - samples[0][1]
    behind = (speed * wall - sim) / speed  # wall s the twin is behind its schedule (0 at the start)
    first, last = samples[0][3], samples[-1][3]
    return {
        "speed": speed, "rtf": sim[-1] / wall[-1], "runtime_rtf": last["realtime_factor"],
        "lag_growth": float(np.polyfit(wall, behind, 1)[0]), "behind_s": float(behind[-1]),
        "lag_p50_s": last["lag_p50_s"], "lag_p99_s": last["lag_p99_s"], "frame_s": last["frame_s"],
        "cpu_per_frame_s": last["cpu_per_frame_s"], "frame_budget_s": last["frame_budget_s"],
        "cost_per_tick_s": last["cost_per_tick_s"],
        "overruns": last["overruns"] - first["overruns"], "frames": last["frames"] - first["frames"],
        "slips": last["slips"] - first["slips"], "cores": (samples[-1][2] - samples[0][2]) / wall[-1],
        "cpu_per_sim_s": (samples[-1][2] - samples[0][2]) / sim[-1],
    }


def holds(w: dict) -> bool:
    """RTF within 2 % of the speed, the lag not growing (< 1 ms per s), no slip."""
    return abs(w["rtf"] / w["speed"] - 1) < 0.02 and w["lag_growth"] < 1e-3 and w["slips"] == 0


def live_text(w: dict) -> str:
    return (f"RTF {w['rtf']:.3f} (runtime's own {w['runtime_rtf']:.3f}), behind schedule {w['behind_s'] * 1e3:+.1f} ms at the end "
            f"(growth {w['lag_growth'] * 1e3:+.2f} ms/s), runtime lag p50 {w['lag_p50_s'] * 1e3:.1f} ms p99 {w['lag_p99_s'] * 1e3:.1f} ms "
            f"(frame {w['frame_s'] * 1e3:.0f} ms), CPU per frame {w['cpu_per_frame_s'] * 1e3:.2f} ms of a {w['frame_budget_s'] * 1e3:.0f} ms "
            f"budget ({w['cpu_per_frame_s'] / w['frame_budget_s']:.0%}), cost per tick {w['cost_per_tick_s'] * 1e6:.1f} us, "
            f"overruns {w['overruns']} in {w['frames']} frames, slips {w['slips']}; process CPU {w['cores']:.2f} cores "
            f"({w['cpu_per_sim_s'] * 1e3:.1f} ms per simulated s)")


def live_part(out: dict | None = None) -> list[tuple]:
    """The live service's rows; ``out`` (if given) gets ``{"1x": window, "fast": [windows],
    "max_speed", "held_speed"}`` (``live_window``'s dicts)."""
    from twin.rigs import RIGS

    out = {} if out is None else out

    if "angstrom" not in RIGS:
        print("live service: SKIPPED (angstrom is not registered in twin.rigs.RIGS; serve --rig angstrom refuses it)")
        return []
    from tests.service import ServiceProcess

    spawned = time.perf_counter()
    rows = []
    with ServiceProcess("--rig", "angstrom", twin_id="bench-angstrom") as svc:
        deadline = time.time() + 60
        while not svc.get("/health")["ready"] and time.time() < deadline:
            time.sleep(0.1)
        print(f"serve --rig angstrom ready in {time.perf_counter() - spawned:.2f} s")
        max_speed = next(r["max_speed"] for r in svc.get("/rigs") if r["name"] == "angstrom")
        time.sleep(1.0)
        one = live_window(svc, 1.0, LIVE_1X_S)
        print(f"live 1x over {LIVE_1X_S:g} s: {live_text(one)}")
        rows.append(("live service 1x", one["rtf"], None, None))
        out.update({"1x": one, "fast": [], "max_speed": max_speed, "held_speed": None})
        held = None
        for speed in (max_speed, max_speed / 2, max_speed / 4):
            status, body = svc.request("PUT", "/twin/run", {"speed": speed})
            assert status == 200, body
            time.sleep(1.0)
            fast = live_window(svc, speed, LIVE_FAST_S)
            ok = holds(fast)
            print(f"live {speed:g}x{' (max_speed)' if speed == max_speed else ''} over {LIVE_FAST_S:g} s: "
                  f"{'HOLDS' if ok else 'does NOT hold'}: {live_text(fast)}")
            rows.append((f"live service {speed:g}x" + ("" if ok else " (does not hold)"), fast["rtf"], None, None))
            out["fast"].append({**fast, "holds": ok})
            if ok:
                held = fast
                out["held_speed"] = speed
                break
        if held is not None:  # CPU per frame ~ a + b * speed: where it would reach the frame budget
            b = (held["cpu_per_frame_s"] - one["cpu_per_frame_s"]) / (held["speed"] - 1.0)
            a = one["cpu_per_frame_s"] - b
            limit = (held["frame_budget_s"] - a) / b if b > 0 else float("inf")
            verdict = "holds" if held["speed"] == max_speed else f"does not hold; {held['speed']:g}x does"
            print(f"max_speed {max_speed:g}: {verdict}; "
                  f"CPU per frame ~ {a * 1e3:.2f} ms + {b * 1e3:.3f} ms x speed reaches the {held['frame_budget_s'] * 1e3:.0f} ms budget "
                  f"at ~{limit:.0f}x (one core to itself)")
        else:
            print(f"max_speed {max_speed:g}: does not hold, nor {max_speed / 4:g}x")
    return rows


def measure() -> dict:
    """Prints what the benchmark measures and returns it: ``{"compile_s", "cached_s", "twin_rtf":
    {"position", "velocity"}, "ivp": [{"label", "rtf"}] (each as accurate as the twin), "ivp_rtf"
    (the fastest of them), "speedup" (position over it), "live": live_part's windows}``."""
    first, cached = compile_time_s(RIG_TARGET)
    print(f"numba first run (compile) {first:.2f} s; with the on-disk cache {cached:.2f} s")
    twin_rate("position", 0.1, 1)  # warm up
    rates = {mode: twin_rate(mode) for mode in ("position", "velocity")}
    print(f"twin batch, full 22.3 kHz chain (noise, 16-bit ADC, FIR, 12-bit DAC), best of 3 x 20 s: position (step) "
          f"{rates['position']:,.0f}x real time, velocity (scan) {rates['velocity']:,.0f}x")
    transition_s = sampled_transition_s()
    rows = solve_ivp_part(rates)
    live: dict = {}
    rows += live_part(live)

    ivp = [r for r in rows if r[0].startswith("solve_ivp") and r[2] is not None]
    ivp_rate = max((r[1] for r in ivp), default=None)
    print(f"\n{'method':78s} {'real time':>11s}  {'step: max error':30s} {'scan: max error':30s} {'twin / it':>10s}")
    for label, rate, step_err, scan_err in rows:
        ratio = f"{rates['position'] / rate:,.0f}x" if label.startswith("solve_ivp") else "-"
        print(f"{label:78s} {rate:>10,.4g}x  {err_text(step_err):30s} {err_text(scan_err):30s} {ratio:>10s}")
    print("(errors: max over the run of |pose - reference|, translations in nm, angles in nrad, the chain ideal (the twin: its "
          "kernel with ideal=True); solve_ivp rows timed on the step; the ratio is the twin's position-mode rate over the row's)")
    ratio = rates["position"] / ivp_rate if ivp_rate else None
    print(f"goal >= 100x real time: {'met' if min(rates.values()) >= 100 else 'NOT met'} "
          f"(position {rates['position']:,.0f}x, velocity {rates['velocity']:,.0f}x); goal >= 10x solve_ivp at equal accuracy "
          f"(its fastest): {'met' if ratio and ratio >= 10 else 'NOT met'}" + (f" ({ratio:,.0f}x)" if ratio else ""))
    return {
        "compile_s": first, "cached_s": cached, "twin_rtf": rates, "ivp": [{"label": r[0], "rtf": r[1]} for r in ivp],
        "ivp_rtf": ivp_rate, "speedup": ratio, "live": live, "transition_s": transition_s,
    }


def sampled_transition_s() -> float:
    """Seconds to build the Angstrom-sized sampled closed loop (624 x 624: six unstable axes, the
    30x oversampled sensors through 100 FIR taps, a filtered PD per axis; the suite's
    ``test_oversampled_loop.angstrom_sized_loop``), best of 3. Goal < 0.25 s: the design check
    behind every gain change's reply builds it."""
    from tests.test_oversampled_loop import angstrom_sized_loop
    from twin.analysis import sampled_closed_loop

    a, b, controller = angstrom_sized_loop()
    best = min(timed(sampled_closed_loop, a, b, controller)[1] for _ in range(3))
    print(f"Angstrom-sized sampled closed loop (624 x 624) built in {best * 1e3:.0f} ms (goal < 250 ms: ratio {best / 0.25:.2f})")
    return best


def main() -> None:
    measure()


if __name__ == "__main__":
    main()
