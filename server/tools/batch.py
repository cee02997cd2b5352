"""The batch commands, ``simulate`` (one run to CSV) and ``sweep`` (many runs, one row of
metrics each): faster than real time, no service. Neither writes over an existing file
unless told (``--overwrite``), as ``log`` refuses an earlier recording."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from twin.errors import TwinError, ValidationError
from twin.rigs import DEFAULT_RIG, RIGS


def parse_assignments(items: Sequence[str]) -> dict[str, Any]:
    """``["gains.k1=125", "mode=indirect", "params.sensor_noise=false"]`` -> settings dict.

    Values are read as JSON where they parse (numbers, true/false), else kept as strings.
    """
    settings: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or not name:
            raise TwinError("--set", f"expected name=value, got {item!r}")
        try:
            settings[name.strip()] = json.loads(text)
        except json.JSONDecodeError:
            settings[name.strip()] = text
    return settings


class ProgressBar:
    """A one-line progress bar on stderr, shown only for runs that take a while."""

    def __init__(self, label: str, *, enabled: bool = True, after_s: float = 0.5) -> None:
        self.label = label
        self.enabled = enabled
        self.after_s = after_s
        self.started = time.perf_counter()
        self.shown = False

    def __call__(self, fraction: float) -> None:
        elapsed = time.perf_counter() - self.started
        if not self.enabled or (elapsed < self.after_s and not self.shown):
            return  # short runs finish before a bar would help
        width = 30
        filled = int(width * fraction)
        eta = elapsed * (1 - fraction) / fraction if fraction > 0 else math.inf
        sys.stderr.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] {fraction:6.1%} eta {eta:5.1f} s")
        sys.stderr.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown:
            sys.stderr.write("\n")


def refuse_existing(path: str, flag: str = "--out") -> None:
    """Refuse to write over ``path`` (a file a user may want: an earlier run, a long sweep) unless
    ``--overwrite`` was given; ``-`` (stdout) is never refused.

    Raises:
        ValidationError: ``path`` exists (names the flag).
    """
    if path != "-" and Path(path).exists():
        raise ValidationError(flag, f"{path} exists: give --overwrite to replace it, or another {flag}")


def _schedule_data(args: argparse.Namespace) -> dict[str, Any]:
    """The schedule of ``simulate``'s flags, as JSON data."""
    data: dict[str, Any] = {}
    if args.schedule:
        data = json.loads(Path(args.schedule).read_text())
    if args.rig:
        data["rig"] = args.rig
    data.setdefault("rig", DEFAULT_RIG)
    if args.duration is not None:
        data["duration_s"] = args.duration
    if args.seed is not None:
        data["seed"] = args.seed
    data["settings"] = {**(data.get("settings") or {}), **parse_assignments(args.set or [])}
    return data


def cmd_simulate(args: argparse.Namespace) -> int:
    from server.wire.records import csv_comment, write_csv
    from twin.rigs import make_rig
    from twin.schedule import Schedule, run_schedule

    data = _schedule_data(args)
    schedule = Schedule.from_dict(data)
    if not args.overwrite:
        refuse_existing(args.out)
        if args.events:
            refuse_existing(args.events, "--events")
    external = None
    if args.controller:
        from server.tools.lockstep import LockstepLink

        def waiting(key: str) -> None:
            if not args.quiet:
                print(f"simulate: waiting for a controller on {key} ...", file=sys.stderr, flush=True)

        external = LockstepLink(args.controller, args.twin_id, lost_after_s=args.controller_timeout, wait_s=args.controller_wait, on_wait=waiting)
    bar = ProgressBar(f"simulate {schedule.rig} {schedule.duration_s:g} s", enabled=not args.quiet)
    started = time.perf_counter()
    out = sys.stdout if args.out == "-" else open(args.out, "w", newline="")
    written = 0
    try:
        info = make_rig(schedule.rig).info
        units, comment = info.units, csv_comment(info.name, info.version, data)  # the run, for maglev-twin fit

        def write(block: Any) -> None:  # stream to the file: memory stays flat on long runs
            nonlocal written
            write_csv(out, block, units, header=written == 0, comment=comment)
            written += len(block)

        _, events, sim = run_schedule(schedule, progress=bar, sink=write, exchange_for=external.attach if external else None)
    finally:
        bar.close()
        if external is not None:
            external.close()
        if out is not sys.stdout:
            out.close()
    wall = time.perf_counter() - started
    if args.events:
        Path(args.events).write_text(json.dumps([e.as_dict() for e in events], indent=1))
    if not args.quiet:
        last = sim.latest_sample()
        summary = ", ".join(
            f"{name} {last[name]:.6g} {sim.info.units[name]}"
            for name in sim.info.channel_names
            if name.startswith(("position/", "current/")) and math.isfinite(last[name])
        )
        print(
            f"{schedule.rig}: {written} samples, {schedule.duration_s:g} s simulated and written in {wall:.2f} s "
            f"({(ratio := schedule.duration_s / wall):.{0 if ratio >= 10 else 2}f}x real time); final: {summary}; "  # a lock-step run is slower
            f"fault: {sim.fault or 'none'}; " + (f"alarms: {', '.join(sim.alarms)}; " if sim.alarms else "")
            + f"{len(events)} events; wrote {args.out}",
            file=sys.stderr,
        )
        if external is not None and sim.external is not None:
            stats, latency = sim.external.stats(), external.io.latency()
            print(f"external controller {external.io.controller or '?'}: {stats['accepted']} replies accepted, {stats['missed']} missed, "
                  f"refused {stats['refused'] or 'none'}; round trip p50 {latency['rtt_p50_s'] * 1e6:.0f} us, "
                  f"p99 {latency['rtt_p99_s'] * 1e6:.0f} us", file=sys.stderr)
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from server.tools import require_batch_extra
    from server.tools.sweeps import heat_map, run_sweep, write_csv
    from twin.sweep import SweepSpec, parse_axis

    data: dict[str, Any] = json.loads(Path(args.spec).read_text()) if args.spec else {}
    if args.schedule:
        data = {**json.loads(Path(args.schedule).read_text()), **data}
    if args.rig:
        data["rig"] = args.rig
    data.setdefault("rig", DEFAULT_RIG)
    if args.duration is not None:
        data["duration_s"] = args.duration
    data.setdefault("duration_s", 2.0)
    if args.seed is not None:
        data["seed"] = args.seed
    data["settings"] = {**(data.get("settings") or {}), **parse_assignments(args.set or [])}
    data["grid"] = {**(data.get("grid") or {}), **dict(parse_axis(text) for text in args.grid or [])}
    if args.analyze:
        data["analyze"] = True
    spec = SweepSpec.from_dict(data)
    if not args.overwrite:  # before the runs, not after them
        refuse_existing(args.out)
        if args.heatmap:
            refuse_existing(args.heatmap, "--heatmap")
    if args.heatmap and len(spec.axes) != 2:
        raise ValidationError("heatmap", f"a heat map needs a grid of two axes, this one has {len(spec.axes)}")
    if args.heatmap:
        require_batch_extra("matplotlib", "heatmap")  # before the runs, not after them
    bar = ProgressBar(f"sweep {spec.count} runs", enabled=not args.quiet)
    started = time.perf_counter()
    rows = run_sweep(spec, workers=args.workers, scheduler=args.scheduler, progress=bar)
    bar.close()
    wall = time.perf_counter() - started
    write_csv(rows, Path(args.out))
    if args.heatmap:
        heat_map(spec, rows, args.metric, Path(args.heatmap))
    if not args.quiet:
        settled = sum(1 for r in rows if r.get("settled") is True)
        refused = sum(1 for r in rows if "refused" in r)
        print(f"{len(rows)} runs in {wall:.1f} s ({len(rows) / wall:.1f} runs/s): {settled} settled, {refused} refused; wrote {args.out}")
    return 0


def add_simulate_parser(sub: Any) -> None:
    simulate = sub.add_parser("simulate", help="batch run, faster than real time, to CSV")
    simulate.add_argument("--rig", choices=sorted(RIGS), default=None, help=f"rig (default {DEFAULT_RIG})")
    simulate.add_argument("--duration", type=float, default=None, help="simulated seconds")
    simulate.add_argument("--schedule", help="JSON schedule file (twin/schedule.py documents the format)")
    simulate.add_argument("--set", action="append", metavar="NAME=VALUE", help="setting, e.g. gains.k1=125")
    simulate.add_argument("--seed", type=int, default=None, help="noise seed (default 0)")
    simulate.add_argument("--out", required=True, help="CSV file, or - for stdout")
    simulate.add_argument("--events", help="also write the applied events as JSON here")
    simulate.add_argument("--overwrite", action="store_true", help="replace --out (and --events) if they exist (default: refuse)")
    simulate.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    simulate.add_argument("--controller", metavar="EP", help="lock-step with an external controller reached at this zenoh endpoint "
                                                             "(mode external; server/tools/controller.py)")
    simulate.add_argument("--twin-id", default="sim", help="the twin id of the io keys with --controller: maglev/<twin-id>/io/... (default sim)")
    simulate.add_argument("--controller-timeout", type=float, default=2.0, metavar="S", help="no reply for S seconds: the controller is lost (default 2)")
    simulate.add_argument("--controller-wait", type=float, default=60.0, metavar="S", help="wait up to S seconds for the controller to subscribe (default 60)")
    simulate.set_defaults(func=cmd_simulate)


def add_sweep_parser(sub: Any) -> None:
    sweep = sub.add_parser("sweep", help="a grid (or list, or random samples) of batch runs, one row of metrics each, on every core or a Dask cluster")
    sweep.add_argument("--spec", help="JSON sweep spec (twin/sweep.py documents it); the flags below add to it")
    sweep.add_argument("--rig", choices=sorted(RIGS), default=None, help=f"rig (default {DEFAULT_RIG})")
    sweep.add_argument("--grid", action="append", metavar="NAME=LO:HI:N", help="a grid axis, e.g. gains.k1=20:150:131 (or NAME=V1,V2,...)")
    sweep.add_argument("--set", action="append", metavar="NAME=VALUE", help="a setting of every run")
    sweep.add_argument("--schedule", help="JSON schedule file: the base run's commands")
    sweep.add_argument("--duration", type=float, default=None, help="simulated seconds per run (default 2)")
    sweep.add_argument("--seed", type=int, default=None, help="noise seed of every run (default 0)")
    sweep.add_argument("--analyze", action="store_true", help="also the closed-loop poles and the operating point of each point")
    sweep.add_argument("--workers", type=int, default=None, help="local processes (default: every core)")
    sweep.add_argument("--scheduler", help="run on a Dask distributed cluster, e.g. tcp://HOST:8786")
    sweep.add_argument("--out", required=True, help="CSV file")
    sweep.add_argument("--heatmap", help="PNG of a metric over a 2-D grid")
    sweep.add_argument("--overwrite", action="store_true", help="replace --out (and --heatmap) if they exist (default: refuse)")
    sweep.add_argument("--metric", default="settled", help="the heat map's metric (a column of the CSV; default settled)")
    sweep.add_argument("--quiet", action="store_true", help="no progress bar or summary")
    sweep.set_defaults(func=cmd_sweep)
