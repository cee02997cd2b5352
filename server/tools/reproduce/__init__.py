"""``maglev-twin reproduce``: the papers' tables and figures rebuilt from the twin's own analysis
and simulations, set beside the paper's numbers, with a verdict each (issue 11).

Each item returns the paper's value (or a description where the paper gives a curve), the
twin's, the difference, the tolerance and a verdict: ``reproduces`` (within the tolerance),
``differs`` (with the reason, where known) or ``not reproducible`` (the paper's data are not in
its text). The report is Markdown, with a PNG per figure (matplotlib) and the data behind it as
CSV. ``--quick`` (for CI, about 20 s on two cores, README) runs the same items on coarser sweeps
and shorter records: the balls' Figs. 5-7 on fewer points and the Angstrom's noise over 60 s
instead of 300 s; its verdicts are checked by tests/test_reproduce.py.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

from server.tools import require_batch_extra
from server.tools.reproduce.angstrom import ANGSTROM_TASKS
from server.tools.reproduce.balls import BALLS_TASKS
from server.tools.reproduce.items import (
    CALIBRATED,
    CONSISTENCY,
    CONSISTENT,
    DIFFERS,
    INCONSISTENT,
    INDEPENDENT,
    KINDS,
    NOT_REPRODUCIBLE,
    REPRODUCES,
    Item,
)
from server.tools.reproduce.jobs import Task, check_jobs, cores, run_tasks
from server.tools.reproduce.lamstf import lamstf_items

TASKS = {"balls": BALLS_TASKS, "lamstf": (Task(lamstf_items),), "angstrom": ANGSTROM_TASKS}
"""Per rig, its items' independent tasks in report order (``server.tools.reproduce.jobs``)."""


def reproduce(out: Path, rigs: list[str] | None = None, quick: bool = False, jobs: int | None = None) -> list[Item]:
    """Every item of the chosen rigs' papers, on ``jobs`` processes (default: every core; the
    items do not depend on it); writes ``out/report.md`` and its figures.

    Raises:
        ValueError: ``jobs`` is not a whole number >= 1.
        ValidationError: matplotlib, for the figures, is not installed (the ``batch`` extra).
    """
    require_batch_extra("matplotlib", "reproduce")
    jobs = check_jobs(jobs)
    out.mkdir(parents=True, exist_ok=True)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    started = time.perf_counter()
    items = run_tasks([task for rig in (rigs or list(TASKS)) for task in TASKS[rig]], out, quick, jobs)
    wall = time.perf_counter() - started
    lines = ["# The papers, reproduced by the twin", "",
             f"Built by `maglev-twin reproduce{' --quick' if quick else ''}` in {wall:.1f} s, {jobs} jobs on {cores()} cores. "
             f"Load average (1 min) at the start: {load:.2f}.", "",
             summary_table(items), ""]
    for item in items:
        lines += [f"## {item.rig}: {item.title}", "", f"- paper: {item.paper}", f"- twin: {item.twin}",
                  f"- difference: {item.difference} (tolerance {item.tolerance})",
                  f"- kind of check: {item.kind}", f"- verdict: **{item.verdict}**" + (f" ({item.reason})" if item.reason else ""),
                  f"- wall time: {item.wall_s:.1f} s (task {item.task}, with the items it builds together)"]
        if item.data:
            lines.append("- data: " + ", ".join(f"{k} = {v:.6g}" for k, v in item.data.items()))
        if item.figure:
            lines += ["", f"![{item.title}]({item.figure})", f"Data: `{item.figure[:-4]}.csv`"]
        lines.append("")
    (out / "report.md").write_text("\n".join(lines))
    return items


def summary_table(items: list[Item]) -> str:
    """The README's table: one row per item, with the kind of check it is and its verdict."""
    rows = ["| rig | item | kind | verdict |", "|---|---|---|---|"]
    rows += [f"| {i.rig} | {i.title} | {i.kind} | {i.verdict} |" for i in items]
    return "\n".join(rows)


__all__ = ["Item", "reproduce", "TASKS", "check_jobs", "summary_table", "REPRODUCES", "DIFFERS", "NOT_REPRODUCIBLE", "CONSISTENT", "INCONSISTENT", "CALIBRATED",
           "INDEPENDENT", "CONSISTENCY", "KINDS"]
