"""Run a command on a busy machine: one CPU hog per core (a Python spinner at normal priority)
for as long as the command runs, stopped afterwards whatever happens. ``make test-busy`` runs the
suite this way: a test that passes only on a quiet machine fails here.

    python tests/busy.py [--hogs N] -- COMMAND...

Exits with the command's exit code.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

SPIN = "while True: pass"


def cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--hogs", type=int, default=cores(), help="CPU hogs to run (default: one per core)")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="the command, after --")
    args = parser.parse_args(argv)
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        parser.error("no command given")
    hogs = [subprocess.Popen([sys.executable, "-c", SPIN]) for _ in range(max(0, args.hogs))]
    started = time.monotonic()
    print(f"busy.py: {len(hogs)} CPU hogs running (pids {', '.join(str(h.pid) for h in hogs)})", file=sys.stderr, flush=True)
    try:
        return subprocess.call(command)
    except KeyboardInterrupt:
        return 130
    finally:
        for hog in hogs:
            hog.kill()
        for hog in hogs:
            hog.wait()
        print(f"busy.py: hogs stopped after {time.monotonic() - started:.0f} s", file=sys.stderr, flush=True)


if __name__ == "__main__":
    sys.exit(main())
