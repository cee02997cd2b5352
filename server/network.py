"""A zenoh network of twins: announcements, discovery, ``maglev-twin ls`` and ``router``.

zenoh is the registry. Every twin holds the liveliness token ``maglev/<twin-id>`` while it runs
(``server.telemetry``) and answers the queryable ``maglev/<twin-id>/info`` with its
announcement: rig, mode, sim time, real-time factor, run state, faults, and the URLs of its API
and dashboard. Discovery asks both at once (``maglev/*`` liveliness and ``maglev/*/info``) on
any session of the network: a twin that holds a token but does not answer in time is still
listed, as not answering. Routers join sessions across machines; nothing here keeps a list.
"""

from __future__ import annotations

import json
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from server.telemetry import PREFIX, encode, liveliness_key, open_session, twin_from_key, zenoh_config

DISCOVERY_TIMEOUT_S = 1.0
"""How long discovery waits for the twins' answers (each twin answers in about a millisecond;
a query ends as soon as every twin reachable has answered)."""
ANNOUNCED = ("twin_id", "run", "rig", "mode", "sim_time_s", "running", "speed", "realtime_factor", "fault", "faults", "alarms")
"""The ``GET /api/twin`` fields a twin announces, besides its URLs."""


def api_base(url: str) -> str:
    """A twin's REST API base, ending in ``/api``: ``http://pc:8001`` and ``http://pc:8001/api/``
    -> ``http://pc:8001/api`` (a proxy's ``https://lab/maglev/api`` stays). Announced URLs
    (``--api-url``) and the dashboard's ``--api`` both go through it."""
    url = url.rstrip("/")
    return url if url.endswith("/api") else url + "/api"


def info_key(twin_id: str) -> str:
    return f"{PREFIX}/{twin_id}/info"


def announcement(status: dict[str, Any], urls: dict[str, Any]) -> dict[str, Any]:
    """What a twin answers on ``maglev/<twin-id>/info``: its status fields (``ANNOUNCED``) and
    ``api_url``, ``dashboard_url`` (None without a dashboard), ``token_required`` (writes and
    the dashboard need the bearer token, which is never announced), ``hostname`` and ``pid``."""
    return {**{name: status.get(name) for name in ANNOUNCED}, **urls}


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


def discover(session: zenoh.Session, timeout_s: float = DISCOVERY_TIMEOUT_S) -> list[dict[str, Any]]:
    """The twins reachable from ``session``, sorted by twin id.

    Each entry is a twin's announcement with ``answered: true``, or ``{"twin_id", "answered":
    false}`` for a twin whose token is seen but whose announcement did not come in time. Two
    twins running under one id are both listed, with ``duplicate: true``.
    """
    tokens = session.liveliness().get(f"{PREFIX}/*", timeout=timeout_s)  # both queries in flight at once
    # No consolidation: two twins under one id reply on the same key, and both must be seen.
    replies = session.get(f"{PREFIX}/*/info", timeout=timeout_s, consolidation=zenoh.ConsolidationMode.NONE)
    found: list[dict[str, Any]] = []
    for reply in replies:
        if reply.ok is None:
            continue
        try:
            info = json.loads(reply.ok.payload.to_bytes())
        except ValueError:
            continue
        if isinstance(info, dict):
            info["twin_id"] = str(info.get("twin_id") or twin_from_key(str(reply.ok.key_expr)))
            found.append({**info, "answered": True})
    alive = {twin_from_key(str(reply.ok.key_expr)) for reply in tokens if reply.ok is not None}
    answered = {entry["twin_id"] for entry in found}
    found += [{"twin_id": twin, "answered": False} for twin in alive - answered]
    for entry in found:
        if sum(other["twin_id"] == entry["twin_id"] for other in found) > 1:
            entry["duplicate"] = True
    return sorted(found, key=lambda e: (e["twin_id"], str(e.get("run", ""))))


def table(twins: list[dict[str, Any]]) -> str:
    """``ls``'s table: one twin a line."""
    if not twins:
        return "no twins found"
    rows = [("TWIN", "RIG", "MODE", "SIM TIME", "RTF", "STATE", "API", "DASHBOARD")]
    for t in twins:
        if not t.get("answered"):
            rows.append((t["twin_id"], "?", "?", "?", "?", "not answering", "", ""))
            continue
        state = "faulted: " + t["fault"] if t.get("fault") else ("running" if t.get("running") else "paused")
        if t.get("duplicate"):
            state += " (id used twice!)"
        lock = " (token)" if t.get("token_required") else ""
        rows.append((
            t["twin_id"], str(t.get("rig")), str(t.get("mode")), f"{t.get('sim_time_s') or 0:.1f} s",
            f"{t.get('realtime_factor') or 0:.2f}", state, f"{t.get('api_url') or ''}{lock}", t.get("dashboard_url") or "-",
        ))
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return "\n".join("  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in rows)


# ---------------------------------------------------------------------------------- commands
def client_config(connect: list[str], config_file: str | None) -> zenoh.Config:
    """A client of the network: to ``connect``, or as the config file says (mode included)."""
    return zenoh_config(mode=None if config_file and not connect else "client", connect=connect, config_file=config_file)


def cmd_ls(args: Any) -> int:
    """``maglev-twin ls``: the twins on the network, as a table or ``--json``."""
    from server.telemetry import zenoh_message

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
    from server.telemetry import zenoh_message
    from server.threads import exit_now, stop_on_signals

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

        tokens = session.liveliness().declare_subscriber(f"{PREFIX}/*", on_token, history=True)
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


__all__ = ["Announcer", "announcement", "discover", "info_key", "liveliness_key", "table"]
