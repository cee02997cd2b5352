"""Mode ``external`` over zenoh: the twin as the plant of a controller anywhere on the network.

Keys under ``maglev/<twin-id>/io/`` (JSON, ``application/json``; a C, MATLAB or any other
zenoh client can speak it):

- ``io/sensors`` (twin -> controller), one message per controller tick::

      {"twin": "lab-1", "tick": 1234, "t": 1.234, "sensors": [0.01761, null]}

  ``sensors`` in the order and units of ``io/spec`` (``null``: a body the mode does not have).
- ``io/actuators`` (controller -> twin), the reply to that tick::

      {"tick": 1234, "actuators": [0.30012], "controller": "my-pd"}

  ``tick`` must be the tick answered; ``actuators`` one finite number per actuator, inside its
  range (else refused, counted, and the previous command held); ``controller`` is optional, a
  name shown on the dashboard and in ``GET /api/twin``.
- ``io/spec`` (a queryable): the rig, ``tick_rate_hz``, ``dt_s``, the timing, the sensors
  (name, unit), the actuators (name, unit, minimum, maximum), the fallback mode and the twin's
  current ``settings`` (dotted names: gains, setpoints, params).

Timing: ``lockstep`` waits for each reply (up to ``lost_after_s`` of wall time, then the
controller is lost); ``realtime`` waits until ``deadline_s`` after the sensors went out, then
the tick goes on without it (a miss: the previous command held). The twin-side rules (refusals,
misses, the timeout, the fallback) are ``twin.external``'s.
"""

from __future__ import annotations

import collections
import threading
import time
from typing import Any

import numpy as np
import orjson
import zenoh

from server.wire.keys import io_key
from server.wire.schemas import wire_schemas
from twin.external import LOCKSTEP, LOST

RTT_KEPT = 2000
"""Round trips kept for the latency percentiles."""
INBOX_KEPT = 64
"""Replies waiting to be read, at most: a prompt controller has one in flight. Beyond it the
oldest goes (newest wins) and is counted: any peer on the network can put on ``io/actuators``,
and an unbounded inbox took a flood of 200 x 1 MB to 500 MB more memory."""
MAX_REPLY_BYTES = 16 << 10
"""A reply's largest payload, bytes (the Angstrom's 12 actuators take about 300); a larger one
is counted and dropped unparsed."""


class ZenohIO:
    """One twin's ``io/`` keys on an open session; ``exchange`` is a ``twin.simulator.Exchange``.

    Args:
        session: the twin's zenoh session.
        twin_id: its id.
        describe: returns the ``io/spec`` answer (called per query).
        timing: ``lockstep`` or ``realtime``.
        deadline_s: realtime: how long after the sensors a reply may come, s of wall time.
        lost_after_s: lockstep: how long to wait for a reply before the controller is lost, s.
    """

    def __init__(self, session: zenoh.Session, twin_id: str, describe: Any, *, timing: str = LOCKSTEP,
                 deadline_s: float = 0.0008, lost_after_s: float = 0.5) -> None:
        self.twin_id = twin_id
        self.timing, self.deadline_s, self.lost_after_s = timing, deadline_s, lost_after_s
        self.describe = describe
        self._inbox: collections.deque[tuple[int, Any]] = collections.deque(maxlen=INBOX_KEPT)
        self._arrived = threading.Condition()
        self._sensors = session.declare_publisher(
            io_key(twin_id, "sensors"), encoding=zenoh.Encoding.APPLICATION_JSON,
            congestion_control=zenoh.CongestionControl.BLOCK, express=True,  # each tick's reading, at once, never dropped
        )
        self._actuators = session.declare_subscriber(io_key(twin_id, "actuators"), self._on_reply)
        self._spec = session.declare_queryable(io_key(twin_id, "spec"), self._answer_spec)
        self._lock = threading.Lock()
        self._rtt_ns: collections.deque[int] = collections.deque(maxlen=RTT_KEPT)
        self.controller = ""
        self.stale = 0  # replies that came after their tick had gone (realtime)
        self.malformed = 0
        self.dropped = 0  # replies never read: over MAX_REPLY_BYTES, pushed out of a full inbox, or with no controller engaged

    # ------------------------------------------------------------------------------- zenoh side
    def _on_reply(self, sample: zenoh.Sample) -> None:
        received = time.perf_counter_ns()
        if len(sample.payload) > MAX_REPLY_BYTES:  # before it is copied or parsed
            with self._arrived:
                self.dropped += 1
            return
        try:
            message: Any = orjson.loads(sample.payload.to_bytes())
        except orjson.JSONDecodeError:
            message = "not JSON"
        with self._arrived:
            if len(self._inbox) == INBOX_KEPT:
                self.dropped += 1  # the deque drops the oldest
            self._inbox.append((received, message))
            self._arrived.notify()

    def _next_reply(self, timeout_s: float) -> tuple[int, Any] | None:
        with self._arrived:
            if not self._inbox and not self._arrived.wait_for(lambda: self._inbox, timeout_s):
                return None
            return self._inbox.popleft()

    def _discard_replies(self) -> None:
        """Replies that came while no controller was engaged answer nothing: counted, let go."""
        with self._arrived:
            self.dropped += len(self._inbox)
            self._inbox.clear()

    def _answer_spec(self, query: zenoh.Query) -> None:
        with query:
            try:
                spec = {**self.describe(), "timing": self.timing, "deadline_s": self.deadline_s, "lost_after_s": self.lost_after_s}
                query.reply(io_key(self.twin_id, "spec"), orjson.dumps(spec, option=orjson.OPT_SERIALIZE_NUMPY),
                            encoding=zenoh.Encoding.APPLICATION_JSON)
            except Exception as error:
                query.reply_err(str(error))

    def controller_present(self) -> bool:
        """Whether a controller is subscribed to this twin's sensors."""
        return bool(self._sensors.matching_status.matching)

    def wait_for_controller(self, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not self.controller_present():
            if time.monotonic() > deadline:
                return False
            time.sleep(0.01)
        return True

    # ------------------------------------------------------------------------------- twin side
    def exchange(self, tick: int, t: float, sensors: np.ndarray) -> Any:
        """Publish tick ``tick``'s reading and wait for its reply (see the module doc)."""
        sent = time.perf_counter_ns()
        message = {"twin": self.twin_id, "tick": tick, "t": t, "sensors": sensors}
        self._sensors.put(orjson.dumps(message, option=orjson.OPT_SERIALIZE_NUMPY))
        if not self.controller_present():  # nobody to wait for (the twin's own controller holds meanwhile)
            if self._inbox:
                self._discard_replies()
            return None
        wait_s = self.lost_after_s if self.timing == LOCKSTEP else self.deadline_s
        until = sent + int(wait_s * 1e9)
        refused: Any = None  # a reply for another tick, or not an object: handed on to be refused
        while True:
            remaining = (until - time.perf_counter_ns()) / 1e9
            if remaining <= 0:
                break
            arrival = self._next_reply(remaining)
            if arrival is None:
                break
            received, reply = arrival
            if not isinstance(reply, dict):
                self.malformed += 1
                refused = reply
                continue
            answered = reply.get("tick")
            if answered == tick and not isinstance(answered, bool):
                with self._lock:
                    self._rtt_ns.append(received - sent)
                    if isinstance(reply.get("controller"), str):
                        self.controller = reply["controller"][:64]
                return reply
            if isinstance(answered, int) and not isinstance(answered, bool) and answered < tick:
                self.stale += 1  # late for its own tick: that tick already counted it as missed
                continue
            refused = reply
        if refused is not None:
            return refused
        return LOST if self.timing == LOCKSTEP else None

    def latency(self) -> dict[str, float]:
        """Round trip sensors out -> actuators in: p50, p99 and max over the last ones, s."""
        with self._lock:
            rtt = np.array(self._rtt_ns, dtype=float) / 1e9
        if not len(rtt):
            return {"rtt_p50_s": float("nan"), "rtt_p99_s": float("nan"), "rtt_max_s": float("nan"), "round_trips": 0}
        p50, p99 = np.percentile(rtt, [50, 99])
        return {"rtt_p50_s": float(p50), "rtt_p99_s": float(p99), "rtt_max_s": float(rtt.max()), "round_trips": len(rtt)}

    def close(self) -> None:
        for entity in (self._spec, self._actuators, self._sensors):
            try:
                entity.undeclare()
            except Exception:
                pass


def spec_of(sim: Any) -> dict[str, Any]:
    """The ``io/spec`` answer of a simulator: its rig's ``ExternalSpec``, the message schemas and
    its settings as they will be at the next tick (a mode switch just submitted included)."""
    info, spec = sim.info, sim.rig.external
    return {"rig": info.name, "tick_rate_hz": info.tick_rate_hz, "dt_s": info.dt_s, **spec.as_dict(info.units),
            "schemas": wire_schemas(len(spec.sensors), len(spec.actuators)), "settings": sim.pending_settings.as_dict()}
