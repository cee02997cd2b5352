"""Bring your own controller: a small client for a twin in mode ``external``.

Subclass ``Controller``, write ``control(t, sensors) -> actuators`` (SI units, in the order of
the twin's ``io/spec``), and ``run`` it against a twin by zenoh endpoint and twin id::

    class Hold(Controller):
        def control(self, t, sensors):
            return [0.3]

    Hold().run(connect=["tcp/127.0.0.1:7447"], twin_id="twin")

``on_spec(spec)`` is called once first with the twin's ``io/spec`` (rates, units, ranges, the
twin's current settings). ``control`` runs on zenoh's receive thread: a reply per tick, as soon
as the reading arrives. The wire format is in ``server.live.external_io``.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Sequence
from typing import Any

import numpy as np
import orjson
import zenoh

from server.wire.keys import io_key
from server.wire.session import zenoh_config

log = logging.getLogger(__name__)


class Controller:
    """An external controller (see the module doc)."""

    name = "python"
    """Shown by the twin as who controls it."""

    def on_spec(self, spec: dict[str, Any]) -> None:
        """Called once, before the first tick, with the twin's ``io/spec``."""

    def control(self, t: float, sensors: np.ndarray) -> Sequence[float]:
        """The actuator command for the reading ``sensors`` taken at sim time ``t`` (s)."""
        raise NotImplementedError

    def run(self, connect: Sequence[str] = ("tcp/127.0.0.1:7447",), twin_id: str = "twin", *, listen: Sequence[str] = (),
            stop: threading.Event | None = None, duration_s: float | None = None, spec_timeout_s: float = 30.0) -> int:
        """Control the twin until ``stop`` is set or ``duration_s`` has passed; return the ticks answered.

        Raises:
            TimeoutError: the twin did not answer ``io/spec`` within ``spec_timeout_s``.
        """
        stop = stop or threading.Event()
        mode = "peer" if listen else "client"
        session = zenoh.open(zenoh_config(mode=mode, connect=list(connect), listen=list(listen)))
        try:
            self.on_spec(self._spec(session, twin_id, spec_timeout_s))
            publisher = session.declare_publisher(io_key(twin_id, "actuators"), encoding=zenoh.Encoding.APPLICATION_JSON,
                                                  congestion_control=zenoh.CongestionControl.BLOCK, express=True)
            answered = 0

            def on_sensors(sample: zenoh.Sample) -> None:
                nonlocal answered
                try:
                    message = orjson.loads(sample.payload.to_bytes())
                    sensors = np.array([np.nan if v is None else v for v in message["sensors"]], dtype=float)
                    command = [float(v) for v in self.control(float(message["t"]), sensors)]
                except Exception:  # no reply: the twin holds the previous command and counts a miss
                    if not failures:
                        log.exception("control() failed (reported once; the twin counts each as a miss)")
                    failures.append(1)
                    return
                try:
                    publisher.put(orjson.dumps({"tick": message["tick"], "actuators": command, "controller": self.name}))
                except zenoh.ZError:  # stopping: the publisher is gone
                    return
                answered += 1

            failures: list[int] = []

            subscriber = session.declare_subscriber(io_key(twin_id, "sensors"), on_sensors)
            deadline = None if duration_s is None else time.monotonic() + duration_s
            while not stop.wait(0.05):
                if deadline is not None and time.monotonic() > deadline:
                    break
            subscriber.undeclare()
            publisher.undeclare()
            return answered
        finally:
            session.close()

    @staticmethod
    def _spec(session: zenoh.Session, twin_id: str, timeout_s: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout_s
        while True:
            for reply in session.get(io_key(twin_id, "spec"), timeout=1.0):
                if reply.ok is not None:
                    return orjson.loads(reply.ok.payload.to_bytes())
            if time.monotonic() > deadline:
                raise TimeoutError(f"twin {twin_id!r} did not answer {io_key(twin_id, 'spec')} within {timeout_s:g} s")
            time.sleep(0.1)


def command_line(factory: Any, description: str, argv: Sequence[str] | None = None, add_arguments: Any = None) -> int:
    """The command line of an example controller: ``--connect EP`` (a twin or router; default
    tcp/127.0.0.1:7447) or ``--listen EP`` (a peer the twin connects to, as ``simulate
    --controller EP`` does), ``--twin-id``, ``--duration``; ``add_arguments(parser)`` adds its
    own, and ``factory(args)`` builds the controller."""
    import argparse

    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--connect", action="append", default=None, metavar="EP", help="the twin's zenoh endpoint (default tcp/127.0.0.1:7447)")
    parser.add_argument("--listen", action="append", default=None, metavar="EP", help="listen here instead (a peer the twin connects to)")
    parser.add_argument("--twin-id", default="twin")
    parser.add_argument("--duration", type=float, default=None, help="stop after S seconds (default: Ctrl-C)")
    if add_arguments is not None:
        add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        connect = args.connect or ([] if args.listen else ["tcp/127.0.0.1:7447"])
        ticks = factory(args).run(connect, args.twin_id, listen=args.listen or [], duration_s=args.duration)
    except KeyboardInterrupt:
        return 0
    print(f"answered {ticks} ticks")
    return 0
