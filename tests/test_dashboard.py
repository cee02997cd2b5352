"""The dashboard in Debian's chromium driven by Playwright against one ``maglev-twin serve``
(its modes on every rig: tests/test_dashboard_modes.py; other rigs and typing:
tests/test_dashboard_rigs.py; the scenes' pure part: tests/test_scenes.py)."""

from __future__ import annotations

import functools
import re
import time
from pathlib import Path

import numpy as np
import pytest

from tests.browser import (
    PLOT_TABS,
    SLOW_PAGE,
    WAIT_MS,
    WAIT_S,
    canvas_busy_fraction,
    dashboard_page,
    gui_row,
    plot_state,
    plots_filled,
    restore_defaults,
    save_screenshot,
    screenshot_plot_tabs,
    show_tab,
    wait_until,
)


@pytest.fixture(scope="module")
def dash_service():
    """One ``maglev-twin serve`` with its dashboard for the module; tests take it as ``served``."""
    from tests.service import ServiceProcess

    with ServiceProcess(twin_id="dash", dashboard=True) as svc:
        yield svc.wait_ready(WAIT_S)


@pytest.fixture
def served(dash_service):
    """The module's service, returned to the catalog's defaults before the test and again after it
    (whatever the test did or left: mode, settings, injections, a fault, a pause, the speed)."""
    restore_defaults(dash_service)
    yield dash_service
    restore_defaults(dash_service)


def test_plots_fill_on_every_load_of_a_throttled_browser_on_a_busy_machine(browser, served):
    """Two loads in a row with a busy process beside the service, the first with the page's CPU
    slowed ``SLOW_PAGE`` times (Chrome DevTools): every plot shows data within seconds of each load (every tab on
    the throttled load; the deadline is ``WAIT_S``, the time taken is in the failure), no console
    errors. (Ten loads took 175-205 s of CI's 15 minutes on a 2-core machine, five 100 s, three
    55-81 s.)"""
    import subprocess
    import sys

    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    failures = []
    try:
        for load in range(2):
            errors: list[str] = []
            started = time.monotonic()
            throttled = load == 0
            with dashboard_page(browser, served.viser_url, throttle=SLOW_PAGE if throttled else 1.0, errors=errors) as page:
                # Every tab on the first and the last load; the first tab on the others.
                for tab in PLOT_TABS if throttled else PLOT_TABS[:1]:
                    show_tab(page, tab)
                    if not wait_until(functools.partial(plots_filled, page), WAIT_S):
                        failures.append((load, tab, f"{time.monotonic() - started:.1f} s after load", plot_state(page)))
                sim_t = served.get("/twin")["sim_time_s"]
                if errors:
                    failures.append((load, "console", errors[:3]))
            assert sim_t > 0
    finally:
        busy.kill()
        busy.wait()
    assert not failures, failures


def test_dashboard_in_chromium_shows_panel_and_scene_and_follows_both_ways(browser, served):
    from playwright.sync_api import expect

    with dashboard_page(browser, served.viser_url) as page:
        assert wait_until(lambda: canvas_busy_fraction(page) > 0.005, WAIT_S), "the 3D canvas looks blank"
        expect(page.get_by_text(re.compile(r"real-time factor"))).to_be_visible(timeout=WAIT_MS)
        # REST -> GUI: a gain changed over REST shows in its field.
        assert served.request("PATCH", "/twin/gains", {"k1": 100})[0] == 200
        expect(page.get_by_label("k1 [A/m]", exact=True)).to_have_value(re.compile(r"^100(\.0*)?$"), timeout=WAIT_MS)
        # The event list shows the command in display units.
        assert served.request("PUT", "/twin/setpoint", {"z1": 0.0176})[0] == 200
        expect(page.get_by_text("setpoint z1 = 17.600 mm")).to_be_visible(timeout=WAIT_MS)
        # A second browser is in step with the first.
        with dashboard_page(browser, served.viser_url) as other:
            expect(other.get_by_label("z1 [mm]", exact=True)).to_have_value(re.compile(r"^17\.6$"), timeout=WAIT_MS)
        screenshot_plot_tabs(page, "balls-single")


def test_a_fault_shows_in_colour_and_as_a_notification_and_reset_clears_it(browser, served):
    from playwright.sync_api import expect

    with dashboard_page(browser, served.viser_url) as page:
        assert served.request("POST", "/twin/disturbance", {"force/pm": 0.05, "duration_s": 0.2})[0] == 200
        assert wait_until(lambda: "pm_dropped" in served.get("/twin")["faults"], WAIT_S)
        expect(page.get_by_text(re.compile(r"^FAULT: "))).to_be_visible(timeout=WAIT_MS)
        expect(page.get_by_text(re.compile(r"^Fault: pm_dropped"))).to_be_visible(timeout=WAIT_MS)  # the notification
        expect(page.get_by_text(re.compile(r"FAULT pm_dropped"))).to_be_visible(timeout=WAIT_MS)  # the event list
        save_screenshot(page, "dashboard-fault.png")
        page.get_by_role("button", name="Reset twin").click()
        assert wait_until(lambda: not served.get("/twin")["faults"], WAIT_S)
        expect(page.get_by_text("fault: none")).to_be_visible(timeout=WAIT_MS)
        expect(page.get_by_text(re.compile(r"^Fault: pm_dropped"))).to_have_count(0, timeout=WAIT_MS)


def test_dashboard_mode_switch_shows_the_modes_controls_and_plots(browser, served):
    from playwright.sync_api import expect

    errors: list[str] = []
    with dashboard_page(browser, served.viser_url, errors=errors) as page:
        assert served.request("PUT", "/twin/mode", {"mode": "indirect"})[0] == 200
        expect(page.get_by_label("z2 [mm]", exact=True)).to_be_visible(timeout=WAIT_MS)
        expect(page.get_by_label("k4 [A s/m]", exact=True)).to_be_visible(timeout=WAIT_MS)
        expect(page.get_by_label("z1 [mm]", exact=True)).to_be_disabled(timeout=WAIT_MS)  # derived from z2
        assert wait_until(lambda: len(plot_state(page)) == 2 and plots_filled(page, 2), WAIT_S), plot_state(page)  # z1 and z2
        screenshot_plot_tabs(page, "balls-indirect")
        # Pause from the GUI, the twin pauses; Step advances exactly one tick.
        page.get_by_role("button", name="Pause").click()
        assert wait_until(lambda: not served.get("/twin")["running"], WAIT_S)
        tick = served.get("/twin")["tick"]
        page.get_by_role("button", name="Step").click()
        assert wait_until(lambda: served.get("/twin")["tick"] == tick + 1, WAIT_S)
        page.get_by_role("button", name="Resume").click()
        assert wait_until(lambda: served.get("/twin")["running"], WAIT_S)
        # Step while running is refused by the runtime: the panel says why.
        page.get_by_role("button", name="Step").click()
        expect(page.get_by_text(re.compile(r"Refused.*running"))).to_be_visible(timeout=WAIT_MS)
        assert served.request("PUT", "/twin/mode", {"mode": "single"})[0] == 200
        expect(page.get_by_label("z2 [mm]", exact=True)).to_be_hidden(timeout=WAIT_MS)
    assert not errors, errors


def downloaded_times(page) -> tuple[str, np.ndarray]:
    """*Download plotted window (CSV)*: its header and the simulated times of its rows, s."""
    with page.expect_download(timeout=WAIT_MS) as caught:
        page.get_by_role("button", name="Download plotted window (CSV)").click()
    text = Path(caught.value.path()).read_text()
    header, *rows = [line for line in text.strip().splitlines() if not line.startswith("#")]
    return header, np.array([float(r.split(",")[1]) for r in rows])


def test_the_download_button_saves_the_plotted_window_as_csv_with_units(browser, served):
    # the window is full once the twin has run 5 s (a service just started, or slowed by the load, has not)
    assert wait_until(lambda: served.get("/twin")["sim_time_s"] > 5.5, WAIT_S), served.get("/twin")
    with dashboard_page(browser, served.viser_url) as page:
        header, t = downloaded_times(page)
        assert header.startswith("seq,t [s],position/z1 [m]") and "current/coil [A]" in header
        assert 4.0 < t[-1] - t[0] <= 5.0 and np.all(np.diff(t) > 0)  # the 5 s window, every sample


def test_the_timeline_looks_back_past_the_samples_the_dashboard_holds(browser, served):
    """70 s of simulated time run (at 20x); looked back 65 s, beyond the 60 s the dashboard
    holds, the plotted window is rebuilt by the twin from its history: 5 s of samples ending at
    the time shown, every tick."""
    from playwright.sync_api import expect

    assert served.request("PUT", "/twin/run", {"speed": 20.0})[0] == 200
    assert wait_until(lambda: served.get("/twin")["sim_time_s"] > 72.0, WAIT_S)
    assert served.request("PUT", "/twin/run", {"speed": 1.0})[0] == 200
    with dashboard_page(browser, served.viser_url) as page:
        look_back = go_live(page)
        assert wait_until(lambda: float(gui_row(page, "Look back [s]").locator("[role=slider]").get_attribute("aria-valuemin")) <= -70, WAIT_S)
        look_back.fill("-65")
        look_back.press("Enter")
        caption = page.get_by_text(re.compile(r"^showing t = [\d.]+ s \(-\d+\.\d s; the twin runs on\)$"))
        expect(caption).to_be_visible(timeout=WAIT_MS)
        held_at = float(re.search(r"t = ([\d.]+) s", caption.inner_text()).group(1))
        _, t = downloaded_times(page)
        assert t[-1] == pytest.approx(held_at, abs=1.5e-3) and len(t) == 5000 and np.all(np.diff(t) > 0), (held_at, t[0], t[-1], len(t))
        go_live(page)


def test_the_remote_link_reaches_the_twin_over_rest_and_zenoh(served):
    from twin import ConflictError, ValidationError
    from web.link import RemoteLink

    link = RemoteLink(served.api.removesuffix("/api"), [served.zenoh_endpoint])
    try:
        assert link.twin_id == "dash" and link.rig_info()["name"] == "balls"
        assert wait_until(lambda: len(link.samples(1.0)) > 500, WAIT_S)  # samples arrive over zenoh
        block = link.samples(1.0)
        assert np.all(np.diff(block.t_s) > 0) and "position/z1" in block.channels and block.seq > 0
        count, _ = link.events_since(0)
        link.command("setpoint", {"z1": 0.0176})
        assert wait_until(lambda: served.get("/twin/state")["settings"]["setpoint.z1"] == 0.0176, WAIT_S)
        assert wait_until(lambda: any(e["kind"] == "setpoint" for e in link.events_since(count)[1]), WAIT_S)  # events too
        with pytest.raises(ValidationError) as caught:
            link.command("gains", {"k1": float("inf")})
        assert caught.value.field == "gains.k1"
        with pytest.raises(ConflictError) as caught:
            link.command("setpoint", {"z2": 0.035})
        assert caught.value.field == "setpoint.z2"
        link.command("inject", {"coil_open": False})  # PATCH /api/twin/inject
        with pytest.raises(ValidationError) as caught:
            link.command("inject", {"coil_9_open": True})
        assert caught.value.field == "inject.coil_9_open"
    finally:
        link.close()


def test_the_dashboard_command_serves_a_remote_twin_and_stops_on_ctrl_c(served):
    import signal
    import subprocess
    import sys
    import urllib.request

    from tests.service import free_port

    port = free_port()
    process = subprocess.Popen(
        [sys.executable, "-m", "server", "dashboard", "--connect", served.zenoh_endpoint, "--api", served.api, "--viser-port", str(port)],
        stderr=subprocess.PIPE, text=True,
    )
    try:
        def page_served() -> bool:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2) as response:
                    return response.status == 200
            except OSError:
                return False

        assert wait_until(page_served, WAIT_S)
    finally:
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=60)
    assert process.returncode == 0, stderr
    assert f"http://127.0.0.1:{port}/" in stderr and "twin 'dash'" in stderr


def go_live(page):
    """The timeline back to live (its state is the dashboard's, shared by every browser and test);
    returns the *Look back* box."""
    from playwright.sync_api import expect

    look_back = gui_row(page, "Look back [s]").locator("input").last
    look_back.fill("0")
    look_back.press("Enter")
    expect(page.get_by_role("emphasis").filter(has_text=re.compile(r"^live$"))).to_be_visible(timeout=WAIT_MS)
    return look_back


SERIES_JS = """() => Object.values(window.__viserTestpoints?.uplots || {}).flatMap(({chart}) => chart.series.slice(1).map(s => s.label))"""


def test_the_timeline_looks_back_branches_overlays_the_branch_and_rewinds(browser, served):
    """Looked back 2 s, the view says so while the twin runs on; a what-if typed there runs as a
    branch, and overlaid its dashed traces are named by what it changed, its metrics beside the
    live run's; *Rewind here* puts the twin back, paused, and the plots go on from there."""
    from playwright.sync_api import expect

    errors: list[str] = []
    with dashboard_page(browser, served.viser_url, errors=errors) as page:
        assert wait_until(lambda: served.get("/twin")["sim_time_s"] > 4.0, WAIT_S)
        look_back = go_live(page)
        typed_at = served.get("/twin")["sim_time_s"]
        look_back.fill("-2")
        look_back.press("Enter")
        # held there: how far back it is grows as the twin runs on (a slow page shows it later, further back)
        caption = page.get_by_text(re.compile(r"^showing t = [\d.]+ s \(-\d+\.\d s; the twin runs on\)$"))
        expect(caption).to_be_visible(timeout=WAIT_MS)

        def held() -> float:
            return float(re.search(r"t = ([\d.]+) s", caption.inner_text()).group(1))

        first_held = held()
        assert typed_at - 2.1 < first_held  # 2 s before the newest sample when it was typed (the dashboard a frame behind the twin)
        tick = served.get("/twin")["tick"]
        assert wait_until(lambda: served.get("/twin")["tick"] > tick + 100, WAIT_S)  # the twin runs on meanwhile
        _, t = downloaded_times(page)  # what the plots show: the window up to the time held, not the twin's now
        assert held() == first_held and t[-1] == pytest.approx(first_held, abs=1.5e-3) and served.get("/twin")["sim_time_s"] > t[-1] + 2.0

        gui_row(page, "Branch settings").locator("input").fill("gains.k1=90")  # (viser's text input is not tied to its label)
        page.get_by_label("Branch duration [s]", exact=True).fill("3")
        page.get_by_role("button", name="Branch from here").click()
        expect(page.get_by_text(re.compile(r"^Branch \w+ runs from t = "))).to_be_visible(timeout=WAIT_MS)
        assert wait_until(lambda: [b for b in served.get("/twin/branches") if b["status"] == "done"], WAIT_S), served.get("/twin/branches")
        (branch,) = served.get("/twin/branches")
        assert branch["branch"]["settings"] == {"gains.k1": 90.0} and branch["kind"] == "branch"
        look_back.fill("0")
        look_back.press("Enter")
        expect(page.get_by_role("emphasis").filter(has_text=re.compile(r"^live$"))).to_be_visible(timeout=WAIT_MS)
        end_s = branch["branch"]["from_t_s"] + branch["branch"]["duration_s"]
        assert wait_until(lambda: served.get("/twin")["sim_time_s"] > end_s + 5.5, WAIT_S)  # the 5 s window has left the branch (as on a slow machine)
        overlay = page.get_by_role("combobox", name="Overlay branch", exact=True)
        overlay.click()
        page.get_by_role("option").filter(has_text="gains.k1=90").click()
        # Picked, it is on the plots: the view looks back to its end if the live window has left it meanwhile.
        assert wait_until(lambda: "position/z1 \u2387 gains.k1=90" in page.evaluate(SERIES_JS), WAIT_S), (page.evaluate(SERIES_JS), branch)
        expect(page.get_by_text(re.compile(r"^gains\.k1=90 from t = "))).to_be_visible(timeout=WAIT_MS)
        expect(page.get_by_text("error/z1 RMS [m]", exact=True)).to_be_visible(timeout=WAIT_MS)
        expect(page.get_by_text("z1 settling [s]", exact=True)).to_be_visible(timeout=WAIT_MS)
        save_screenshot(page, "dashboard-branch-overlay.png")

        expect(caption).to_be_visible(timeout=WAIT_MS)  # held at the branch's end, where picking it looked back to
        at_branch_end = held()
        look_back.fill("-1")
        look_back.press("Enter")
        assert wait_until(lambda: held() != at_branch_end, WAIT_S)
        held_at = held()  # 1 s before the newest sample when typed, and held there while the twin runs on
        page.get_by_role("button", name="Rewind here").click()
        expect(page.get_by_text(re.compile(r"^Rewound to t = [\d.]+ s \(paused\)"))).to_be_visible(timeout=WAIT_MS)
        status = served.get("/twin")
        left = next(b for b in served.get("/twin/branches") if b["kind"] == "rewound")["branch"]
        assert not status["running"] and status["tick"] == left["from_tick"]
        assert left["from_t_s"] == pytest.approx(held_at, abs=1.5e-3) and left["to_tick"] - left["from_tick"] >= 1000, left
        expect(page.get_by_role("emphasis").filter(has_text=re.compile(r"^live$"))).to_be_visible(timeout=WAIT_MS)  # the view follows the twin again
        expect(page.get_by_text(re.compile(r"^rewound from [\d.]+ s to [\d.]+ s \(the later timeline kept as branch b-"))).to_be_visible(timeout=WAIT_MS)
        _, t = downloaded_times(page)  # the plots stop at the branch point, the samples before it kept: no line back in time
        assert t[-1] == pytest.approx(left["from_tick"] / 1000 - 0.001) and np.all(np.diff(t) > 0) and t[-1] - t[0] > 2.0
    assert not errors, errors
