"""The events a link keeps for its dashboard: the twin's ``events`` messages, numbered."""

from __future__ import annotations

import collections
import threading
from typing import Any

EVENTS_KEPT = 500
"""Events a link remembers for the dashboard's list (the newest)."""


class EventLog:
    """The newest events, numbered from 0 in the order they arrived (thread-safe)."""

    def __init__(self, kept: int = EVENTS_KEPT) -> None:
        self._events: collections.deque[dict[str, Any]] = collections.deque(maxlen=kept)
        self._count = 0
        self._lock = threading.Lock()

    def append(self, event: dict[str, Any]) -> None:
        with self._lock:
            self._events.append(event)
            self._count += 1

    def since(self, count: int) -> tuple[int, list[dict[str, Any]]]:
        """(events ever received, those after the first ``count`` of them that are still kept)."""
        with self._lock:
            new = min(self._count - count, len(self._events))
            return self._count, list(self._events)[len(self._events) - new:] if new > 0 else []
