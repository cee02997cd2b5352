"""The ``log`` command: its settings, its flags, and ``record(settings)``.

``RecorderSettings`` holds every option of ``maglev-twin log`` with its default, declared once:
``add_log_parser`` takes the flags' defaults from it and the CLI builds it from the parsed
arguments (``RecorderSettings.from_args``, after the environment is applied). ``record`` opens
the zenoh session and subscribes first, then reads a recording to resume (what arrives
meanwhile is queued), then writes until Ctrl-C, SIGTERM or ``duration`` (counted from when the
subscription is up); it closes the session, writes what is queued, closes the files (an MCAP
with its summary) and prints a summary. Exit code 0.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from dataclasses import MISSING, dataclass, fields
from pathlib import Path
from typing import Any, NoReturn

from server.tools.logger.csv_sink import CsvSink
from server.tools.logger.inbox import Inbox
from server.tools.logger.layout import recording_files
from server.tools.logger.mcap_sink import McapSink
from server.tools.logger.recorder import Logger, say_stderr
from server.tools.logger.resume import scan_csv, scan_mcap
from server.wire.keys import EVERYTHING
from server.wire.threads import exit_now, stop_on_signals

FORMATS = ("csv", "mcap")
MODES = ("client", "peer")


@dataclass(frozen=True)
class RecorderSettings:
    """Every option of ``maglev-twin log`` (the flag of the same name, ``-`` as ``_``).

    Raises:
        ValueError: ``resume`` with ``overwrite``, an unknown ``format`` or ``mode``, or a
            ``duration`` that is not a positive finite number of seconds.
    """

    out: Path  # the recording: .mcap -> MCAP, else CSV
    key: str = EVERYTHING  # the zenoh key expression recorded
    format: str | None = None  # "csv" or "mcap"; None: from the extension of out
    connect: tuple[str, ...] = ()  # zenoh endpoints to join (client mode)
    listen: str | None = None  # an endpoint to listen on (peer mode)
    mode: str | None = None  # "client" or "peer"; None: client with connect, else the config's, else peer
    resume: bool = False  # continue the recording at out (none there: start one)
    overwrite: bool = False  # delete the recording at out and start again
    duration: float | None = None  # stop after this many seconds; None: at Ctrl-C or SIGTERM
    zenoh_config: str | None = None  # a full zenoh JSON5 config file (auth, TLS)

    def __post_init__(self) -> None:
        object.__setattr__(self, "out", Path(self.out))
        object.__setattr__(self, "connect", tuple(self.connect))
        if self.resume and self.overwrite:
            raise ValueError("resume and overwrite exclude each other")
        if self.format not in (None, *FORMATS):
            raise ValueError(f"format must be one of {', '.join(FORMATS)}, got {self.format!r}")
        if self.mode not in (None, *MODES):
            raise ValueError(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        if self.duration is not None and not 0 < self.duration < math.inf:
            raise ValueError(f"duration must be a positive number of seconds, got {self.duration!r}")

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> RecorderSettings:
        """The settings of the ``log`` parser's arguments (a flag not given: its default here)."""
        given = {f.name: getattr(args, f.name) for f in fields(cls) if getattr(args, f.name, None) is not None}
        return cls(**given)

    @property
    def file_format(self) -> str:
        """``format``, or the one the extension of ``out`` names."""
        return self.format or ("mcap" if self.out.suffix.lower() == ".mcap" else "csv")


def _default(name: str) -> Any:
    default = next(f.default for f in fields(RecorderSettings) if f.name == name)
    return None if default is MISSING else default


def add_log_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``log`` on the CLI's subparsers (its ``func`` is the caller's to set)."""
    log = subparsers.add_parser("log", help="record the twins' zenoh telemetry to CSV or MCAP, reporting gaps")
    log.add_argument("--connect", action="append", metavar="EP", help="zenoh endpoint to join, e.g. tcp/127.0.0.1:7447 (repeatable)")
    log.add_argument("--listen", metavar="EP", help="endpoint to listen on (peer mode)")
    log.add_argument("--mode", choices=MODES, help="zenoh mode (default: client with --connect, else peer)")
    log.add_argument("--key", default=_default("key"), help=f"key expression to record (default {_default('key')})")
    log.add_argument("--out", required=True, metavar="FILE", help="output file (.mcap -> MCAP, else CSV)")
    log.add_argument("--format", choices=FORMATS, help="default from the extension of --out")
    existing = log.add_mutually_exclusive_group()
    existing.add_argument("--resume", action="store_true",
                          help="continue the recording at --out (CSV: append; MCAP: the next run.<k>.mcap); "
                               "what was missed meanwhile is a gap. Without a recording there: start one")
    existing.add_argument("--overwrite", action="store_true", help="delete the recording at --out and start again")
    log.add_argument("--duration", type=_positive, metavar="S", help="stop after S seconds (default: until Ctrl-C)")
    log.add_argument("--zenoh-config", metavar="FILE", help="full zenoh JSON5 config (auth, TLS)")
    return log


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text!r}")
    return value


def run_log(settings: RecorderSettings) -> NoReturn:
    """The ``log`` command: ``record``, then end the process at once.

    Everything the logger owns is closed and the summary printed by then; the interpreter's
    own teardown of the native runtimes (zenoh's tokio pools, numba's LLVM) would add another
    0.5-2 s to Ctrl-C, as in ``serve``. Call ``record`` to log in-process.
    """
    exit_now(record(settings))


def record(settings: RecorderSettings) -> int:
    """Log until Ctrl-C, SIGTERM or ``settings.duration``; return the exit code.

    Raises:
        OSError: ``out`` has no directory, or holds a recording and neither ``resume`` nor
            ``overwrite`` is set, or that recording cannot be resumed (``ResumeError``).
    """
    import zenoh

    from server.wire.session import open_session

    out, fmt = settings.out, settings.file_format
    if not out.parent.is_dir():
        raise OSError(f"--out: no directory {str(out.parent)!r}")
    existing = recording_files(out, fmt)
    if existing and not (settings.resume or settings.overwrite):
        raise OSError(f"--out: {out} exists (an earlier recording): give --resume to continue it or --overwrite to replace it")
    try:
        mode, config = _mode_and_config(settings)
    except zenoh.ZError as error:
        print(f"maglev-twin: error: zenoh config: {error}", file=sys.stderr)
        return 2
    stop = threading.Event()
    inbox = Inbox()
    session, logger = None, None
    try:
        with stop_on_signals(stop):
            try:
                waiting = ", ".join(settings.connect) or "a router"
                session = open_session(config, stop, lambda _error: say_stderr(f"waiting for {waiting} ..."))
            except zenoh.ZError as error:
                print(f"maglev-twin: error: zenoh: {error}", file=sys.stderr)
                return 2
            # Declared before the recording to resume is read: what arrives meanwhile waits in the inbox.
            subscribers = [] if session is None else inbox.subscribe(session, settings.key)
            if session is not None:
                say_stderr(f"{mode} {_where(settings)}: recording {settings.key} to {out} ({fmt}); Ctrl-C stops")
            logger = open_recording(settings, existing)
            if session is not None:
                _pump(logger, inbox, stop, settings.duration)
            del subscribers
    except KeyboardInterrupt:  # a second Ctrl-C: stop at once, still closing everything below
        pass
    finally:
        if session is not None:
            session.close()  # no more callbacks after this; must happen, or exit hangs
        if logger is not None:
            _finish(logger, inbox, settings.key)
    return 0


def _mode_and_config(settings: RecorderSettings) -> tuple[str, Any]:
    from server.wire.session import config_mode, zenoh_config

    connect = list(settings.connect)
    listen = [settings.listen] if settings.listen else []
    # client with --connect; else the config file's mode, else peer
    config = zenoh_config(mode=settings.mode or ("client" if connect else None), listen=listen, connect=connect,
                          config_file=settings.zenoh_config)
    return config_mode(config), config


def _where(settings: RecorderSettings) -> str:
    """Where the session is, for the first notice."""
    where = ", ".join(settings.connect or ([settings.listen] if settings.listen else []))
    if not where:
        where = f"as in {settings.zenoh_config}" if settings.zenoh_config else "connected nowhere (give --connect EP or --listen EP)"
    return where


def open_recording(settings: RecorderSettings, existing: list[Path]) -> Logger:
    """The sink and logger for ``out``: a new recording, or (``resume``) the one there, read
    first; ``overwrite`` deletes the ``existing`` files first."""
    out, fmt = settings.out, settings.file_format
    if existing and settings.overwrite:
        for path in existing:
            path.unlink(missing_ok=True)
        say_stderr(f"--overwrite: removed {', '.join(path.name for path in existing)}")
    if not (existing and settings.resume):
        if settings.resume:
            say_stderr(f"--resume: no recording at {out} yet, starting one")
        return Logger(McapSink(out) if fmt == "mcap" else CsvSink(out))
    started = time.monotonic()
    earlier = scan_mcap(existing) if fmt == "mcap" else scan_csv(out)
    for note in earlier.notes:
        say_stderr(f"--resume: {note}")
    if fmt == "mcap":
        part = out.with_name(f"{out.stem}.{len(existing)}{out.suffix}")
        sink: CsvSink | McapSink = McapSink(part)
        where = f"; new samples go to {part.name}"
    else:
        sink, where = CsvSink(out, earlier), ""
    say_stderr(f"--resume: read {', '.join(path.name for path in earlier.files) or out.name} in {time.monotonic() - started:.2f} s: "
               f"{earlier.describe()}{where}")
    return Logger(sink, earlier=earlier)


def _pump(logger: Logger, inbox: Inbox, stop: threading.Event, duration: float | None) -> None:
    """Write what arrives until ``stop`` or ``duration``, flushing as the sink wants."""
    deadline = time.monotonic() + duration if duration is not None else None
    logger.started = time.monotonic()
    while not stop.is_set():
        if deadline is not None and time.monotonic() >= deadline:
            break
        inbox.pump(logger, timeout=0.1 if deadline is None else max(0.0, min(0.1, deadline - time.monotonic())))
        logger.maybe_flush()


def _finish(logger: Logger, inbox: Inbox, key: str) -> None:
    """Write what is still queued, close the files (an MCAP with its metadata), print the summary."""
    inbox.drain(logger)
    try:
        if isinstance(logger.sink, McapSink):
            logger.sink.add_metadata("maglev-twin log", _metadata(logger, key))
    finally:
        logger.sink.close()
    print(logger.summary(), file=sys.stderr, flush=True)


def _metadata(logger: Logger, key: str) -> dict[str, str]:
    tracker = logger.tracker
    return {
        "key": key,
        "twins": json.dumps(tracker.twins()),
        "samples": json.dumps({twin: logger.counts_of(twin).samples for twin in tracker.twins()}),
        "gaps": json.dumps([[g.twin, g.run, g.first, g.last] for g in tracker.gaps]),
        "resumes": json.dumps([path.name for path in logger.earlier.files] if logger.earlier else []),
    }
