"""The dashboard in Debian's chromium driven by Playwright against ``maglev-twin serve``
(the scenes' pure part is tested in tests/test_scenes.py)."""

from __future__ import annotations

import contextlib
import functools
import io
import math
import os
import re
import time
from pathlib import Path

import numpy as np
import pytest

ARTIFACTS = Path(__file__).resolve().parent.parent / "test-artifacts"


# --------------------------------------------------------------------------- in a real browser
VIEWPORT = {"width": 1440, "height": 900}
PLOT_TABS = ("Positions", "Errors", "Currents", "Gaps")
WAIT_S = 120.0
"""Deadline of a wait for a condition that a quiet machine meets in 1-5 s: a loaded one (load 8 on
2 cores, a page rendering its 3D scene in software) takes many times longer. A failure detector,
not a pacing tool: every wait ends as soon as its condition holds."""
WAIT_MS = int(WAIT_S * 1000)
SHOT = {"timeout": WAIT_MS, "animations": "disabled", "caret": "hide"}
"""Screenshot options: a screenshot waits for fonts and a fresh frame, slow on a loaded machine."""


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


def default_settings(catalog: dict) -> list[dict]:
    """PATCH /twin/settings bodies that put every setting of a rig (``GET /rigs`` entry) back to
    its catalog default: one per group of modes that share their settings, in one of its modes,
    the default mode's last, with the params and the injections (derived settings are the rig's)."""

    def values(mode: dict) -> dict:
        return {f"{group}.{s['name']}": s["default"] for group, key in (("setpoint", "setpoints"), ("gains", "gains"))
                for s in mode[key] if not s["derived"]}

    default = catalog["default_mode"]
    groups: dict[str, list[dict]] = {}
    for mode in catalog["modes"]:
        groups.setdefault(mode["shares"] or mode["name"], []).append(mode)
    bodies = []
    for key, members in groups.items():
        names = [m["name"] for m in members]
        mode = next(m for m in members if m["name"] == key)
        if default not in names and values(mode):
            bodies.append({"mode": mode["name"], **values(mode)})
    last = {"mode": default, **values(next(m for m in catalog["modes"] if m["name"] == default))}
    last.update({f"params.{p['name']}": p["default"] for p in catalog["params"]})
    last.update({f"inject.{i['name']}": i["default"] for i in catalog["injections"]})
    return [*bodies, last]


def restore_defaults(svc, rig: str = "balls", headers: dict[str, str] | None = None) -> None:
    """Put the twin of ``svc`` (a ``ServiceProcess``) back as it starts: rig ``rig``, its default
    mode and every setting at its catalog default, injections off, reset, running at speed 1; then
    wait until its status shows that and its tick advances. ``headers``: for a twin that wants a token."""

    def call(method: str, path: str, body: dict | None = None) -> None:
        status, answer = svc.request(method, path, body, headers=headers)
        assert status == 200, (method, path, body, status, answer)

    if svc.get("/twin")["rig"] != rig:
        call("PUT", "/twin/rig", {"rig": rig})
    catalog = next(c for c in svc.get("/rigs") if c["name"] == rig)
    bodies = default_settings(catalog)
    for body in bodies:
        call("PATCH", "/twin/settings", body)
    call("POST", "/twin/reset")  # the params take effect, a latched fault clears
    call("PUT", "/twin/run", {"running": True, "speed": 1.0})
    expected = bodies[-1]

    def restored() -> bool:
        status, state = svc.get("/twin"), svc.get("/twin/state")
        settings = state["settings"]
        return (status["rig"] == rig and status["running"] and status["speed"] == 1.0 and not status["faults"] and not state["pending_params"]
                and all(k in settings and _same(settings[k], v) for k, v in expected.items()))

    assert wait_until(restored, WAIT_S), (svc.get("/twin"), svc.get("/twin/state"))
    tick = svc.get("/twin")["tick"]
    assert wait_until(lambda: svc.get("/twin")["tick"] > tick, WAIT_S), svc.get("/twin")


def _same(value, expected) -> bool:
    """A setting as read back equals the one sent (numbers to rounding; names and switches exactly)."""
    if isinstance(expected, (str, bool)) or isinstance(value, (str, bool)):
        return value == expected
    return value == pytest.approx(expected)


def open_dashboard(browser, url, *, throttle: float = 1.0, errors: list | None = None, ready_label: str = "z1 [mm]"):
    """A new page on the dashboard, once its controls are there (closed again if they do not
    come). ``throttle``: CPU slow-down of the page (Chrome DevTools); ``errors``: collects the
    console's errors. Tests open it with ``dashboard_page``, which closes it whatever happens."""
    from playwright.sync_api import expect

    page = browser.new_page(viewport=VIEWPORT, device_scale_factor=float(os.environ.get("DSF", "1")))
    try:
        page.set_default_timeout(WAIT_MS)  # a loaded machine (CI, several browsers) makes a page slow, not wrong
        if errors is not None:
            page.on("console", lambda message: errors.append(message.text) if message.type == "error" else None)
            page.on("pageerror", lambda error: errors.append(str(error)))
        if throttle > 1.0:
            page.context.new_cdp_session(page).send("Emulation.setCPUThrottlingRate", {"rate": throttle})
        page.goto(url)
        expect(page.get_by_text("Connected", exact=True)).to_be_visible(timeout=WAIT_MS)
        expect(page.get_by_label(ready_label, exact=True)).to_be_visible(timeout=WAIT_MS)
    except BaseException:
        page.close()
        raise
    return page


@contextlib.contextmanager
def dashboard_page(browser, url, **options):
    """``open_dashboard``'s page, closed when the block ends, failed or not: a failed test's page
    does not go on rendering (in software) beside the next test's."""
    page = open_dashboard(browser, url, **options)
    try:
        yield page
    finally:
        page.close()


@contextlib.contextmanager
def blank_page(browser, **options):
    """``browser.new_page(**options)`` with the generous default timeout, closed when the block ends."""
    page = browser.new_page(**options)
    try:
        page.set_default_timeout(WAIT_MS)
        yield page
    finally:
        page.close()


def save_screenshot(page, name: str) -> None:
    """The page as test-artifacts/<name> (taken once the test's condition holds)."""
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / name), **SHOT)


def element_png(page, locator) -> bytes:
    """A PNG of what ``locator`` shows: the page's pixels in its box. (``Locator.screenshot``
    first waits for the element to keep its box for two animation frames, which take seconds each
    on a loaded machine while the 3D scene renders in software: the likely cause of issue 23's
    "Locator.screenshot: Timeout 55589 ms".)"""
    box = locator.bounding_box(timeout=WAIT_MS)
    assert box is not None and box["width"] > 0 and box["height"] > 0, box
    return page.screenshot(clip=box, **SHOT)


PLOT_STATE_JS = """() => Object.values(window.__viserTestpoints?.uplots || {}).map(({chart}) => {
    const d = chart.data, n = d[0].length;
    let finite = 0;
    for (let s = 1; s < d.length; s++) for (let i = 0; i < n; i++) if (Number.isFinite(d[s][i])) finite++;
    return {title: chart.root.querySelector('.u-title')?.textContent || '', n, finite,
            xmin: chart.scales.x.min, xmax: chart.scales.x.max};
})"""


def plot_state(page) -> list[dict]:
    """Every uPlot chart mounted in the page: its title, points, finite values and x range."""
    return page.evaluate(PLOT_STATE_JS)


def plots_filled(page, minimum: int = 1) -> bool:
    state = plot_state(page)
    return len(state) >= minimum and all(p["n"] > 10 and p["finite"] > 10 for p in state)


def gui_row(page, label):
    return page.locator("div.mantine-Flex-root").filter(has=page.locator("label", has_text=re.compile(f"^{re.escape(label)}$"))).last


def canvas_busy_fraction(page) -> float:
    from PIL import Image

    png = element_png(page, page.locator("canvas").first)
    image = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    return float((np.abs(image - image[0, 0]).sum(axis=2) > 30).mean())


def wait_until(predicate, timeout=10.0):
    """Whether ``predicate()`` comes true within ``timeout`` s (polled every 50 ms)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


@contextlib.contextmanager
def live_dashboard(rig: str, twin_id: str, **options):
    """A live runtime on ``rig`` with its dashboard in this process, on a free port; both stopped
    afterwards; ``options`` for the ``Dashboard`` (its scene lit plainly unless ``light_scene=False``:
    ``tests.service.ServiceProcess`` says why). Yields (runtime, dashboard)."""
    from server.live.link import LocalLink
    from server.live.runtime import Runtime
    from tests.service import free_port
    from web.dashboard import Dashboard

    runtime = Runtime(rig, twin_id=twin_id)
    runtime.start()
    dashboard = Dashboard(LocalLink(runtime), port=free_port(), **{"light_scene": True, **options})
    try:
        yield runtime, dashboard
    finally:
        dashboard.close()
        runtime.stop()


def type_number(page, label: str, text: str) -> None:
    field = page.get_by_label(label, exact=True)
    field.fill(text)
    field.press("Enter")


def screenshot_plot_tabs(page, name: str) -> None:
    """Each plot tab, filled, saved as test-artifacts/dashboard-<name>-<tab>.png (the scene beside it)."""
    ARTIFACTS.mkdir(exist_ok=True)
    for tab in PLOT_TABS:
        page.get_by_role("tab", name=tab).click(force=True)  # see check_every_plot_draws
        assert wait_until(functools.partial(plots_filled, page), WAIT_S), plot_state(page)
        # the screenshot once the tab is shown and its plots have drawn (not after a guessed pause)
        assert wait_until(lambda tab=tab: page.get_by_role("tab", name=tab, selected=True).count() == 1 and plots_shown_draw(page), WAIT_S), (
            tab, plots_drawn(page))
        save_screenshot(page, f"dashboard-{name}-{tab.lower()}.png")


DRAWN_JS = """() => Object.values(window.__viserTestpoints?.uplots || {}).filter(({chart}) => chart.root.offsetParent !== null).map(({chart}) => {
    // Pixels of the chart's canvas in the colour of one of its coloured (not black) series: what
    // it draws of its data, whatever its data arrays hold.
    const hex = c => typeof c === 'string' && /^#[0-9a-f]{6}$/i.test(c) ? [1, 3, 5].map(i => parseInt(c.slice(i, i + 2), 16)) : null;
    const colours = chart.series.slice(1).map((s, i) => hex(typeof s.stroke === 'function' ? s.stroke(chart, i + 1) : s.stroke))
        .filter(c => c && c.some(v => v > 40));
    const canvas = chart.ctx.canvas;
    if (!canvas.width || !canvas.height) return {title: '', drawn: 0, y: [NaN, NaN], snapshot: ''};  // mounted, not sized yet
    const image = chart.ctx.getImageData(0, 0, canvas.width, canvas.height).data;
    let drawn = 0;
    for (let p = 0; p < image.length; p += 4)
        if (colours.some(c => Math.abs(image[p] - c[0]) + Math.abs(image[p + 1] - c[1]) + Math.abs(image[p + 2] - c[2]) < 60)) drawn++;
    return {title: chart.root.querySelector('.u-title')?.textContent || '', drawn, y: [chart.scales.y.min, chart.scales.y.max],
            snapshot: canvas.toDataURL().length + ':' + canvas.toDataURL().slice(-64)};
})"""


def plots_drawn(page) -> list[dict]:
    """Every plot shown in the open tab: its title, the pixels its series draw, its y range and
    a fingerprint of its canvas."""
    return page.evaluate(DRAWN_JS)


def plots_shown_draw(page) -> bool:
    """Every plot shown in the open tab draws its data (pixels of its series, a finite y range)."""
    shown = plots_drawn(page)
    return bool(shown) and all(x["drawn"] > 50 and all(map(math.isfinite, x["y"])) for x in shown)


def check_every_plot_draws(page, where: str, failures: list) -> None:
    """Each tab: every plot shown draws its data: pixels in its series' colours on its canvas
    and a finite y range (a blank plot has neither, though its data arrays and readout are
    full). A failure is recorded with what each plot showed and whether two snapshots of it
    half a second apart differ (a body at rest on its stop, lamstf in mode off, draws the same
    trace twice: a still plot is not a blank one)."""
    tabs = page.get_by_role("tab").all_inner_texts()
    for k, tab in enumerate(tabs):
        # The first tab clicked (forced: Playwright's wait for two steady animation frames takes
        # 3-8 s on a page rendering its 3D scene in software), the next ones by the arrow key.
        if k == 0:
            page.get_by_role("tab", name=tab).click(force=True)
        else:
            page.keyboard.press("ArrowRight")
        assert wait_until(lambda tab=tab: page.get_by_role("tab", name=tab, selected=True).count() == 1, WAIT_S), f"{where}: tab {tab} not shown"
        if not wait_until(functools.partial(plots_shown_draw, page), WAIT_S):
            first = plots_drawn(page)
            time.sleep(0.5)
            second = plots_drawn(page)
            moved = [a["snapshot"] != b["snapshot"] for a, b in zip(first, second)]
            failures.append((where, tab, [(p["title"], p["drawn"], p["y"]) for p in second], moved))


FOUND_BLANK = {("balls", "single"): ("Errors", "errors"), ("angstrom", "velocity"): ("Positions", "x position")}
"""(rig, mode) -> (tab, plot title) of the plots a user found blank: one series with no data in
the mode (the target's error, a position setpoint), NaN, made uPlot's range NaN."""


def check_named_plot_draws_and_its_legend_reads(page, tab: str, title: str) -> None:
    """The plot ``title`` (its start) in ``tab`` draws its trace, and its legend gives the value
    under the cursor (without a cursor it reads "--")."""
    page.get_by_role("tab", name=tab).click(force=True)

    def drawn() -> bool:
        named = [p for p in plots_drawn(page) if p["title"].startswith(title)]
        return bool(named) and all(p["drawn"] > 50 and all(map(math.isfinite, p["y"])) for p in named)

    assert wait_until(drawn, WAIT_S), plots_drawn(page)
    chart = (f"Array.from(document.querySelectorAll('.uplot'))"
             f".find(u => u.offsetParent !== null && u.querySelector('.u-title').textContent.startsWith({title!r}))")
    def legend(moves: list = [0]) -> str:  # noqa: B006 (a counter across calls)
        """The legend's text with the cursor over the plot, moved a little each time (a chart
        rebuilt for a new range knows the cursor again at its next move, as for a user)."""
        over = page.evaluate(f"() => {chart}.querySelector('.u-over').getBoundingClientRect().toJSON()")
        moves[0] += 1
        page.mouse.move(over["x"] + (0.4 + 0.02 * (moves[0] % 10)) * over["width"], over["y"] + 0.5 * over["height"])
        return page.evaluate(f"() => {chart}.querySelector('.u-legend').innerText").replace("\n", " ").strip()

    assert wait_until(lambda: re.search(r"\d$", legend()) is not None, WAIT_S), legend()
    page.mouse.move(0, 0)


@pytest.mark.parametrize("rig, ready", [("balls", "z1 [mm]"), ("lamstf", "theta_y [mrad]"), ("angstrom", "x [nm]")])
def test_every_plot_of_every_mode_draws_its_data(browser, rig: str, ready: str):
    """Each mode of the rig in turn, each tab: every plot shown draws data within seconds, none
    blank while its readout updates. By name, the two a user found blank (``FOUND_BLANK``:
    balls' Errors in single, the Angstrom's Positions in velocity), with the value under the
    cursor in their legend. A screenshot of each mode's first tab:
    test-artifacts/dashboard-modes-<rig>-<mode>.png."""
    errors: list[str] = []
    failures: list = []
    with live_dashboard(rig, f"modes-{rig}") as (runtime, dashboard):
        with dashboard_page(browser, f"http://127.0.0.1:{dashboard.port}/", errors=errors, ready_label=ready) as page:
            for mode in [m["name"] for m in runtime.info.as_dict()["modes"]]:
                runtime.submit_settings({"mode": mode})
                assert wait_until(lambda mode=mode: runtime.latest()["settings"]["mode"] == mode, WAIT_S)
                assert wait_until(lambda mode=mode: f"mode <b>{mode}</b>" in dashboard.status.line.content, WAIT_S)
                check_every_plot_draws(page, f"{rig}/{mode}", failures)
                if (rig, mode) in FOUND_BLANK:
                    check_named_plot_draws_and_its_legend_reads(page, *FOUND_BLANK[rig, mode])
                page.get_by_role("tab").first.click(force=True)
                save_screenshot(page, f"dashboard-modes-{rig}-{mode}.png")
    assert not failures, failures
    assert not errors, errors


def test_plots_fill_on_every_load_of_a_throttled_browser_on_a_busy_machine(browser, served):
    """Two loads in a row with a busy process beside the service, the first with the page's CPU
    slowed 4x (Chrome DevTools): every plot shows data within seconds of each load (every tab on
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
            with dashboard_page(browser, served.viser_url, throttle=4.0 if throttled else 1.0, errors=errors) as page:
                # Every tab on the first and the last load; the first tab on the others.
                for tab in PLOT_TABS if throttled else PLOT_TABS[:1]:
                    page.get_by_role("tab", name=tab).click(force=True)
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


def type_slowly(page, label: str, text: str, per_key_s: float = 0.35) -> None:
    """Select the field's text and type ``text`` key by key at a person's pace (no Enter)."""
    field = page.get_by_label(label, exact=True)
    field.click()
    field.press("Control+a")
    for key in text:
        field.press(key)
        time.sleep(per_key_s)


def commands_since(link, count: int, kind: str) -> list[dict]:
    return [e["data"] for e in link.events_since(count)[1] if e["kind"] == kind]


def test_typing_key_by_key_sends_nothing_until_enter_then_exactly_what_was_typed(browser):
    """``0.32`` into i0 and ``17.45`` into z1 at 350 ms per key: while typing, the field is
    pending and nothing reaches the twin (it used to apply 0 A for 1.6 s, and 17.000 then 17.430
    on the way to 17.45); Enter sends one command with the value typed (Speed's field, in the
    same kind of form, is tested without a browser). Out of range (50 mm, beyond the travel):
    nothing is sent, the field says why and keeps the value to be corrected."""
    from playwright.sync_api import expect

    with live_dashboard("balls", "typing") as (runtime, dashboard):
        with dashboard_page(browser, f"http://127.0.0.1:{dashboard.port}/") as page:
            for label, text, kind, name, si in (("i0 [A]", "0.32", "gains", "i0", 0.32), ("z1 [mm]", "17.45", "setpoint", "z1", 0.01745)):
                count, _ = dashboard.link.events_since(0)
                type_slowly(page, label, text)
                expect(page.get_by_text(re.compile(rf"pending {re.escape(text)}"))).to_be_visible(timeout=WAIT_MS)
                time.sleep(1.0)  # longer than the old settle time: still nothing sent
                assert commands_since(dashboard.link, count, kind) == []
                page.get_by_label(label, exact=True).press("Enter")
                assert wait_until(lambda count=count, kind=kind: commands_since(dashboard.link, count, kind), WAIT_S)
                time.sleep(1.0)  # nothing else follows
                assert commands_since(dashboard.link, count, kind) == [{name: pytest.approx(si)}]
                expect(page.get_by_text(re.compile(r"pending "))).to_have_count(0, timeout=WAIT_MS)
            # Out of the 12-22 mm travel: refused in the field with the range, nothing sent (never
            # clamped to 22), the field keeps what was typed; a value in range then goes.
            count, _ = dashboard.link.events_since(0)
            before = runtime.latest()["settings"]
            type_slowly(page, "z1 [mm]", "50")
            page.get_by_label("z1 [mm]", exact=True).press("Enter")
            expect(page.get_by_text(re.compile(r"refused, not sent: 50\.000 mm is outside \[12\.000 mm, 22\.000 mm\]"))).to_be_visible(timeout=WAIT_MS)
            time.sleep(1.0)
            assert commands_since(dashboard.link, count, "setpoint") == [] and runtime.latest()["settings"] == before
            expect(page.get_by_label("z1 [mm]", exact=True)).to_have_value("50", timeout=WAIT_MS)
            type_number(page, "z1 [mm]", "17.5")
            assert wait_until(lambda: runtime.latest()["settings"]["setpoint.z1"] == pytest.approx(0.0175, abs=1e-12), WAIT_S)
            expect(page.get_by_text(re.compile(r"refused, not sent"))).to_have_count(0, timeout=WAIT_MS)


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


def test_a_chattering_alarm_is_one_entry_and_its_notification_goes_when_it_clears(browser):
    """A 20 mN pulse on the PM for 0.1 s saturates the amplifier on and off for a few ms
    (coil_saturated raised and cleared 8 times in the twin's event stream): the Events list shows
    one entry with its count and first and last time; once the alarm has cleared, the status
    line says none and no alarm notification is left."""
    from playwright.sync_api import expect

    with live_dashboard("balls", "chatter") as (runtime, dashboard):
        with dashboard_page(browser, f"http://127.0.0.1:{dashboard.port}/") as page:
            count, _ = dashboard.link.events_since(0)
            dashboard.link.command("disturbance", {"force/pm": -0.02, "duration_s": 0.1})
            assert wait_until(lambda: len([e for e in dashboard.link.events_since(count)[1] if e["kind"] == "alarm" and e["data"].get("raised")]) >= 2, WAIT_S)
            entry = page.get_by_text(re.compile(r"^alarm coil_saturated: .* \(x\d+\); cleared$"))
            expect(entry).to_have_count(1, timeout=WAIT_MS)

            def raised() -> int:
                return len([e for e in dashboard.link.events_since(count)[1] if e["kind"] == "alarm" and "coil_saturated" in e["data"].get("raised", [])])

            assert wait_until(lambda: f"(x{raised()})" in entry.inner_text(), WAIT_S), (raised(), entry.inner_text())  # every raise, counted
            assert raised() > 2
            expect(page.get_by_text("alarms: none", exact=True)).to_be_visible(timeout=WAIT_MS)
            expect(page.get_by_text(re.compile(r"^Alarm: coil_saturated"))).to_have_count(0, timeout=WAIT_MS)
            save_screenshot(page, "dashboard-chatter.png")


def test_the_download_button_saves_the_plotted_window_as_csv_with_units(browser, served):
    # the window is full once the twin has run 5 s (a service just started, or slowed by the load, has not)
    assert wait_until(lambda: served.get("/twin")["sim_time_s"] > 5.5, WAIT_S), served.get("/twin")
    with dashboard_page(browser, served.viser_url) as page:
        with page.expect_download(timeout=WAIT_MS) as caught:
            page.get_by_role("button", name="Download plotted window (CSV)").click()
        text = Path(caught.value.path()).read_text()
        header, *rows = [line for line in text.strip().splitlines() if not line.startswith("#")]
        assert header.startswith("seq,t [s],position/z1 [m]") and "current/coil [A]" in header
        t = np.array([float(r.split(",")[1]) for r in rows])
        assert 4.0 < t[-1] - t[0] <= 5.0 and np.all(np.diff(t) > 0)  # the 5 s window, every sample


def test_a_rig_without_a_scene_gets_plots_and_controls(browser, monkeypatch):
    """A rig registered without a scene (a test double of balls under another name), reached by
    a rig switch while a page is open: the scene goes, plots and controls are rebuilt and fill.
    Switching back and forth on a throttled page logs no error: the plots of the rig not shown
    are hidden, not removed, so no update in flight lands on a removed plot."""
    from playwright.sync_api import expect

    from twin.rigs import RIGS
    from web.plots import plot_specs

    monkeypatch.setitem(RIGS, "sceneless", "tests.rig_doubles:SceneLessRig")
    errors: list[str] = []
    with live_dashboard("balls", "sceneless") as (runtime, dashboard):
        with dashboard_page(browser, f"http://127.0.0.1:{dashboard.port}/", throttle=4.0, errors=errors) as page:
            assert wait_until(lambda: plots_filled(page), WAIT_S), plot_state(page)
            plots_per_rig = len(plot_specs(runtime.info.as_dict()["channels"]))
            for rig in ("sceneless", "balls", "sceneless"):
                runtime.switch_rig(rig)
                caption = page.get_by_text(re.compile("No 3D scene for rig"))
                expect(caption).to_be_visible(timeout=WAIT_MS) if rig == "sceneless" else expect(caption).to_be_hidden(timeout=WAIT_MS)
                # the hidden panel's plots are not drawn
                assert wait_until(lambda: plots_filled(page) and len(plot_state(page)) <= plots_per_rig, WAIT_S), plot_state(page)
            type_number(page, "z1 [mm]", "17.5")
            assert wait_until(lambda: runtime.latest()["settings"]["setpoint.z1"] == pytest.approx(0.0175), WAIT_S)
            assert runtime.info.name == "sceneless"
        assert dashboard.updates > 0 and not errors, errors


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


def test_lamstf_in_the_browser_plots_fill_the_scene_draws_and_a_design_frequency_moves_its_gains(browser):
    """The LAMSTF rig as a user meets it: the cylinder over its coils, a plot per axis that
    fills, the pitch setpoint typed in mrad, omega_z typed and P_z following; no console error."""
    errors: list[str] = []
    with live_dashboard("lamstf", "lamstf-dash") as (runtime, dashboard):
        with dashboard_page(browser, f"http://127.0.0.1:{dashboard.port}/", errors=errors, ready_label="theta_y [mrad]") as page:
            assert wait_until(lambda: plots_filled(page), WAIT_S), plot_state(page)
            titles = [p["title"] for p in plot_state(page)]
            # each axis in the unit its values call for (mm while the element lifts off, µm about the
            # operating point; mrad or µrad)
            assert any(re.fullmatch(r"z position and setpoint \[(mm|µm)\]", t) for t in titles), titles
            assert any(re.fullmatch(r"theta_y angle and setpoint \[(mrad|µrad)\]", t) for t in titles), titles
            type_number(page, "theta_y [mrad]", "2")
            assert wait_until(lambda: runtime.latest()["settings"]["setpoint.theta_y"] == pytest.approx(2e-3), WAIT_S)
            type_number(page, "omega_z [rad/s]", "100")
            assert wait_until(lambda: runtime.latest()["settings"]["gains.omega_z"] == 100.0, WAIT_S)
            p_z = runtime.latest()["settings"]["gains.p_z"]
            field = page.get_by_label("p_z [N/m]", exact=True)
            assert wait_until(lambda: abs(float(field.input_value()) - p_z) < 1e-2, WAIT_S), (field.input_value(), p_z)
            assert canvas_busy_fraction(page) > 0.02  # the coils and the element are drawn
            save_screenshot(page, "dashboard-lamstf.png")
        assert dashboard.updates > 0 and not errors, errors


def test_angstrom_in_the_browser_plots_fill_and_a_target_typed_in_nm_reaches_the_twin(browser):
    """The Angstrom Stage as a user meets it: the platen in its frame, plots that fill, a target
    typed in nm that the platen reaches; no console error."""
    from playwright.sync_api import expect

    errors: list[str] = []
    with live_dashboard("angstrom", "angstrom-dash") as (runtime, dashboard):
        with dashboard_page(browser, f"http://127.0.0.1:{dashboard.port}/", errors=errors, ready_label="x [nm]") as page:
            assert wait_until(lambda: plots_filled(page), WAIT_S), plot_state(page)
            titles = [p["title"] for p in plot_state(page)]
            assert "x position and setpoint [nm]" in titles
            type_number(page, "x [nm]", "150")
            assert wait_until(lambda: runtime.latest()["settings"]["setpoint.x"] == pytest.approx(150e-9), WAIT_S)
            assert wait_until(lambda: abs(runtime.latest()["channels"]["position/x"] - 150e-9) < 5e-9, WAIT_S)
            assert canvas_busy_fraction(page) > 0.02  # the frame and the platen are drawn
            save_screenshot(page, "dashboard-angstrom.png")
            expect(page.get_by_text("angstrom", exact=True).first).to_be_visible(timeout=WAIT_MS)
        assert dashboard.updates > 0 and not errors, errors


def test_a_fault_injected_from_the_dashboard_raises_its_alarm_and_a_reset_repairs_it(browser):
    """Balls, paused: tick ``coil_open`` in Faults and Step; the twin has ``inject.coil_open``
    on and raises ``coil_failed`` (status line, event list); Reset twin switches it off and the
    box unticks."""
    from playwright.sync_api import expect

    from web.controls import HOLD_S

    errors: list[str] = []
    with live_dashboard("balls", "inject-dash") as (runtime, dashboard):
        with dashboard_page(browser, f"http://127.0.0.1:{dashboard.port}/", errors=errors) as page:
            page.get_by_role("button", name="Pause").click()
            assert wait_until(lambda: not runtime.status()["running"], WAIT_S)
            page.get_by_text("Faults", exact=True).click()  # the folder is collapsed by default
            box = page.get_by_label("EM coil open", exact=True)  # the catalog's label; inject.coil_open in its tooltip
            # A click, not Locator.check(): viser's checkbox shows the new state once the server has
            # taken it, and check() looks at once (beside two CPU hogs: "Clicking the checkbox did
            # not change its state"); the expect below waits for it.
            box.click()
            time.sleep(2 * HOLD_S)  # paused: the click waits for the next tick, and the box keeps it
            expect(box).to_be_checked(timeout=WAIT_MS)
            assert runtime.latest()["settings"]["inject.coil_open"] is False
            page.get_by_role("button", name="Step").click()
            assert wait_until(lambda: runtime.latest()["settings"]["inject.coil_open"] is True, WAIT_S), runtime.latest()["settings"]
            assert "coil_failed" in runtime.latest()["alarms"]
            expect(page.get_by_text(re.compile(r"^ALARM: coil_failed"))).to_be_visible(timeout=WAIT_MS)
            expect(page.get_by_text("injected coil_open", exact=True)).to_be_visible(timeout=WAIT_MS)  # the event list
            expect(page.get_by_text(re.compile(r"^injected: EM coil open$"))).to_be_visible(timeout=WAIT_MS)  # the Faults folder
            save_screenshot(page, "dashboard-inject.png")
            page.get_by_role("button", name="Reset twin").click()
            page.get_by_role("button", name="Resume").click()
            assert wait_until(lambda: runtime.latest()["settings"]["inject.coil_open"] is False, WAIT_S), runtime.latest()["settings"]
            expect(box).not_to_be_checked(timeout=WAIT_MS)
            expect(page.get_by_text("injected: none", exact=True)).to_be_visible(timeout=WAIT_MS)
            assert wait_until(lambda: not runtime.latest()["alarms"] and not runtime.latest()["faults"], WAIT_S), runtime.latest()
        assert not errors, errors
