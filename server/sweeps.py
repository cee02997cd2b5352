"""Running a sweep (``twin.sweep``): every core of this machine by default (a process pool), or
a Dask distributed cluster (``scheduler="tcp://HOST:8786"``); the rows as CSV and, for a 2-D
grid, a heat map. The rows do not depend on where a point ran (``tests/test_sweep.py``)."""

from __future__ import annotations

import csv
import math
import os
import signal
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from twin.sweep import SweepSpec, run_point


def _worker_init() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle


def _run_chunk(base: dict[str, Any], points: list[dict[str, Any]], with_analysis: bool) -> list[dict[str, Any]]:
    return [run_point(base, p, with_analysis) for p in points]


def run_sweep(
    spec: SweepSpec,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[float], None] | None = None,
) -> list[dict[str, Any]]:
    """Every point of ``spec``, its rows in sweep order.

    Args:
        workers: local processes (default: every core); 1 runs in this process.
        scheduler: a Dask distributed scheduler's address: the points run on its workers.
        progress: called with the fraction done.
    """
    points = spec.settings_points()
    base = dict(spec.base)
    if scheduler:
        return _on_dask(scheduler, base, points, spec.analyze, progress)
    workers = workers or os.cpu_count() or 1
    if workers == 1 or len(points) == 1:
        rows = []
        for k, point in enumerate(points):
            rows.append(run_point(base, point, spec.analyze))
            if progress:
                progress((k + 1) / len(points))
        return rows
    # Chunks of points per task: a 2 s balls run takes ~2 ms, far below a task's overhead.
    size = max(1, min(64, math.ceil(len(points) / (workers * 8))))
    chunks = [points[i:i + size] for i in range(0, len(points), size)]
    rows_by_chunk: dict[int, list[dict[str, Any]]] = {}
    with ProcessPoolExecutor(max_workers=workers, initializer=_worker_init) as pool:
        futures = {pool.submit(_run_chunk, base, chunk, spec.analyze): k for k, chunk in enumerate(chunks)}
        done = 0
        for future in as_completed(futures):
            rows_by_chunk[futures[future]] = future.result()
            done += len(rows_by_chunk[futures[future]])
            if progress:
                progress(done / len(points))
    return [row for k in range(len(chunks)) for row in rows_by_chunk[k]]


def _on_dask(scheduler: str, base: dict[str, Any], points: list[dict[str, Any]], with_analysis: bool,
             progress: Callable[[float], None] | None) -> list[dict[str, Any]]:
    from distributed import Client
    from distributed import as_completed as dask_completed

    with Client(scheduler, set_as_default=False) as client:
        workers = max(1, len(client.scheduler_info().get("workers", {})))
        size = max(1, min(64, math.ceil(len(points) / (workers * 8))))
        chunks = [points[i:i + size] for i in range(0, len(points), size)]
        futures = client.map(_run_chunk, [base] * len(chunks), chunks, [with_analysis] * len(chunks), pure=False)
        index = {f.key: k for k, f in enumerate(futures)}
        rows_by_chunk: dict[int, list[dict[str, Any]]] = {}
        done = 0
        for future, rows in dask_completed(futures, with_results=True, loop=client.loop):
            rows_by_chunk[index[future.key]] = rows
            done += len(rows)
            if progress:
                progress(done / len(points))
    return [row for k in range(len(chunks)) for row in rows_by_chunk[k]]


def write_csv(rows: Sequence[dict[str, Any]], path: Path) -> None:
    """The rows as CSV, one column per key that any row has (the point's settings first)."""
    columns: list[str] = []
    for row in rows:
        columns += [k for k in row if k not in columns]
    with open(path, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns)
        writer.writeheader()
        for row in rows:
            writer.writerow({k: ("" if isinstance(v, float) and math.isnan(v) else v) for k, v in row.items()})


def heat_map(spec: SweepSpec, rows: Sequence[dict[str, Any]], metric: str, path: Path) -> None:
    """A 2-D grid's ``metric`` over its two axes as a PNG (matplotlib, no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    if len(spec.axes) != 2:
        raise ValueError("a heat map needs a grid of exactly two axes")
    (name_a, values_a), (name_b, values_b) = spec.axes
    grid = np.full((len(values_a), len(values_b)), np.nan)
    for k, row in enumerate(rows[: len(values_a) * len(values_b)]):
        value = row.get(metric, math.nan)
        grid[k // len(values_b), k % len(values_b)] = float(value) if value not in ("", None) else math.nan
    fig, ax = plt.subplots(figsize=(7, 5), dpi=120)
    mesh = ax.pcolormesh(values_b, values_a, grid, shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=ax, label=metric)
    ax.set_xlabel(name_b)
    ax.set_ylabel(name_a)
    ax.set_title(f"{spec.base['rig']}: {metric}")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
