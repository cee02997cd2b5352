"""How the dashboard reaches a twin: the ``TwinLink`` it is handed, and the remote one (REST + zenoh);
the in-process link is ``server.live.link.LocalLink``.

Both links offer the same small surface, and both send every command through the twin's own
command path and validation: a refused command raises ``TwinError`` naming the field.
"""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import threading
import urllib.error
import urllib.parse
import urllib.request
from typing import Any, Protocol

import numpy as np

from server.wire.discovery import api_base
from server.wire.events import EventLog
from server.wire.keys import events_key, state_key
from server.wire.messages import decode_state, parse_frame
from server.wire.ring import SampleRing
from server.wire.session import zenoh_config
from twin import ConflictError, SampleBlock, TwinError, ValidationError
from twin.commands import COMMAND_KINDS

log = logging.getLogger(__name__)
RING_RATE_HZ = 1000.0
"""Samples per second a ring is sized for while the twin's catalog is not known."""


class TwinLink(Protocol):
    def rig_info(self) -> dict[str, Any]: ...  # the rig's catalog (RigInfo.as_dict())

    def status(self) -> dict[str, Any]: ...  # GET /api/twin

    def latest(self) -> dict[str, Any]: ...  # GET /api/twin/state

    def samples(self, seconds: float) -> SampleBlock: ...  # the last ``seconds`` of simulated time

    def samples_between(self, from_t_s: float, to_t_s: float) -> SampleBlock: ...  # a past span (GET /api/twin/history/samples)

    def history(self) -> dict[str, Any]: ...  # GET /api/twin/history

    def events_since(self, count: int) -> tuple[int, list[dict[str, Any]]]: ...  # see EventLog.since

    def command(self, kind: str, payload: Any = None) -> Any: ...

    def branches(self) -> list[dict[str, Any]]: ...  # GET /api/twin/branches

    def branch(self, body: dict[str, Any]) -> dict[str, Any]: ...  # POST /api/twin/branches

    def branch_csv(self, branch_id: str) -> str: ...  # GET /api/twin/branches/{id}/data

    def close(self) -> None: ...


class RemoteLink:
    """A twin elsewhere: commands and status over REST, samples over zenoh.

    ``target`` retargets the link to another twin of the network (the dashboard's Twin picker,
    ``web.picker``): its REST API and its zenoh keys; the samples and events kept for the
    previous twin are dropped, none of its messages still in flight lands in the new twin's.
    A link made with ``api=None`` has no twin yet (``status()`` and the rest raise ``NoTwin``).

    Args:
        api: base URL of the twin's REST API (``http://host:8000`` or ``.../api``), or None.
        zenoh_connect: zenoh endpoints to join (the twin's peer or a router).
        token: bearer token for write endpoints, if the twin requires one.
        buffer_s: seconds of samples kept locally for the plots.
        session: an open zenoh session to use instead of opening one (the link then leaves it
            open on ``close``).
        token_required: whether the twin wants the token (its announcement says); None when
            not known: the token, if any, is sent on every write, as before.
    """

    def __init__(
        self, api: str | None, zenoh_connect: list[str], *, token: str | None = None, buffer_s: float = 60.0,
        session: Any = None, token_required: bool | None = None,
    ) -> None:
        import zenoh

        self.token = token
        self.buffer_s = buffer_s
        self._lock = threading.Lock()
        self._retarget_lock = threading.Lock()
        self._generation = 0
        self._subs: list[Any] = []
        self.api: str | None = None
        self.twin_id: str | None = None
        self._send_token = True
        self._rig = ""
        self._run = ""  # the run id of the samples held
        self._catalogs: dict[str, dict[str, Any]] = {}  # rig -> its catalog, as the followed twin serves it
        self._ring = self._new_ring("")
        self._latest_seq = -1
        self._events = EventLog()
        twin = self._http("GET", "/twin", api=api_base(api)) if api is not None else None  # an unreachable API fails before zenoh opens
        if api is not None:
            self._load_catalogs(api_base(api))
        self._own_session = session is None
        self.session = session if session is not None else zenoh.open(zenoh_config(mode="client", connect=zenoh_connect))
        if twin is not None:
            self._switch(api_base(api), twin, token_required)

    def target(self, api: str, token_required: bool | None = None) -> dict[str, Any]:
        """Follow the twin at ``api`` from now on; return its ``GET /api/twin``.

        Raises (and keeps following the previous twin) if that API does not answer."""
        base = api_base(api)
        twin = self._http("GET", "/twin", api=base)
        self._load_catalogs(base)
        self._switch(base, twin, token_required)
        return twin

    def _switch(self, base: str, twin: dict[str, Any], token_required: bool | None) -> None:
        import zenoh

        with self._retarget_lock:
            with self._lock:
                self._generation += 1  # callbacks of the previous twin still in flight are ignored from here
                generation = self._generation
                old, self._subs = self._subs, []
            for sub in old:  # outside the lock: an undeclare may wait for a callback that wants it
                with contextlib.suppress(zenoh.ZError):
                    sub.undeclare()
            with self._lock:
                self.api, self.twin_id, self._rig, self._run = base, str(twin["twin_id"]), str(twin["rig"]), ""
                self._send_token = token_required is not False
                self._ring = self._new_ring(self._rig)
                self._events = EventLog()
            self._subs = [
                self.session.declare_subscriber(state_key(self.twin_id), functools.partial(self._on_state, generation)),
                self.session.declare_subscriber(events_key(self.twin_id), functools.partial(self._on_event, generation)),
            ]

    @property
    def generation(self) -> int:
        """How many twins the link has followed (changes on each ``target``)."""
        return self._generation

    def _on_event(self, generation: int, sample: Any) -> None:
        try:
            event = json.loads(sample.payload.to_bytes())
        except ValueError:
            log.warning("ignored a malformed event on %s", sample.key_expr)
            return
        if isinstance(event, dict):
            with self._lock:
                if generation == self._generation:
                    self._events.append(event)

    def events_since(self, count: int) -> tuple[int, list[dict[str, Any]]]:
        return self._events.since(count)

    def _new_ring(self, rig: str, channels: tuple[str, ...] | None = None) -> Any:
        """A ring for ``rig``'s samples; ``channels`` as the messages name them (default: the
        rig's catalog)."""
        info = self._catalogs.get(rig)
        if info is None:  # not asked yet, or a rig the twin does not list: size the ring for 1 kHz
            rate, names = RING_RATE_HZ, ()
        else:
            rate, names = float(info["tick_rate_hz"]), tuple(c["name"] for c in info["channels"])
        return SampleRing(int(self.buffer_s * rate), channels or names)

    def _on_state(self, generation: int, sample: Any) -> None:
        try:
            frame = parse_frame(decode_state(sample.payload.to_bytes()), str(sample.key_expr), 0)
        except ValueError:
            log.warning("ignored a malformed state message on %s", sample.key_expr)
            return
        block = SampleBlock(frame.seq, frame.t, frame.data, frame.names)
        with self._lock:
            if generation != self._generation:
                return  # the previous twin's
            if frame.names != self._ring.channels:
                self._ring = self._new_ring(frame.rig, frame.names)  # another rig
            elif frame.run and self._run and frame.run != self._run and len(frame.t):
                self._ring.drop_from(float(frame.t[0]))  # a new run segment (a restart, a rewind): its time starts again there
            self._rig, self._run = frame.rig, frame.run or self._run
            self._ring.append(frame.seq, block)

    def _http(self, method: str, path: str, body: Any = None, *, api: str | None = None, raw: bool = False) -> Any:
        base = api or self.api
        if base is None:
            raise NoTwin()
        data = json.dumps(body).encode() if body is not None else None
        request = urllib.request.Request(base + path, data=data, method=method)
        request.add_header("Content-Type", "application/json")
        if self.token and method != "GET" and self._send_token:
            request.add_header("Authorization", f"Bearer {self.token}")
        try:
            with urllib.request.urlopen(request, timeout=5) as response:
                return response.read().decode() if raw else json.loads(response.read() or b"null")
        except urllib.error.HTTPError as error:
            try:
                detail = json.loads(error.read())
            except ValueError:
                detail = {"field": "http", "message": f"HTTP {error.code}"}
            kind = ConflictError if error.code == 409 else ValidationError
            raise kind(detail.get("field", "http"), detail.get("message", str(detail))) from None

    def rig_info(self) -> dict[str, Any]:
        rig = self.status()["rig"]
        if rig not in self._catalogs:
            self._load_catalogs()
        try:
            return self._catalogs[rig]
        except KeyError:
            raise ValidationError("rig", f"the twin runs rig {rig!r}, which its GET /api/rigs does not list") from None

    def _load_catalogs(self, api: str | None = None) -> None:
        """The rigs' catalogs as the twin serves them (``GET /api/rigs``), by name."""
        self._catalogs = {info["name"]: info for info in self._http("GET", "/rigs", api=api)}

    @property
    def targeted(self) -> bool:
        """Whether the link follows a twin (not made with ``api=None`` and never targeted)."""
        return self.api is not None

    def status(self) -> dict[str, Any]:
        return self._http("GET", "/twin")

    def latest(self) -> dict[str, Any]:
        return self._http("GET", "/twin/state")

    def samples(self, seconds: float) -> SampleBlock:
        with self._lock:
            rate = self._ring.capacity / self.buffer_s
            seq, t, data = self._ring.latest(max(1, int(seconds * rate)))
            return SampleBlock(int(seq[0]) if len(seq) else 0, t, data, self._ring.channels)

    def samples_between(self, from_t_s: float, to_t_s: float) -> SampleBlock:
        """A past span of simulated time: from the samples held when they cover it, else rebuilt
        by the twin from its history (``GET /api/twin/history/samples``)."""
        from server.wire.records import read_csv_text

        with self._lock:
            seq, t, data = self._ring.latest(len(self._ring))
            channels = self._ring.channels
        inside = (t >= from_t_s) & (t < to_t_s)
        rate = self._ring.capacity / self.buffer_s
        if inside.any() and t[inside][0] - from_t_s < 1.5 / rate and to_t_s - t[inside][-1] < 1.5 / rate and not np.any(np.diff(t[inside]) > 1.5 / rate):
            return SampleBlock(int(seq[inside][0]), t[inside], data[inside], channels)
        query = urllib.parse.urlencode({"from_t_s": repr(float(from_t_s)), "to_t_s": repr(float(to_t_s))})
        seq, t, data, names = read_csv_text(self._http("GET", f"/twin/history/samples?{query}", raw=True))
        return SampleBlock(int(seq[0]) if len(seq) else 0, t, data, names)

    def command(self, kind: str, payload: Any = None) -> Any:
        spec = COMMAND_KINDS.get(kind)
        if spec is None:
            raise ValidationError("command", f"unknown command {kind!r}")
        body = None if kind == "reset" else {spec.body_key: payload} if spec.body_key else payload
        return self._http(spec.method, spec.path, body)

    def history(self) -> dict[str, Any]:
        return self._http("GET", "/twin/history")

    def branches(self) -> list[dict[str, Any]]:
        return self._http("GET", "/twin/branches")

    def branch(self, body: dict[str, Any]) -> dict[str, Any]:
        return self._http("POST", "/twin/branches", body)

    def branch_csv(self, branch_id: str) -> str:
        return self._http("GET", f"/twin/branches/{urllib.parse.quote(branch_id)}/data", raw=True)

    def close(self) -> None:
        try:
            for sub in self._subs:
                sub.undeclare()
        finally:
            if self._own_session:
                self.session.close()


class NoTwin(TwinError):
    """A remote link that follows no twin yet (none found on the network)."""

    def __init__(self) -> None:
        super().__init__("twin", "no twin found")


__all__ = ["TwinLink", "NoTwin", "RemoteLink", "TwinError", "api_base"]
