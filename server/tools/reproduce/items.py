"""What a reproduction is made of: an ``Item`` per table or figure, its verdict, and its figure."""

from __future__ import annotations

import csv
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

REPRODUCES, DIFFERS, NOT_REPRODUCIBLE = "reproduces", "differs", "not reproducible"


@dataclass
class Item:
    """One table or figure of a paper, as the twin gives it."""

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


def verdict_of(checks: list[tuple[float, float, float]]) -> str:
    return REPRODUCES if all(abs(t - p) <= r * abs(p) for t, p, r in checks) else DIFFERS


def save_figure(out: Path, name: str, draw: Callable[[Any], None], columns: dict[str, np.ndarray]) -> str:
    """A PNG (matplotlib, Agg) and the CSV of the data behind it; returns the PNG's name."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (out / "figures").mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    draw(ax)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(out / "figures" / f"{name}.png")
    plt.close(fig)
    with open(out / "figures" / f"{name}.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(list(columns))
        writer.writerows(np.column_stack([np.asarray(v, float) for v in columns.values()]).tolist())
    return f"figures/{name}.png"
