"""The dashboard's cost at 1x: CPU of the service process (and of its dashboard threads) with
0, 1 and 3 connected browsers (Debian's chromium, headless), the plot refresh rate each browser
sees, and the live twin's real-time factor meanwhile. Goals: real-time factor >= 0.98 with three
clients (issue 4); service CPU at most 1.5x that of the issue-4 dashboard, which measured 11.9 %
(1 browser) and 15.4 % (3 browsers) of a core (issue 8).

Threads are told apart by name (/proc/<pid>/task/*/comm): ``maglev-runtime-*`` is the twin,
``maglev-dashboard`` the scene/plot updater; viser's websocket server runs on its own threads.
"""

from __future__ import annotations

import inspect
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))
from tests.browser import open_dashboard  # noqa: E402
from tests.conftest import CHROMIUM, CHROMIUM_ARGS  # noqa: E402
from tests.service import ServiceProcess, thread_cpu  # noqa: E402
from web.dashboard import Dashboard  # noqa: E402

WINDOW_S = float(os.environ.get("BENCH_WINDOW_S", 20.0))


PLOT_HZ = inspect.signature(Dashboard).parameters["plot_hz"].default
BEFORE = {"1 browser": 0.119, "3 browsers": 0.154}
"""Service CPU (share of one core) of the issue-4 dashboard, as measured then."""

REFRESH_JS = """async (seconds) => {
    const charts = () => Object.values(window.__viserTestpoints?.uplots || {});
    let last = charts()[0]?.chart.data[0], changes = 0;
    const t0 = performance.now();
    while (performance.now() - t0 < seconds * 1000) {
        await new Promise(r => setTimeout(r, 10));
        const now = charts()[0]?.chart.data[0];
        if (now !== last) { changes++; last = now; }
    }
    return changes / seconds;
}"""


def refresh_hz(pages: list, seconds: float = 3.0) -> list[float]:
    """Plot updates per second each page draws (its first chart's data replaced)."""
    return [page.evaluate(REFRESH_JS, seconds) for page in pages]


READY_LABEL = {"balls": "z1 [mm]", "lamstf": "theta_y [mrad]", "angstrom": "x [nm]"}
"""A control each rig's dashboard shows once its panel is built (tests/test_dashboard*.py)."""


def measure_window(svc: ServiceProcess, label: str, pages: list | None = None, compare: bool = True) -> dict:
    """One window of WINDOW_S with ``pages`` connected: prints it and returns its CPU shares
    (of one core), real-time factor and each page's plot refresh rate. ``compare``: print the
    ratio to the issue-4 dashboard (measured on balls)."""
    pid = svc.process.pid
    before, status0, t0 = thread_cpu(pid), svc.get("/twin"), time.time()
    time.sleep(WINDOW_S)
    after, status1, t1 = thread_cpu(pid), svc.get("/twin"), time.time()
    wall = t1 - t0
    share = {name: (after.get(name, 0.0) - before.get(name, 0.0)) / wall for name in after}
    total = sum(share.values())
    dashboard = sum(v for k, v in share.items() if k.startswith("maglev-dash"))
    runtime = sum(v for k, v in share.items() if k.startswith("maglev-runti"))
    rtf = (status1["sim_time_s"] - status0["sim_time_s"]) / wall
    print(f"[{label}] service process CPU {total:.1%} of one core; dashboard updater {dashboard:.1%}, "
          f"twin runtime {runtime:.1%}, other threads (viser websockets, uvicorn, zenoh) {total - dashboard - runtime:.1%}; "
          f"real-time factor {rtf:.4f} (goal >= 0.98: {'met' if rtf >= 0.98 else 'NOT met'})")
    if compare and label in BEFORE:
        ratio = total / BEFORE[label]
        print(f"[{label}] vs the issue-4 dashboard ({BEFORE[label]:.1%}): {ratio:.2f}x (goal <= 1.5x: {'met' if ratio <= 1.5 else 'NOT met'})")
    rates = []
    if pages:
        rates = refresh_hz(pages)
        print(f"[{label}] plot refresh seen by each browser: {', '.join(f'{r:.1f} Hz' for r in rates)} "
              f"(the service sends {PLOT_HZ:g} Hz; headless chromium draws the 3D view in software on the same cores)")
    return {"wall_s": wall, "service_cpu": total, "dashboard_cpu": dashboard, "runtime_cpu": runtime, "rtf": rtf, "refresh_hz": rates}


def measure(rig: str = "balls") -> dict:
    """Prints what the benchmark measures and returns it: ``{"rig", "windows": {"0 browsers",
    "1 browser", "3 browsers": measure_window's dict}, "first_client_cpu" (1 browser minus 0, share
    of one core), "per_client_cpu" (3 browsers minus 0, over 3)}``, service process CPU."""
    from playwright.sync_api import sync_playwright

    assert os.path.exists(CHROMIUM)
    args = () if rig == "balls" else ("--rig", rig)
    windows = {}
    with ServiceProcess(*args, twin_id="dashbench", dashboard=True) as svc, sync_playwright() as p:
        time.sleep(2.0)
        compare = rig == "balls"
        windows["0 browsers"] = measure_window(svc, "0 browsers", compare=compare)
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        pages = [open_dashboard(browser, svc.viser_url, ready_label=READY_LABEL[rig])]
        windows["1 browser"] = measure_window(svc, "1 browser", pages, compare)
        pages += [open_dashboard(browser, svc.viser_url, ready_label=READY_LABEL[rig]) for _ in range(2)]
        windows["3 browsers"] = measure_window(svc, "3 browsers", pages, compare)
        for page in pages:
            page.close()
        browser.close()
    idle = windows["0 browsers"]["service_cpu"]
    return {
        "rig": rig, "windows": windows, "first_client_cpu": windows["1 browser"]["service_cpu"] - idle,
        "per_client_cpu": (windows["3 browsers"]["service_cpu"] - idle) / 3,
    }


def main() -> None:
    measure(sys.argv[1] if len(sys.argv) > 1 else "balls")


if __name__ == "__main__":
    main()
