"""The runtime's lock: re-entrant, and one its holder can let go of entirely while it waits."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager


class YieldableLock:
    """A re-entrant lock whose holder can release every level it holds for a while and take
    them back (``released``): mode external waits for a controller's reply this way, so that
    reads and commands go on meanwhile. ``threading.RLock`` does this only through private
    methods."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._owner: int | None = None
        self._depth = 0

    def acquire(self) -> None:
        me = threading.get_ident()
        if self._owner == me:
            self._depth += 1
            return
        self._lock.acquire()
        self._owner, self._depth = me, 1

    def release(self) -> None:
        if self._owner != threading.get_ident():
            raise RuntimeError("cannot release a lock this thread does not hold")
        self._depth -= 1
        if self._depth == 0:
            self._owner = None
            self._lock.release()

    def __enter__(self) -> YieldableLock:
        self.acquire()
        return self

    def __exit__(self, *_: object) -> None:
        self.release()

    @contextmanager
    def released(self) -> Iterator[None]:
        """Let go of every level this thread holds; take them all back afterwards."""
        if self._owner != threading.get_ident():
            raise RuntimeError("cannot release a lock this thread does not hold")
        depth, self._owner, self._depth = self._depth, None, 0
        self._lock.release()
        try:
            yield
        finally:
            self._lock.acquire()
            self._owner, self._depth = threading.get_ident(), depth
