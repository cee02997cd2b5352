"""Process and thread helpers shared by the long-running commands (serve, log, dashboard)."""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, NoReturn

_PR_SET_NAME = 15
_libc = None


def name_os_thread(name: str | None = None) -> None:
    """Set the calling thread's OS name (first 15 bytes) to ``name`` or its Python name
    (Python < 3.14 does not), so that top, py-spy and the benchmarks can tell threads apart."""
    global _libc
    try:
        if _libc is None:
            _libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        _libc.prctl(_PR_SET_NAME, (name or threading.current_thread().name).encode()[:15], 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: names are cosmetic
        pass


@contextmanager
def stop_on_signals(stop: threading.Event) -> Iterator[None]:
    """SIGINT/SIGTERM set ``stop``; a second Ctrl-C raises KeyboardInterrupt (files still close)."""

    def handler(signum: int, _frame: Any) -> None:
        if stop.is_set() and signum == signal.SIGINT:
            raise KeyboardInterrupt
        stop.set()

    previous = {sig: signal.signal(sig, handler) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def exit_now(code: int) -> NoReturn:
    """End the process at once, once everything it owns is closed.

    The interpreter's own teardown of the native runtimes (zenoh's tokio pools, numba's LLVM)
    can add 0.5-2 s to a Ctrl-C; skipping it keeps shutdown within a second.
    """
    # The one part of that teardown that must run: multiprocessing's finalizers (priority >= 0)
    # unlink the named semaphores of the process pools' queues; skipped, the resource tracker
    # warns of "leaked semaphore objects" after we are gone.
    from multiprocessing import util

    util._run_finalizers(0)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)
