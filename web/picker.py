"""The dashboard's Twin picker: the twins seen on the zenoh network, and which one is shown.

Discovery (``server.wire.discovery.discover``: liveliness tokens and announcements) runs every
``REFRESH_S`` in a thread of its own, ``Discovery``: a zenoh ``get`` waits up to its timeout
for a twin that does not answer, which must never hold up the scene or the plots. The
dashboard's thread reads the newest answer and brings the dropdown in line with it
(``TwinPicker.sync``, inside ``server.atomic()``); a pick made in a browser is only recorded
(``take_pick``) and carried out by the dashboard's thread, which retargets its link
(``web.link.RemoteLink.target``) and rebuilds scene, plots and controls as on a rig switch.

A twin is listed while it is seen; one that has left disappears from the list, except the twin
shown, which stays as ``<id> — not seen`` (its last data still on screen) so that the
dropdown names what the panel shows.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

log = logging.getLogger(__name__)

REFRESH_S = 2.0
"""How often the network is asked which twins it has."""
TIMEOUT_S = 1.0
"""How long one discovery waits for the twins' answers."""
NONE_FOUND = "no twin found"
DASH = "\u2014"


def twin_label(entry: dict[str, Any]) -> str:
    """``b — balls (lab-pc-3)``: a twin as the dropdown lists it."""
    if not entry.get("answered"):
        return f"{entry['twin_id']} {DASH} not answering"
    token = " [token]" if entry.get("token_required") else ""
    twice = " [id used twice]" if entry.get("duplicate") else ""
    return f"{entry['twin_id']} {DASH} {entry.get('rig')} ({entry.get('hostname') or '?'}){token}{twice}"


class Discovery:
    """``discover(session)`` every ``refresh_s`` in a daemon thread; ``latest()`` is the newest answer.

    Args:
        session: an open zenoh session on the network (the dashboard link's).
        discover: the discovery function (``server.wire.discovery.discover``; replaceable in tests).
    """

    def __init__(
        self, session: Any, *, refresh_s: float = REFRESH_S, timeout_s: float = TIMEOUT_S,
        discover: Callable[..., list[dict[str, Any]]] | None = None,
    ) -> None:
        if discover is None:
            from server.wire.discovery import discover
        self._discover = discover
        self.session = session
        self.refresh_s, self.timeout_s = refresh_s, timeout_s
        self._lock = threading.Lock()
        self._twins: list[dict[str, Any]] = []
        self._version = 0  # answers received
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="maglev-discovery", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        from server.wire.threads import name_os_thread

        name_os_thread()
        while not self._stop.is_set():
            started = time.monotonic()
            try:
                twins = self._discover(self.session, self.timeout_s)
            except Exception as error:  # the session closing under us, a router restarting
                if self._stop.is_set():
                    return
                log.debug("discovery failed: %s", error)
            else:
                with self._lock:
                    self._twins, self._version = twins, self._version + 1
            self._stop.wait(max(0.05, self.refresh_s - (time.monotonic() - started)))

    def latest(self) -> tuple[int, list[dict[str, Any]]]:
        """(answers received so far, the newest list of twins: empty before the first)."""
        with self._lock:
            return self._version, list(self._twins)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(self.timeout_s + 1.0)


class TwinPicker:
    """The "Twin" dropdown (create it first: it heads the main panel) and the twins it lists.

    Args:
        gui: the viser GUI API.
        session: the zenoh session to discover on.
        want: the twin to show first (``--twin``); None: the first answering twin by id.
    """

    def __init__(self, gui: Any, session: Any, *, want: str | None = None, refresh_s: float = REFRESH_S, discover: Callable[..., Any] | None = None) -> None:
        self.want = want
        self.dropdown = gui.add_dropdown(
            "Twin", options=(NONE_FOUND,), initial_value=NONE_FOUND,
            hint=f"the twins on the zenoh network (refreshed every {refresh_s:g} s): pick one to show and control it",
        )
        self.dropdown.on_update(self._on_pick)
        self.discovery = Discovery(session, refresh_s=refresh_s, discover=discover)
        self._lock = threading.Lock()
        self._by_label: dict[str, str] = {}  # label -> twin id
        self._pick: str | None = None  # picked in a browser, waiting for the dashboard's thread
        self.twins: dict[str, dict[str, Any]] = {}  # twin id -> its entry, as last seen
        self.version = 0  # the discovery answer ``twins`` comes from (0: none yet)
        self._last_seen: dict[str, float] = {}  # twin id -> wall time it was last listed
        self._shown: str | None = None
        self._options: tuple[str, ...] = (NONE_FOUND,)

    def _on_pick(self, event: Any) -> None:
        if event.client_id is None:  # our own sync
            return
        twin = self._by_label.get(event.target.value)
        if twin is not None:
            with self._lock:
                self._pick = twin

    def take_pick(self) -> dict[str, Any] | None:
        """The entry of the twin picked in a browser since the last call (None: no new pick,
        the twin shown, or one that is no longer seen or does not answer)."""
        with self._lock:
            twin, self._pick = self._pick, None
        entry = self.twins.get(twin) if twin is not None else None
        if entry is None or twin == self._shown or not entry.get("answered") or not entry.get("api_url"):
            return None
        return entry

    def first_choice(self) -> dict[str, Any] | None:
        """The twin to show when none is shown yet: ``want`` if seen, else the first answering one."""
        answering = [e for e in self.twins.values() if e.get("answered") and e.get("api_url")]
        if self.want is not None:
            return next((e for e in answering if e["twin_id"] == self.want), None)
        return answering[0] if answering else None

    def refresh(self) -> bool:
        """Take the newest discovery answer, if there is one; True if it is new."""
        version, twins = self.discovery.latest()
        if version == self.version:
            return False
        self.version = version
        self.twins = {}
        for entry in twins:  # the first of two twins under one id (sorted by run)
            self.twins.setdefault(entry["twin_id"], entry)
        now = time.time()
        self._last_seen.update(dict.fromkeys(self.twins, now))
        return True

    def seen(self, twin_id: str | None) -> bool:
        return twin_id in self.twins

    def lost(self, twin_id: str | None) -> float | None:
        """When ``twin_id``, seen before, was last seen, if it has left the network (else None)."""
        if twin_id is None or twin_id in self.twins or self.version == 0:
            return None
        return self._last_seen.get(twin_id)

    def sync(self, shown: str | None) -> None:
        """The dropdown brought in line with the twins seen and ``shown`` (the dashboard's
        thread, inside ``server.atomic()``)."""
        self._shown = shown
        labels = {twin_label(entry): twin for twin, entry in self.twins.items()}
        if shown is not None and shown not in self.twins:
            labels[f"{shown} {DASH} not seen"] = shown
        ordered = sorted(labels, key=lambda label: labels[label]) or [NONE_FOUND]
        self._by_label = labels
        value = next((label for label, twin in labels.items() if twin == shown), None)
        if value is None:
            value = NONE_FOUND if not self.twins else f"(pick a twin: {len(self.twins)} seen)"
            if value not in ordered:
                ordered.insert(0, value)
        if tuple(ordered) != self._options:
            self._options = tuple(ordered)
            self.dropdown.options = self._options
        if self.dropdown.value != value:
            self.dropdown.value = value

    def close(self) -> None:
        self.discovery.close()


__all__ = ["Discovery", "NONE_FOUND", "REFRESH_S", "TwinPicker", "twin_label"]
