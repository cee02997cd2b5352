"""Whether the live twin's design holds its plant: the linear analysis behind a command's reply
and the status line.

A simulator may run an unstable design (a user exploring LAMSTF's Table 2 at 10 rad/s, say), and
it must say so: a command that changes the design (gains, mode, settings, reset) answers with its
stability, and ``GET /api/twin`` carries the current one, so that the dashboard can show it. The
analysis (``twin.analysis.design_stability``) takes 1-70 ms with the GIL held for most of it, so
it runs in the request's thread, never under the runtime's lock, once per design: results are
cached by what they depend on (mode, its setpoints and gains, the params in effect). A status
read finds the design changed by setpoints alone (a script streaming them) and recomputes at
most once per ``refresh_s``, answering with the last result in between, marked with the tick it
was computed at.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict
from typing import Any

from twin import Rig
from twin.analysis import design_stability
from twin.commands import Settings

CACHED_DESIGNS = 16
"""Designs whose stability is kept (a user going back and forth between a few gains)."""


def design_key(settings: Settings) -> tuple[Any, ...]:
    """What a design's stability depends on: the mode, its setpoints and gains, the params in effect."""
    return settings.mode, settings.setpoint, settings.gain, settings.active_params


class DesignWatch:
    """The stability of one rig's designs, cached (see the module's docstring).

    Args:
        rig: the rig whose designs are analysed (a new rig gets a new watch).
        refresh_s: wall-clock seconds between two analyses that a status read may start.
    """

    def __init__(self, rig: Rig, refresh_s: float = 1.0) -> None:
        self.rig = rig
        self.refresh_s = refresh_s
        self._cache: OrderedDict[tuple[Any, ...], dict[str, Any]] = OrderedDict()
        self._last: dict[str, Any] | None = None
        self._last_at = -float("inf")
        self._lock = threading.Lock()  # the cache only: an analysis runs outside it

    def of(self, settings: Settings, tick: int) -> dict[str, Any]:
        """The stability of ``settings``' design, analysed now unless cached."""
        key = design_key(settings)
        with self._lock:
            found = self._cache.get(key)
        if found is None:
            found = {**design_stability(self.rig, settings), "tick": tick}
        with self._lock:
            self._cache[key] = found
            self._cache.move_to_end(key)
            while len(self._cache) > CACHED_DESIGNS:
                self._cache.popitem(last=False)
            self._last, self._last_at = found, time.monotonic()
        return found

    def current(self, settings: Settings, tick: int) -> dict[str, Any] | None:
        """For a status read: ``of(settings)`` if cached or if the last analysis is older than
        ``refresh_s``, else the last result (its ``tick`` says when); None before any."""
        with self._lock:
            found = self._cache.get(design_key(settings))
            if found is not None:
                return found
            if time.monotonic() - self._last_at < self.refresh_s:
                return self._last
        return self.of(settings, tick)
