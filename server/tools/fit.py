"""``maglev-twin fit``: the calibrated params that make the twin match a recording of its rig
(``twin.fit`` says how), estimated on every core, reported with their standard errors,
correlations and what the recording cannot tell apart, and written as JSON for ``serve --params``.

The recording is an MCAP of ``maglev-twin log`` that holds the twin's start (its seed and
settings, and every command after it, are events), or a CSV of ``simulate`` or of an
experiment's data (its ``# schedule`` line). Refused, naming why: another rig, another model
version, no start, a span in mode external, or gaps too large (``MAX_GAP_S``, ``MIN_COVERAGE``).
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from server.tools.recording import Recording, load
from server.tools.resimulate import command_of
from twin.commands import TWIN_COMMAND_KINDS
from twin.errors import ValidationError
from twin.external import EXTERNAL_MODE
from twin.fit import FitResult, Observation, advise, check_names, fit, io_channels, model_run, replicate
from twin.rigs import make_rig
from twin.schedule import Schedule

MAX_GAP_S = 1.0
"""The longest gap in the recorded samples that a fit takes, s. The commands travel beside the
samples (their events): what stopped the samples may have lost a command too, and the model would
then run another experiment than the rig did."""
MIN_COVERAGE = 0.9
"""The least fraction of the run's ticks the recording must hold."""
SETTLE_S = 0.5
"""Samples while the rig reported an alarm, and this long after, are left out of the comparison:
at a limit (a ball on its stand, a coil saturated) the plant's response is not smooth in the
params (a contact's release moves by whole steps as they change), and such steps hide the slopes
the fit follows. The closed loops settle within it (the balls' slowest pole: 25 ms)."""


def observation_of(recording: Recording, rig_name: str) -> tuple[Observation, list[str]]:
    """The recorded run as the model runs it again, and notes on what was left out.

    Raises:
        ValidationError: see the module (field ``--rig`` or ``recording``).
    """
    rig = make_rig(rig_name)
    if recording.rig != rig_name:
        raise ValidationError("--rig", f"{recording.path} is a recording of rig {recording.rig or 'unknown'}, not {rig_name}")
    if recording.version != rig.info.version:
        raise ValidationError("recording", f"{recording.path} was recorded with model {recording.version or 'unknown'} of rig {rig_name}; "
                                           f"this twin's is {rig.info.version}: its physics may differ")
    rate = rig.info.tick_rate_hz
    notes: list[str] = []
    if recording.schedule is not None:
        schedule = Schedule.from_dict(recording.schedule)
        segment = recording.segments[0]
    elif recording.path.suffix != ".mcap":
        raise ValidationError("recording", f"{recording.path} has no '# schedule' line: it does not say what run it is "
                                           "(simulate and an experiment's data write it; the logger's CSV has no commands: log to MCAP)")
    else:
        schedule, segment = _schedule_of_events(recording, rig_name, rate, notes)
    if any(getattr(c, "mode", None) == EXTERNAL_MODE for _, c in schedule.commands) or schedule.settings.get("mode") == EXTERNAL_MODE:
        raise ValidationError("recording", "the rig ran in mode external: its controller's answers are not in the recording, and the fit "
                                           "runs the twin's own controller (follow such a rig with serve --shadow)")
    ticks = np.rint(segment.t_s * rate).astype(np.int64)
    _check_gaps(ticks, rate, schedule.duration_s, recording.path)
    recorded = {c: bool(np.isfinite(segment.data[:, recording.channels.index(c)]).any()) for c in io_channels(rig) if c in recording.channels}
    channels = tuple(c for c, any_value in recorded.items() if any_value)  # a body absent in the mode (NaN throughout): nothing to compare
    if not channels:
        raise ValidationError("recording", f"{recording.path} holds none of the rig's sensor and current channels ({', '.join(io_channels(rig))})")
    columns = [recording.channels.index(c) for c in channels]
    measured = segment.data[:, columns].copy()
    if "alarm" in recording.channels:
        alarm = np.nan_to_num(segment.data[:, recording.channels.index("alarm")])  # not recorded: no alarm known
        at_limit = _with_settling(alarm != 0, ticks, round(SETTLE_S * rate))
        measured[at_limit] = np.nan
        if at_limit.any():
            notes.append(f"{at_limit.mean() * 100:.1f} % of the samples left out: the rig had an alarm raised then, or up to {SETTLE_S:g} s before")
    if not np.isfinite(measured).any():
        raise ValidationError("recording", f"{recording.path}: the rig had an alarm raised throughout (or {SETTLE_S:g} s before): nothing to compare")
    return Observation(schedule, channels, ticks, measured), notes


def _with_settling(flagged: np.ndarray, ticks: np.ndarray, settle_ticks: int) -> np.ndarray:
    """``flagged`` samples and those up to ``settle_ticks`` after each."""
    flagged_ticks = ticks[flagged]
    if not len(flagged_ticks):
        return flagged
    last = np.searchsorted(flagged_ticks, ticks, side="right") - 1  # the latest flagged tick at or before each sample
    return (last >= 0) & (ticks - flagged_ticks[np.maximum(last, 0)] <= settle_ticks)


def _schedule_of_events(recording: Recording, rig_name: str, rate: float, notes: list[str]) -> tuple[Schedule, Any]:
    """An MCAP's first run as a schedule: its start event's seed and settings, its commands."""
    start = next((e for e in recording.events if e.get("kind") == "start"), None)
    if start is None:
        raise ValidationError("recording", f"{recording.path} has no start event: the logger joined after the twin started, so the "
                                           "twin's settings and first commands are not in it (start maglev-twin log first)")
    segment = next((s for s in recording.segments if s.run == start["run"]), None)
    if segment is None:
        raise ValidationError("recording", f"{recording.path} holds no samples of the run its start event began")
    if len(recording.segments) > 1:
        notes.append(f"fitted the run the twin's start began ({start['run']}); {len(recording.segments) - 1} other segment(s) (rewinds, restarts) left out")
    events = [e for e in recording.events if e.get("run") == start["run"] and e.get("kind") in TWIN_COMMAND_KINDS
              and e.get("rig", rig_name) == rig_name]
    last_tick = int(np.rint(segment.t_s[-1] * rate))
    commands = tuple((int(e["tick"]) / rate, command_of(e)) for e in events if int(e["tick"]) <= last_tick)
    schedule = Schedule(rig_name, (last_tick + 1) / rate, int(start["data"]["seed"]), dict(start["data"].get("settings") or {}), commands)
    return schedule, segment


def _check_gaps(ticks: np.ndarray, rate: float, duration_s: float, path: Path) -> None:
    if len(ticks) < 2:
        raise ValidationError("recording", f"{path}: fewer than two samples")
    longest = max(int(ticks[0]), int(np.max(np.diff(ticks))) - 1)  # the run's first samples missing are a gap too
    coverage = len(np.unique(ticks)) / max(1, round(duration_s * rate))
    if longest / rate > MAX_GAP_S:
        raise ValidationError("recording", f"{path} has a gap of {longest / rate:.2f} s: "
                                           f"a command may be missing with it; at most {MAX_GAP_S:g} s is used")
    if coverage < MIN_COVERAGE:
        raise ValidationError("recording", f"{path} holds {100 * coverage:.0f} % of its run's samples; a fit needs {100 * MIN_COVERAGE:.0f} %")


_worker_observation: Observation | None = None


def _init_worker(observation: Observation) -> None:
    global _worker_observation
    _worker_observation = observation


def _run_in_worker(values: dict[str, float]) -> np.ndarray:
    assert _worker_observation is not None
    return model_run(_worker_observation, values)


def _context() -> Any:
    """Workers from a fork server that has imported the twin once, where the OS has one."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["twin.fit"])
    return context


def run_fit(observation: Observation, names: tuple[str, ...], workers: int) -> FitResult:
    """``twin.fit.fit`` and its ``replicate`` check, the model's runs on ``workers`` processes (1: here)."""
    if workers <= 1:
        result = fit(observation, names)
        replicate(observation, result)
        return result
    with ProcessPoolExecutor(workers, mp_context=_context(), initializer=_init_worker, initargs=(observation,)) as pool:
        def evaluate(points: list[dict[str, float]]) -> list[np.ndarray]:
            return list(pool.map(_run_in_worker, points))

        result = fit(observation, names, evaluate=evaluate)
        replicate(observation, result, evaluate=evaluate)
        return result


def report(result: FitResult, notes: list[str]) -> str:
    """The fit for people: estimates with standard errors, what is not identified, correlations,
    the residual RMS before and after per channel, and the advice."""
    lines = [f"fit of rig {result.rig} (model {result.version}): {result.samples} samples, {result.evaluations} runs of the model",
             f"rank {result.rank} of {len(result.names)}, condition {result.condition:.3g}; the residuals stay correlated over "
             f"{result.correlation_lags} samples: standard errors {result.error_inflation:.2g} times the white-noise formula's"]
    for name in result.names:
        short, start = name.removeprefix("params."), result.start[name]
        if name in result.estimates:
            value, se = result.estimates[name], result.standard_errors[name]
            error = result.uncertainty.get(name, se)
            relative = f" ({100 * error / abs(value):.2g} %)" if value else ""
            lines.append(f"  {short} = {value:.6g} +- {error:.2g}{relative}   (standard error {se:.2g}, replicates moved "
                         f"{result.replicate_shift.get(name, math.nan):.2g}; started at {start:.6g})")
        else:
            lines.append(f"  {short}: not identified: {result.unidentified[name]}")
    if len(result.identified) > 1:
        lines.append("correlation: " + "; ".join(
            f"{a.removeprefix('params.')}~{b.removeprefix('params.')} {result.correlation[i][j]:+.3f}"
            for i, a in enumerate(result.identified) for j, b in enumerate(result.identified) if j > i))
    lines.append("residual RMS (recorded minus model), before -> after:")
    for channel, rms in result.residual_rms.items():
        lines.append(f"  {channel}: {rms['before']:.4g} -> {rms['after']:.4g}")
    lines += [f"to separate them: {advice}" for advice in result.advice]
    lines += [f"warning: {result.unconverged}"] if result.unconverged else []
    lines += [f"note: {note}" for note in notes]
    return "\n".join(lines)


def cmd_fit(args: argparse.Namespace) -> int:
    from server.tools.batch import refuse_existing
    from server.tools.reproduce.jobs import cores

    if not args.overwrite:
        refuse_existing(args.out)
    names = check_names(args.rig, [n.strip() for n in args.params.split(",") if n.strip()])
    recording = load(Path(args.recording), args.twin)
    observation, notes = observation_of(recording, args.rig)
    started = time.perf_counter()
    result = run_fit(observation, names, args.workers or cores())
    if result.unidentified:
        result.advice = advise(args.rig, names, {**result.start, **result.estimates})
    wall = time.perf_counter() - started
    print(report(result, notes))
    print(f"fitted in {wall:.1f} s")
    out = {"rig": result.rig, "version": result.version, "recording": str(args.recording), "params": result.estimates,
           "fit": {**result.as_dict(), "wall_s": wall, "notes": notes}}
    Path(args.out).write_text(json.dumps(_jsonable(out), indent=1, allow_nan=False) + "\n")
    print(f"wrote {args.out} (serve --rig {result.rig} --params {args.out} starts the twin as built)", file=sys.stderr)
    return 0


def _jsonable(value: Any) -> Any:
    """``value`` with every non-finite float (an infinite condition number) as None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value
