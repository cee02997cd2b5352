"""Running a sweep (``twin.sweep``): every core of this machine by default (a process pool), or
a Dask distributed cluster (``scheduler="tcp://HOST:8786"``); the rows as CSV and, for a 2-D
grid, a heat map. The rows do not depend on where a point ran (``tests/test_sweep.py``)."""

from __future__ import annotations

import csv
import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import Executor, ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from server.tools import pool_worker_init, require_batch_extra
from twin.errors import ValidationError
from twin.sweep import SweepSpec, run_point

ONE_BLAS_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""The BLAS of a pool's workers: one thread each. The pool is the parallelism; a worker's BLAS
threads only wake and wait on the others' cores. Measured on a 2-core machine under load: a
balls sweep point's analysis spent 2 ms in ``expm`` of a 3 x 3 matrix with OpenBLAS's default
threads, 0.07 ms with one; the point as a whole 5.7 ms against 2.5 ms."""


def one_blas_thread_per_worker() -> None:
    """Before a pool starts its workers (spawned or from a fork server, they read the environment
    when they import numpy): one BLAS thread each, unless the user chose a number."""
    for name, value in ONE_BLAS_THREAD.items():
        os.environ.setdefault(name, value)


def _chunks(points: list[dict[str, Any]], workers: int) -> list[list[dict[str, Any]]]:
    """Points in tasks of up to 64, about 8 tasks per worker: a 2 s balls run takes ~1.5 ms (tests/bench/bench_sweep.py), far
    below a task's overhead, and small tasks keep the workers evenly busy to the end."""
    size = max(1, min(64, math.ceil(len(points) / (workers * 8))))
    return [points[i:i + size] for i in range(0, len(points), size)]


def _run_chunk(base: dict[str, Any], points: list[dict[str, Any]], with_analysis: bool) -> list[dict[str, Any]]:
    return [run_point(base, p, with_analysis) for p in points]


def run_sweep(
    spec: SweepSpec,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[float], None] | None = None,
    mp_context: Any = None,
    executor: Executor | None = None,
) -> list[dict[str, Any]]:
    """Every point of ``spec``, its rows in sweep order.

    Args:
        workers: local processes (default: every core); 1 runs in this process.
        scheduler: a Dask distributed scheduler's address: the points run on its workers.
        progress: called with the fraction done.
        mp_context: the pool's multiprocessing context (the service spawns: it has threads).
        executor: a pool already running (``workers`` of them) to run the chunks on, instead of
            one of this sweep's own: ``maglev-twin reproduce`` shares one pool between its items.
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
    chunks = _chunks(points, workers)
    if executor is not None:
        return _on_pool(executor, base, chunks, spec.analyze, progress)
    one_blas_thread_per_worker()
    with ProcessPoolExecutor(max_workers=workers, initializer=pool_worker_init, mp_context=mp_context) as pool:
        return _on_pool(pool, base, chunks, spec.analyze, progress)


def _on_pool(pool: Executor, base: dict[str, Any], chunks: list[list[dict[str, Any]]], with_analysis: bool,
             progress: Callable[[float], None] | None) -> list[dict[str, Any]]:
    """The chunks' rows, in chunk order, from ``pool``."""
    total = sum(len(chunk) for chunk in chunks)
    futures = {pool.submit(_run_chunk, base, chunk, with_analysis): k for k, chunk in enumerate(chunks)}
    rows_by_chunk: dict[int, list[dict[str, Any]]] = {}
    done = 0
    for future in as_completed(futures):
        rows_by_chunk[futures[future]] = future.result()
        done += len(rows_by_chunk[futures[future]])
        if progress:
            progress(done / total)
    return [row for k in range(len(chunks)) for row in rows_by_chunk[k]]


def _on_dask(scheduler: str, base: dict[str, Any], points: list[dict[str, Any]], with_analysis: bool,
             progress: Callable[[float], None] | None) -> list[dict[str, Any]]:
    require_batch_extra("distributed", "scheduler")
    from distributed import Client
    from distributed import as_completed as dask_completed

    with Client(scheduler, set_as_default=False) as client:
        chunks = _chunks(points, max(1, len(client.scheduler_info().get("workers", {}))))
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


def _axis_label(spec: SweepSpec, name: str) -> str:
    """``gains.k1 [A/m]``: a sweep axis with the unit of its setting in the sweep's rig and mode
    (the name alone where the catalog has no such setting, e.g. ``seed``)."""
    from twin.rigs import make_rig

    group, _, short = name.partition(".")
    info = make_rig(spec.base["rig"]).info
    mode = str(spec.base.get("settings", {}).get("mode") or info.modes[0].name)
    specs = {"params": info.params}.get(group) or ()
    found = info.setting_spec(mode, group, short) if group in ("setpoint", "gains") else next((s for s in specs if s.name == short), None)
    return f"{name} [{found.unit}]" if found is not None else name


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
    fig.colorbar(mesh, ax=ax, label=metric)  # a metric's name ends in its unit (settling_s, overshoot_m)
    ax.set_xlabel(_axis_label(spec, name_b))
    ax.set_ylabel(_axis_label(spec, name_a))
    ax.set_title(f"{spec.base['rig']}: {metric}")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


MAX_REST_POINTS = 20_000
"""The largest sweep ``POST /sweeps`` accepts (the CLI takes up to ``twin.sweep.MAX_POINTS``)."""
MAX_REST_SIMULATED_S = 40_000.0
"""The most simulated time one ``POST /sweeps`` may ask for, s (points x duration): twice the
balls' Fig. 7 map (10,000 runs of 2 s), about a minute on this project's 2-core machine; a
bigger study runs from the CLI, where it owns the machine, or on a cluster."""


class SweepManager:
    """``POST /sweeps``: sweeps run one at a time beside the live twin, on all cores but one
    (spawned workers: the service has threads), and their rows are kept for ``GET /sweeps/{id}``."""

    def __init__(self, max_stored: int = 4, workers: int | None = None) -> None:
        import threading

        self.max_stored = max_stored
        self.workers = workers or max(1, (os.cpu_count() or 2) - 1)
        self._lock = threading.Lock()
        self._items: dict[str, dict[str, Any]] = {}
        self._order: list[str] = []

    def submit(self, data: Any) -> dict[str, Any]:
        """Validate (errors name the field, at once) and start a sweep.

        Raises:
            ValidationError: the spec is invalid.
            ConflictError: a sweep is still running.
        """
        import multiprocessing
        import secrets
        import threading

        from twin.errors import ConflictError

        spec = SweepSpec.from_dict(data, max_points=MAX_REST_POINTS)
        simulated = spec.count * float(spec.base.get("duration_s", 0.0))
        if simulated > MAX_REST_SIMULATED_S:
            raise ValidationError("duration_s", f"{spec.count:,} runs of {spec.base['duration_s']:g} s is {simulated:,.0f} s of simulation; "
                                                f"POST /sweeps takes at most {MAX_REST_SIMULATED_S:,.0f} s (the CLI takes more)")
        with self._lock:
            if any(item["status"] == "running" for item in self._items.values()):
                raise ConflictError("sweeps", "a sweep is still running; retry when it is done")
            while len(self._order) >= self.max_stored:
                del self._items[self._order.pop(0)]
            item = {"id": secrets.token_hex(6), "status": "running", "total": spec.count, "done": 0.0, "rows": None, "error": None}
            self._items[item["id"]] = item
            self._order.append(item["id"])

        def progress(fraction: float) -> None:
            item["done"] = fraction

        def work() -> None:
            try:
                item["rows"] = run_sweep(spec, workers=self.workers, progress=progress, mp_context=multiprocessing.get_context("spawn"))
                item["status"], item["done"] = "done", 1.0
            except Exception as error:  # never a silent death: the sweep says why
                item["status"], item["error"] = "failed", repr(error)

        threading.Thread(target=work, name=f"sweep-{item['id']}", daemon=True).start()
        return self.summary(item["id"])

    def summary(self, sweep_id: str) -> dict[str, Any] | None:
        item = self._items.get(sweep_id)
        if item is None:
            return None
        out = {k: item[k] for k in ("id", "status", "total", "error")}
        out["progress"] = item["done"]
        if item["rows"] is not None:
            out["rows"] = [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()} for r in item["rows"]]
        return out

    def list(self) -> list[dict[str, Any]]:
        return [{k: self._items[i][k] for k in ("id", "status", "total")} for i in self._order]
