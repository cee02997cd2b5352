"""How the dashboard reaches a twin: in-process (a Runtime) or remote (REST + zenoh).

Both links offer the same small surface, and both send every command through the twin's own
command path and validation: a refused command raises ``TwinError`` naming the field.
"""

from __future__ import annotations

import collections
import contextlib
import functools
import json
import logging
import threading
import urllib.error
import urllib.request
from typing import Any, Protocol

from server.network import api_base
from server.runtime import SampleRing
from server.telemetry import decode_state, events_key, parse_frame, state_key, zenoh_config
from twin import ConflictError, SampleBlock, TwinError, ValidationError, command_from_dict
from twin.rigs import make_rig

log = logging.getLogger(__name__)
TWIN_COMMANDS = ("setpoint", "gains", "params", "mode", "inject", "disturbance", "reset")
"""Commands the twin itself validates (``twin.commands.command_from_dict``); the rest
(run, step, rig) belong to the runtime."""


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


@functools.cache
def _catalog(rig: str) -> Any:
    """A rig's catalog by name (built once: the remote link asks at 30 Hz)."""
    return make_rig(rig).info


class TwinLink(Protocol):
    def rig_info(self) -> dict[str, Any]: ...  # the rig's catalog (RigInfo.as_dict())

    def status(self) -> dict[str, Any]: ...  # GET /api/twin

    def latest(self) -> dict[str, Any]: ...  # GET /api/twin/state

    def samples(self, seconds: float) -> SampleBlock: ...  # the last ``seconds`` of simulated time

    def events_since(self, count: int) -> tuple[int, list[dict[str, Any]]]: ...  # see EventLog.since

    def command(self, kind: str, payload: Any = None) -> Any: ...

    def close(self) -> None: ...


class LocalLink:
    """The dashboard inside ``serve``: calls the Runtime directly."""

    def __init__(self, runtime: Any) -> None:
        self.runtime = runtime
        self._events = EventLog()
        runtime.add_listener(self)

    # Runtime listener: events only (samples are read from the runtime's own ring).
    def on_samples(self, batch: Any) -> None:
        pass

    def on_event(self, event: dict[str, Any]) -> None:
        self._events.append(event)

    def events_since(self, count: int) -> tuple[int, list[dict[str, Any]]]:
        return self._events.since(count)

    def rig_info(self) -> dict[str, Any]:
        return self.runtime.info.as_dict()

    def status(self) -> dict[str, Any]:
        return self.runtime.status()

    def latest(self) -> dict[str, Any]:
        return self.runtime.latest()

    def samples(self, seconds: float) -> SampleBlock:
        seq, t, data, channels = self.runtime.recent(seconds)
        return SampleBlock(int(seq[0]) if len(seq) else 0, t, data, channels)

    def command(self, kind: str, payload: Any = None) -> Any:
        r = self.runtime
        if kind in TWIN_COMMANDS:
            return r.submit(command_from_dict({kind: payload}))
        if kind == "run":
            return r.set_run(payload.get("running"), payload.get("speed"))
        if kind == "step":
            return r.step(payload)
        if kind == "rig":
            return r.switch_rig(payload)
        raise ValidationError("command", f"unknown command {kind!r}")

    def close(self) -> None:
        self.runtime.remove_listener(self)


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

    ROUTES = {
        "setpoint": ("PUT", "/twin/setpoint"), "gains": ("PATCH", "/twin/gains"), "params": ("PATCH", "/twin/params"),
        "inject": ("PATCH", "/twin/inject"), "mode": ("PUT", "/twin/mode"), "disturbance": ("POST", "/twin/disturbance"), "reset": ("POST", "/twin/reset"),
        "run": ("PUT", "/twin/run"), "step": ("POST", "/twin/step"), "rig": ("PUT", "/twin/rig"),
    }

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
        self._ring = self._new_ring("")
        self._latest_seq = -1
        self._events = EventLog()
        twin = self._http("GET", "/twin", api=api_base(api)) if api is not None else None  # an unreachable API fails before zenoh opens
        self._own_session = session is None
        self.session = session if session is not None else zenoh.open(zenoh_config(mode="client", connect=zenoh_connect))
        if twin is not None:
            self._switch(api_base(api), twin, token_required)

    def target(self, api: str, token_required: bool | None = None) -> dict[str, Any]:
        """Follow the twin at ``api`` from now on; return its ``GET /api/twin``.

        Raises (and keeps following the previous twin) if that API does not answer."""
        base = api_base(api)
        twin = self._http("GET", "/twin", api=base)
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
        try:
            info = _catalog(rig)
            rate, names = info.tick_rate_hz, info.channel_names
        except TwinError:  # a rig this version does not know: size the ring for 1 kHz
            rate, names = 1000.0, ()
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
            if frame.names != self._ring.channels or (frame.run and self._run and frame.run != self._run):
                self._ring = self._new_ring(frame.rig, frame.names)  # another rig, or the twin restarted: its time starts again
            self._rig, self._run = frame.rig, frame.run or self._run
            self._ring.append(frame.seq, block)

    def _http(self, method: str, path: str, body: Any = None, *, api: str | None = None) -> Any:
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
                return json.loads(response.read() or b"null")
        except urllib.error.HTTPError as error:
            try:
                detail = json.loads(error.read())
            except ValueError:
                detail = {"field": "http", "message": f"HTTP {error.code}"}
            kind = ConflictError if error.code == 409 else ValidationError
            raise kind(detail.get("field", "http"), detail.get("message", str(detail))) from None

    def rig_info(self) -> dict[str, Any]:
        return _catalog(self.status()["rig"]).as_dict()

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

    def command(self, kind: str, payload: Any = None) -> Any:
        if kind not in self.ROUTES:
            raise ValidationError("command", f"unknown command {kind!r}")
        method, path = self.ROUTES[kind]
        body = {
            "mode": {"mode": payload}, "rig": {"rig": payload}, "step": {"ticks": payload}, "reset": None,
        }.get(kind, payload)
        return self._http(method, path, body)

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


__all__ = ["TwinLink", "LocalLink", "NoTwin", "RemoteLink", "TwinError", "api_base"]
