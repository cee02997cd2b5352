import os

import pytest

from twin import Simulator, make_rig

QUIET = {"params.sensor_noise": False}


def pytest_configure(config: pytest.Config) -> None:
    """Under pytest-xdist (``make test``), compile every rig's kernels once, here in the controller
    before the workers start: each worker and each service a test starts then loads them from
    numba's cache instead of compiling them again side by side (on a fresh clone that is minutes
    of both cores)."""
    if hasattr(config, "workerinput") or not getattr(config.option, "numprocesses", None):
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from twin.rigs import RIGS

    # One process per rig, side by side: 15 s of compiling one after the other on a fresh clone,
    # while the other core idled.
    with ProcessPoolExecutor(min(len(RIGS), os.cpu_count() or 1), mp_context=multiprocessing.get_context("spawn")) as pool:
        list(pool.map(_warm_up, RIGS))


def _warm_up(rig: str) -> None:
    make_rig(rig).warm_up()


LONGEST_FIRST = (
    "test_dashboard_modes.py", "test_service.py", "test_dashboard_rigs.py", "test_dashboard.py", "test_dashboard_network.py",
    "test_load.py", "test_network.py", "test_external.py", "test_logger.py", "test_time_travel.py", "test_scenes.py",
    "test_state_feedback.py", "test_api_fuzz.py", "test_replay.py", "test_fit.py",
)
"""The files that take longest (1-3 minutes each beside the others, ``--durations``), in that order.
pytest-xdist hands each worker whole files (``--dist loadfile``) in the order collected: the
longest go first, so that none is left to start near the end while the other workers idle."""


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The files of ``LONGEST_FIRST`` first, in its order, the rest after them as collected."""
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: each file's own order kept


@pytest.fixture
def quiet_sim():
    """Factory: a balls simulator without sensor noise and with extra settings."""

    def make(**settings):
        merged = {**QUIET, **{k.replace("__", "."): v for k, v in settings.items()}}
        return Simulator(make_rig("balls"), settings=merged)

    return make


CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]


@pytest.fixture(scope="module")
def browser():
    """Debian's chromium, headless, driven by Playwright (one per test module)."""
    playwright_api = pytest.importorskip("playwright.sync_api")
    assert os.path.exists(CHROMIUM), "Debian chromium is required (make test installs it)"
    with playwright_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()
