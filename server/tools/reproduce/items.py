"""What a reproduction is made of: an ``Item`` per table or figure, its verdict, and its figure."""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

REPRODUCES, DIFFERS, NOT_REPRODUCIBLE = "reproduces", "differs", "not reproducible"
CONSISTENT, INCONSISTENT, CALIBRATED = "consistent", "inconsistent", "calibrated"

INDEPENDENT, CONSISTENCY = "independent", "consistency"
"""The kinds of check an item is:

- ``independent``: the paper's number against a twin number computed without using it; the only
  kind that may say ``reproduces`` (or ``differs``);
- ``consistency``: the twin against itself or against the paper's own formula (a simulation
  against eq. 3): ``consistent`` or ``inconsistent``;
- ``calibrated``: the twin's value was derived from this same paper number, so agreement proves
  nothing: ``calibrated`` (or ``differs``, if the calibration no longer holds); what the
  calibration predicts elsewhere is an item of its own.
"""
KINDS = (INDEPENDENT, CONSISTENCY, CALIBRATED)
VERDICT_WORDS = {INDEPENDENT: (REPRODUCES, DIFFERS), CONSISTENCY: (CONSISTENT, INCONSISTENT), CALIBRATED: (CALIBRATED, DIFFERS)}
"""Per kind, the verdict of an item whose checks hold, and of one whose checks do not."""


@dataclass
class Item:
    """One table or figure of a paper, as the twin gives it.

    ``verdict`` is given in the independent words (``reproduces``, ``differs``, ``not
    reproducible``); an item of another ``kind`` gets that kind's words (``VERDICT_WORDS``).
    """

    rig: str
    key: str
    title: str
    paper: str
    twin: str
    difference: str
    tolerance: str
    verdict: str
    reason: str = ""
    figure: str = ""
    checks: list[tuple[float, float, float]] = field(default_factory=list)
    """(twin value, paper value, relative tolerance) behind a ``reproduces`` verdict."""
    kind: str = INDEPENDENT
    data: dict[str, float] = field(default_factory=dict)
    """The numbers behind ``twin``'s text, by name (SI units, the unit in the name: ``_m``, ``_n_s_m``)."""
    wall_s: float = field(default=0.0, compare=False)
    """Seconds the task that built this item took (the items a task builds together share it):
    how the report's time divides, not part of the result (not compared)."""
    task: str = field(default="", compare=False)
    """The task that built it (``server.tools.reproduce.jobs``)."""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"{self.key}: kind {self.kind!r} is not one of {', '.join(KINDS)}")
        holds, fails = VERDICT_WORDS[self.kind]
        self.verdict = {REPRODUCES: holds, DIFFERS: fails}.get(self.verdict, self.verdict)


def verdict_of(checks: list[tuple[float, float, float]]) -> str:
    return REPRODUCES if all(abs(t - p) <= r * abs(p) for t, p, r in checks) else DIFFERS


def figure_labels(ax: Any) -> dict[str, Any]:
    """What one axes shows, as drawn: its axis labels, its legend's entries, and the points of
    each curve (a line in data coordinates; not markers alone, nor reference lines across the axes)."""
    legend = ax.get_legend()
    curves = [len(line.get_xdata()) for line in ax.get_lines()
              if line.get_linestyle() not in ("None", "", " ") and line.get_transform() == ax.transData
              and not str(line.get_label()).startswith("paper")]
    return {"xlabel": ax.get_xlabel(), "ylabel": ax.get_ylabel(), "legend": [t.get_text() for t in legend.get_texts()] if legend else [],
            "line_points": curves}


def save_figure(out: Path, name: str, draw: Callable[[Any], None], columns: dict[str, np.ndarray], panels: int = 1) -> str:
    """A PNG (matplotlib, Agg), the CSV of the data behind it and a JSON of what each axes shows
    (``figure_labels``); returns the PNG's name. ``panels`` > 1: that many plots stacked, and
    ``draw`` gets the list of their axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (out / "figures").mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(panels, 1, figsize=(7, 4 if panels == 1 else 1.9 * panels), dpi=110, squeeze=False)
    axes = list(axes[:, 0])
    draw(axes[0] if panels == 1 else axes)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "figures" / f"{name}.png")
    (out / "figures" / f"{name}.json").write_text(json.dumps({"axes": [figure_labels(ax) for ax in axes]}, indent=1))
    plt.close(fig)
    with open(out / "figures" / f"{name}.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(list(columns))
        writer.writerows(np.column_stack([np.asarray(v, float) for v in columns.values()]).tolist())
    return f"figures/{name}.png"
