"""Running the report on every core: its items come from independent tasks (a few items each,
``Task``), run on one pool of worker processes; the tasks with large sweeps run in this process
and send their sweeps' chunks to that same pool (``sweep``), so no core waits for another's
long task and nothing starts a pool of its own. The items come back in the tasks' order, and
each is what a serial run (``jobs=1``) gives: every task and every sweep point is deterministic
(tests/test_reproduce.py).

The workers start from a fork server (``forkserver``): a fresh interpreter that has imported the
twin, numpy, scipy and matplotlib once (``PRELOAD``), forked for each worker, so nothing of this
process is inherited (its threads, numba's state) and no worker imports them again, as a spawned
one would; numba loads each rig's compiled kernels from its cache (``cache=True``) rather than
compiling them again in every worker.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Callable
from concurrent.futures import Executor, Future, ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from server.tools.reproduce.items import Item


@dataclass(frozen=True)
class Task:
    """Some of a rig's items, built by ``run(out, quick)`` (a module-level function, so that a
    worker process can import it). ``in_parent``: it runs its sweeps on the shared pool (``sweep``)
    rather than in one worker."""

    run: Callable[[Path, bool], list[Item]]
    in_parent: bool = False

    @property
    def name(self) -> str:
        return self.run.__name__


def cores() -> int:
    """The cores this process may run on (its affinity where the OS tells, else all)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def check_jobs(jobs: Any) -> int:
    """``jobs`` as the number of worker processes (None: every core).

    Raises:
        ValueError: not a whole number >= 1.
    """
    if jobs is None:
        return cores()
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise ValueError(f"jobs must be a whole number >= 1, got {jobs!r}")
    return jobs


PRELOAD = ["server.tools.reproduce", "twin.simulator", "twin.analysis", "twin.sweep", "scipy.signal", "matplotlib"]
"""What the fork server imports once for all the workers."""


def _context() -> Any:
    """The workers' start method: a fork server where the OS has one, else spawn."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(PRELOAD)
    return context


_pool: tuple[Executor, int] | None = None
"""The report's pool and its size, while ``run_tasks`` runs (in this process only; a worker has none)."""


def sweep(spec: Any) -> list[dict[str, Any]]:
    """A sweep's rows: on the report's pool where there is one, else in this process."""
    from server.tools.sweeps import run_sweep

    if _pool is None:
        return run_sweep(spec, workers=1)
    pool, workers = _pool
    return run_sweep(spec, workers=workers, executor=pool)


def _timed(task: Task, out: Path, quick: bool) -> list[Item]:
    """The task's items, each with the task's wall time (``Item.wall_s``)."""
    started = time.perf_counter()
    items = task.run(out, quick)
    wall = time.perf_counter() - started
    for item in items:
        item.wall_s, item.task = wall, task.name
    return items


def run_tasks(tasks: list[Task], out: Path, quick: bool, jobs: int) -> list[Item]:
    """Every task's items, in the tasks' order, on ``jobs`` processes (1: all in this one)."""
    global _pool
    if jobs == 1 or (len(tasks) == 1 and not tasks[0].in_parent):
        return [item for task in tasks for item in _timed(task, out, quick)]
    from server.tools import pool_worker_init
    from server.tools.sweeps import one_blas_thread_per_worker

    one_blas_thread_per_worker()  # before the fork server starts: it imports numpy
    with ProcessPoolExecutor(max_workers=jobs, initializer=pool_worker_init, mp_context=_context()) as pool:
        # The workers' tasks first, so that they start while the tasks in this process queue their sweeps behind them.
        futures: dict[int, Future] = {k: pool.submit(_timed, task, out, quick) for k, task in enumerate(tasks) if not task.in_parent}
        _pool = (pool, jobs)
        try:
            here = {k: _timed(task, out, quick) for k, task in enumerate(tasks) if task.in_parent}
        finally:
            _pool = None
        return [item for k in range(len(tasks)) for item in (here[k] if k in here else futures[k].result())]
