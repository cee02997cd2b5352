"""How the dashboard reaches a twin: in-process (a Runtime) or remote (REST + zenoh).

Both links offer the same small surface, and both send every command through the twin's own
command path and validation: a refused command raises ``TwinError`` naming the field.
"""

from __future__ import annotations

import functools
import json
import threading
import urllib.error
import urllib.request
from typing import Any, Protocol

import numpy as np

from twin import (
    ConflictError,
    Disturb,
    Reset,
    SampleBlock,
    SetGains,
    SetMode,
    SetParams,
    SetSetpoint,
    TwinError,
    ValidationError,
)
from twin.rigs import make_rig


@functools.cache
def _catalog(rig: str) -> Any:
    """A rig's catalog by name (built once: the remote link asks at 30 Hz)."""
    return make_rig(rig).info


class TwinLink(Protocol):
    def rig_info(self) -> dict[str, Any]: ...  # the rig's catalog (RigInfo.as_dict())

    def status(self) -> dict[str, Any]: ...  # GET /api/twin

    def latest(self) -> dict[str, Any]: ...  # GET /api/twin/state

    def recent(self, seconds: float) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]: ...  # t (s), data, channels

    def command(self, kind: str, payload: Any = None) -> Any: ...

    def close(self) -> None: ...


class LocalLink:
    """The dashboard inside ``serve``: calls the Runtime directly."""

    def __init__(self, runtime: Any) -> None:
        self.runtime = runtime

    def rig_info(self) -> dict[str, Any]:
        return self.runtime.info.as_dict()

    def status(self) -> dict[str, Any]:
        return self.runtime.status()

    def latest(self) -> dict[str, Any]:
        return self.runtime.latest()

    def recent(self, seconds: float) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
        _, t, data, channels = self.runtime.recent(seconds)
        return t, data, channels

    def command(self, kind: str, payload: Any = None) -> Any:
        r = self.runtime
        if kind == "setpoint":
            return r.submit(SetSetpoint(payload))
        if kind == "gains":
            return r.submit(SetGains(payload))
        if kind == "params":
            return r.submit(SetParams(payload))
        if kind == "mode":
            return r.submit(SetMode(payload))
        if kind == "disturbance":
            forces = {k: v for k, v in payload.items() if k != "duration_s"}
            return r.submit(Disturb(forces, payload.get("duration_s", 0.0)))
        if kind == "reset":
            return r.submit(Reset())
        if kind == "run":
            return r.set_run(payload.get("running"), payload.get("speed"))
        if kind == "step":
            return r.step(payload)
        if kind == "rig":
            return r.switch_rig(payload)
        raise ValidationError("command", f"unknown command {kind!r}")

    def close(self) -> None:
        pass


class RemoteLink:
    """A twin elsewhere: commands and status over REST, samples over zenoh.

    Args:
        api: base URL of the twin's REST API (``http://host:8000`` or ``.../api``).
        zenoh_connect: zenoh endpoints to join (the twin's peer or a router).
        token: bearer token for write endpoints, if the twin requires one.
        buffer_s: seconds of samples kept locally for the plots.
    """

    ROUTES = {
        "setpoint": ("PUT", "/twin/setpoint"), "gains": ("PATCH", "/twin/gains"), "params": ("PATCH", "/twin/params"),
        "mode": ("PUT", "/twin/mode"), "disturbance": ("POST", "/twin/disturbance"), "reset": ("POST", "/twin/reset"),
        "run": ("PUT", "/twin/run"), "step": ("POST", "/twin/step"), "rig": ("PUT", "/twin/rig"),
    }

    def __init__(self, api: str, zenoh_connect: list[str], *, token: str | None = None, buffer_s: float = 60.0) -> None:
        import zenoh

        from server.runtime import SampleRing
        from server.telemetry import decode_state, state_key, zenoh_config

        self.api = api.rstrip("/") + ("" if api.rstrip("/").endswith("/api") else "/api")
        self.token = token
        self.buffer_s = buffer_s
        self._lock = threading.Lock()
        self._ring_class = SampleRing
        self._decode = decode_state
        twin = self._http("GET", "/twin")
        self.twin_id = twin["twin_id"]
        self._rig = twin["rig"]
        self._ring = self._new_ring(self._rig)
        self._latest_seq = -1
        self.session = zenoh.open(zenoh_config(mode="client", connect=zenoh_connect))
        self._sub = self.session.declare_subscriber(state_key(self.twin_id), self._on_state)

    def _new_ring(self, rig: str) -> Any:
        info = _catalog(rig)
        return self._ring_class(int(self.buffer_s * info.tick_rate_hz), info.channel_names)

    def _on_state(self, sample: Any) -> None:
        message = self._decode(sample.payload.to_bytes())
        channels = tuple(message["channels"])
        data = np.array([message["channels"][c] for c in channels], dtype=float).T  # None -> nan
        block = SampleBlock(message["seq"], np.asarray(message["t"], dtype=float), data, channels)
        with self._lock:
            if channels != self._ring.channels:
                self._ring = self._ring_class(self._ring.capacity, channels)
            self._rig = message["rig"]
            self._ring.append(message["seq"], block)

    def _http(self, method: str, path: str, body: Any = None) -> Any:
        data = json.dumps(body).encode() if body is not None else None
        request = urllib.request.Request(self.api + path, data=data, method=method)
        request.add_header("Content-Type", "application/json")
        if self.token and method != "GET":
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

    def status(self) -> dict[str, Any]:
        return self._http("GET", "/twin")

    def latest(self) -> dict[str, Any]:
        return self._http("GET", "/twin/state")

    def recent(self, seconds: float) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
        with self._lock:
            rate = _catalog(self._rig).tick_rate_hz
            _, t, data = self._ring.latest(max(1, int(seconds * rate)))
            return t, data, self._ring.channels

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
            self._sub.undeclare()
        finally:
            self.session.close()


__all__ = ["TwinLink", "LocalLink", "RemoteLink", "TwinError"]
