"""``maglev-twin ls`` (the twins on the network) and ``maglev-twin router`` (a zenoh router in
this process)."""

from __future__ import annotations

import json
import sys
import threading
import time
from typing import Any

import zenoh

from server.wire.discovery import discover, table
from server.wire.keys import ALL_TWINS, twin_from_key
from server.wire.session import client_config, open_session, zenoh_config, zenoh_message
from server.wire.threads import exit_now, stop_on_signals


def cmd_ls(args: Any) -> int:
    """``maglev-twin ls``: the twins on the network, as a table or ``--json``."""
    connect = list(args.connect or ([] if args.zenoh_config else ["tcp/127.0.0.1:7447"]))
    try:
        session = zenoh.open(client_config(connect, args.zenoh_config))
    except zenoh.ZError as error:
        where = ", ".join(connect) or f"the routers of {args.zenoh_config}"
        print(f"maglev-twin: error: --connect: cannot reach {where}: {zenoh_message(error)}", file=sys.stderr)
        return 2
    try:
        twins = discover(session, args.timeout)
    finally:
        session.close()
    print(json.dumps(twins, indent=1) if args.json else table(twins))
    return 0


def cmd_router(args: Any) -> int:
    """``maglev-twin router``: a zenoh router in this process, until Ctrl-C or SIGTERM.

    It prints the twins joining and leaving the network (their liveliness tokens).
    """

    listen = list(args.listen or ([] if args.config else [DEFAULT_ROUTER_LISTEN]))
    try:
        config = zenoh_config(mode="router", listen=listen, config_file=args.config)
    except zenoh.ZError as error:
        print(f"maglev-twin: error: {'--config' if args.config else '--listen'}: {zenoh_message(error)}", file=sys.stderr)
        return 2
    stop = threading.Event()
    with stop_on_signals(stop):
        try:
            session = open_session(config, stop)
        except zenoh.ZError as error:
            print(f"maglev-twin: error: {'--listen' if listen else '--config'}: zenoh could not open: {zenoh_message(error)}", file=sys.stderr)
            return 2
        if session is None:
            exit_now(0)

        def on_token(sample: zenoh.Sample) -> None:
            state = "joined" if sample.kind == zenoh.SampleKind.PUT else "left"
            print(f"{time.strftime('%H:%M:%S')} twin {twin_from_key(str(sample.key_expr))} {state}", file=sys.stderr, flush=True)

        tokens = session.liveliness().declare_subscriber(ALL_TWINS, on_token, history=True)
        where = ", ".join(listen) or f"as configured in {args.config}"
        auth = "" if args.config else " (no authentication: --config FILE adds user/password and access control)"
        print(f"maglev-twin router {session.zid()} listening on {where}{auth}\n  twins join with: maglev-twin serve "
              f"--zenoh-connect {_example_endpoint(listen)}\n  Ctrl-C stops", file=sys.stderr, flush=True)
        try:
            while not stop.wait(0.5):
                pass
        finally:
            tokens.undeclare()
            session.close()
    exit_now(0)


DEFAULT_ROUTER_LISTEN = "tcp/0.0.0.0:7447"
"""A router is for several machines: every interface, zenohd's port (as zenohd does)."""


def _example_endpoint(listen: list[str]) -> str:
    endpoint = listen[0] if listen else "tcp/ROUTER-HOST:7447"
    return endpoint.replace("0.0.0.0", "ROUTER-HOST").replace("[::]", "ROUTER-HOST")
