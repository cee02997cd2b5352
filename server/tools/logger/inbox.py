"""From zenoh's callback threads to the recorder's thread: decode, queue, dispatch.

The zenoh callbacks only decode JSON and queue, so that a slow disk never stalls zenoh; the
main thread takes the queue and hands each message to the ``Logger``. Kept are the messages
whose key ends in ``/state`` (a frame of samples, see ``server.wire.messages.encode_state``) or
``/events``, and the liveliness of the twins (said on stderr).
"""

from __future__ import annotations

import queue
import time
from typing import TYPE_CHECKING, Any

import orjson

from server.tools.logger.recorder import Logger
from server.wire.messages import parse_frame

if TYPE_CHECKING:
    import zenoh

Item = tuple[str, str, Any, int]  # (kind, key, data, received_ns); kind: state, events, alive or bad


class Inbox:
    """The queue between zenoh's threads and the one that writes files."""

    def __init__(self) -> None:
        import zenoh

        self._put_kind = zenoh.SampleKind.PUT
        self._queue: queue.SimpleQueue[Item] = queue.SimpleQueue()

    def subscribe(self, session: zenoh.Session, key: str) -> list[Any]:
        """Declare the subscribers on ``key``; keep the list: they live as long as it does."""
        return [
            session.declare_subscriber(key, self.on_sample),
            session.liveliness().declare_subscriber(key, self.on_liveliness, history=True),
        ]

    def on_sample(self, sample: zenoh.Sample) -> None:  # zenoh's thread: decode and queue, nothing else
        received_ns = time.time_ns()
        key = str(sample.key_expr)
        kind = "state" if key.endswith("/state") else "events" if key.endswith("/events") else ""
        if not kind:
            return
        try:
            self._queue.put((kind, key, orjson.loads(sample.payload.to_bytes()), received_ns))
        except orjson.JSONDecodeError as error:
            self._queue.put(("bad", key, str(error), received_ns))

    def on_liveliness(self, sample: zenoh.Sample) -> None:
        self._queue.put(("alive", str(sample.key_expr), sample.kind == self._put_kind, time.time_ns()))

    def pump(self, logger: Logger, timeout: float, limit: int = 1000) -> None:
        """Wait up to ``timeout`` for a message, then hand on what is queued, at most ``limit``
        more (bounded: stopping and flushing stay timely)."""
        try:
            dispatch(logger, self._queue.get(timeout=timeout))
            for _ in range(limit):
                dispatch(logger, self._queue.get_nowait())
        except queue.Empty:
            pass

    def drain(self, logger: Logger) -> None:
        """Hand on everything queued (after the session closed: no more arrives)."""
        try:
            while True:
                dispatch(logger, self._queue.get_nowait())
        except queue.Empty:
            pass


def dispatch(logger: Logger, item: Item) -> None:
    """One queued message to the logger."""
    kind, key, data, received_ns = item
    if kind == "state":
        try:
            frame = parse_frame(data, key, received_ns)
        except ValueError as error:
            logger.on_bad(key, str(error))
            return
        logger.on_state(frame)
    elif kind == "events":
        from server.wire.keys import twin_from_key

        if isinstance(data, dict):
            logger.on_event(str(data.get("twin") or twin_from_key(key)), data, received_ns)
        else:
            logger.on_bad(key, "event is not a JSON object")
    elif kind == "alive":
        logger.say(f"{key} {'online' if data else 'offline'}")
    elif kind == "bad":
        logger.on_bad(key, data)
