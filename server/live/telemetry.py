"""Publishing a live twin over zenoh: its frames, events, snapshot, announcement and token.
Publishers use congestion control DROP: a slow or dead subscriber never stalls the twin."""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import zenoh

from server.wire.keys import events_key, info_key, liveliness_key, snapshot_key, state_key
from server.wire.messages import Batch, encode, encode_state

if TYPE_CHECKING:
    from server.live.runtime import Runtime

log = logging.getLogger(__name__)


class Announcer:
    """The ``info`` queryable of a twin on an open session.

    Args:
        session: the twin's zenoh session.
        twin_id: its id.
        describe: returns the announcement (called on the session's thread, per query).
    """

    def __init__(self, session: zenoh.Session, twin_id: str, describe: Callable[[], dict[str, Any]]) -> None:
        self.describe = describe
        self._key = info_key(twin_id)
        self._queryable = session.declare_queryable(self._key, self._answer)

    def _answer(self, query: zenoh.Query) -> None:
        with query:  # a Query kept alive would make the caller wait for its timeout
            try:
                query.reply(self._key, encode(self.describe()), encoding=zenoh.Encoding.APPLICATION_JSON)
            except Exception as error:  # a twin stopping mid-query: the asker lists it as not answering
                query.reply_err(str(error))

    def close(self) -> None:
        try:
            self._queryable.undeclare()
        except Exception:
            pass


class ZenohTelemetry:
    """Publishes a runtime over zenoh: a runtime listener plus queryables and a token.

    Args:
        runtime: the live twin.
        session: an open session (``zenoh_config``, ``open_session``); closed by ``close``.
        describe: the twin's announcement for ``maglev/<twin-id>/info`` (``server.wire.discovery``);
            none: the twin is not announced.
    """

    def __init__(self, runtime: Runtime, session: zenoh.Session, describe: Any = None) -> None:
        self.runtime = runtime
        twin = runtime.twin_id
        self.session = session
        json_encoding = zenoh.Encoding.APPLICATION_JSON
        drop = zenoh.CongestionControl.DROP
        # Keep every declared entity referenced: undeclared on garbage collection otherwise.
        self._state = self.session.declare_publisher(state_key(twin), encoding=json_encoding, congestion_control=drop)
        self._events = self.session.declare_publisher(events_key(twin), encoding=json_encoding, congestion_control=drop)
        self._snapshot = self.session.declare_queryable(snapshot_key(twin), self._answer_snapshot)
        self._announcer = Announcer(self.session, twin, describe) if describe is not None else None
        self._token = self.session.liveliness().declare_token(liveliness_key(twin))  # last: announced once it answers
        self.published = 0
        runtime.add_listener(self)

    def _answer_snapshot(self, query: zenoh.Query) -> None:
        with query:  # a Query kept alive would make the caller wait for its timeout
            try:
                snapshot = {**self.runtime.latest(), "status": self.runtime.status()}
                query.reply(snapshot_key(self.runtime.twin_id), encode(snapshot), encoding=zenoh.Encoding.APPLICATION_JSON)
            except Exception:
                log.exception("snapshot query failed")

    def on_samples(self, batch: Batch) -> None:
        self._state.put(encode_state(batch))
        self.published += len(batch.block)

    def on_event(self, event: dict[str, Any]) -> None:
        self._events.put(encode(event))

    def close(self) -> None:
        """Stop publishing, drop the token (subscribers see it vanish) and close the session."""
        self.runtime.remove_listener(self)
        if self._announcer is not None:
            self._announcer.close()
        for entity in (self._token, self._snapshot, self._state, self._events):
            try:
                entity.undeclare()
            except Exception:
                pass
        self.session.close()
