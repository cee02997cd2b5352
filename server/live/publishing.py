"""Ordered publishing: what the live twin computed reaches its listeners in the order computed.

The loop thread and a REST thread stepping the paused twin both compute batches. Each takes a
ticket while it holds the runtime's lock (in seq order) and publishes when its turn comes,
waiting outside that lock, so that commands and reads never wait for a listener.
"""

from __future__ import annotations

import logging
import threading
from typing import Any, Protocol

from server.wire.messages import Batch, batch_rows, split_batch

log = logging.getLogger(__name__)


class Listener(Protocol):
    """Receives every batch and every event, in seq order, on the thread that computed them:
    must return quickly and must not call back into the runtime."""

    def on_samples(self, batch: Batch) -> None: ...

    def on_event(self, event: dict[str, Any]) -> None: ...


class OrderedPublisher:
    """The listeners of a runtime and the turns in which batches reach them."""

    def __init__(self) -> None:
        self._listeners: list[Listener] = []
        self._listeners_lock = threading.Lock()
        self._turn = threading.Condition()
        self._next_ticket = 0
        self._serving = 0

    def add(self, listener: Listener) -> None:
        with self._listeners_lock:
            self._listeners.append(listener)

    def remove(self, listener: Listener) -> None:
        with self._listeners_lock:
            if listener in self._listeners:
                self._listeners.remove(listener)

    def take_ticket(self) -> int:
        """Called under the runtime's lock: the publishing turn of what was just computed."""
        with self._turn:
            ticket = self._next_ticket
            self._next_ticket += 1
            return ticket

    def publish(self, ticket: int, batch: Batch | None, events: list[dict[str, Any]]) -> None:
        """Hand a batch (cut to the wire's message size) and events to every listener, when
        ``ticket``'s turn comes. A listener that raises is logged and never stops the twin."""
        with self._turn:
            self._turn.wait_for(lambda: self._serving == ticket)
        try:
            with self._listeners_lock:
                listeners = list(self._listeners)
            parts = split_batch(batch, batch_rows(len(batch.block.channels))) if batch is not None else []
            for listener in listeners:
                _deliver(listener, events, parts)
        finally:
            with self._turn:
                self._serving += 1
                self._turn.notify_all()


def _deliver(listener: Listener, events: list[dict[str, Any]], parts: list[Batch]) -> None:
    try:
        for event in events:
            listener.on_event(event)
        for part in parts:
            listener.on_samples(part)
    except Exception:  # a broken listener must never stop the twin
        log.exception("listener %r failed", listener)
