"""A zenoh network of twins: what a twin announces and how it is found.

zenoh is the registry. Every twin holds the liveliness token ``maglev/<twin-id>`` while it runs
and answers the queryable ``maglev/<twin-id>/info`` with its announcement: rig, mode, sim time,
real-time factor, run state, faults, and the URLs of its API and dashboard. Discovery asks both
at once (``maglev/*`` liveliness and ``maglev/*/info``) on any session of the network: a twin
that holds a token but does not answer in time is still listed, as not answering. Routers join
sessions across machines; nothing here keeps a list.
"""

from __future__ import annotations

import json
from typing import Any

import zenoh

from server.wire.keys import ALL_INFO, ALL_TWINS, twin_from_key

DISCOVERY_TIMEOUT_S = 1.0
"""How long discovery waits for the twins' answers (each twin answers in about a millisecond;
a query ends as soon as every twin reachable has answered)."""


def api_base(url: str) -> str:
    """A twin's REST API base, ending in ``/api``: ``http://pc:8001`` and ``http://pc:8001/api/``
    -> ``http://pc:8001/api`` (a proxy's ``https://lab/maglev/api`` stays). Announced URLs
    (``--api-url``) and the dashboard's ``--api`` both go through it."""
    url = url.rstrip("/")
    return url if url.endswith("/api") else url + "/api"


def discover(session: zenoh.Session, timeout_s: float = DISCOVERY_TIMEOUT_S) -> list[dict[str, Any]]:
    """The twins reachable from ``session``, sorted by twin id.

    Each entry is a twin's announcement with ``answered: true``, or ``{"twin_id", "answered":
    false}`` for a twin whose token is seen but whose announcement did not come in time. Two
    twins running under one id are both listed, with ``duplicate: true``.
    """
    tokens = session.liveliness().get(ALL_TWINS, timeout=timeout_s)  # both queries in flight at once
    # No consolidation: two twins under one id reply on the same key, and both must be seen.
    replies = session.get(ALL_INFO, timeout=timeout_s, consolidation=zenoh.ConsolidationMode.NONE)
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
