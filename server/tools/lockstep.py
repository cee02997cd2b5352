"""A batch run's twin in lock-step with a controller over zenoh (``simulate --controller``, an
experiment's ``controller``)."""

from __future__ import annotations

import threading
from typing import Any

import zenoh

from server.live.external_io import ZenohIO, spec_of
from server.wire.keys import io_key
from server.wire.session import open_session, zenoh_config, zenoh_message
from twin.errors import ValidationError
from twin.external import EXTERNAL_MODE, LOCKSTEP


class LockstepLink:
    """A batch run's twin in lock-step with a controller reached at a zenoh endpoint (``simulate
    --controller EP``, an experiment's ``controller``): ``attach`` is ``run_schedule``'s
    ``exchange_for``.

    Raises:
        ValidationError: the endpoint cannot be reached (field ``field``).
    """

    def __init__(self, connect: str, twin_id: str, *, lost_after_s: float = 2.0, wait_s: float = 60.0,
                 field: str = "--controller", on_wait: Any = None) -> None:
        self.twin_id, self.lost_after_s, self.wait_s, self.field, self.on_wait = twin_id, lost_after_s, wait_s, field, on_wait
        gave_up = threading.Event()  # the controller may still be starting: retried for wait_s
        timer = threading.Timer(wait_s, gave_up.set)
        timer.start()
        try:
            session = open_session(zenoh_config(mode="client", connect=[connect]), gave_up)
        except zenoh.ZError as error:
            raise ValidationError(field, f"cannot reach {connect}: {zenoh_message(error)}") from None
        finally:
            timer.cancel()
        if session is None:
            raise ValidationError(field, f"cannot reach {connect} within {wait_s:g} s")
        self.session = session
        self.io: ZenohIO | None = None

    def attach(self, sim: Any) -> Any:
        if sim.rig.external is None:
            raise ValidationError(self.field, f"rig {sim.info.name} has no mode external")
        if sim.settings.mode != EXTERNAL_MODE:
            raise ValidationError(self.field, "the run must be in mode external (settings mode=external)")
        self.io = ZenohIO(self.session, self.twin_id, lambda: spec_of(sim), timing=LOCKSTEP, lost_after_s=self.lost_after_s)
        if self.on_wait is not None:
            self.on_wait(io_key(self.twin_id, "sensors"))
        if not self.io.wait_for_controller(self.wait_s):
            raise ValidationError(self.field, f"no controller subscribed to {io_key(self.twin_id, 'sensors')} within {self.wait_s:g} s")
        return self.io.exchange

    def close(self) -> None:
        if self.io is not None:
            self.io.close()
        self.session.close()
