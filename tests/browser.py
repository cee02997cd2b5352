"""The dashboard in a real browser: opening it in Debian's chromium (Playwright), waiting on what it
shows, and reading its plots. Shared by the dashboard's test modules (tests/test_dashboard*.py,
tests/test_scenes.py) and its benchmark."""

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


SLOW_PAGE = 2.0
"""CPU slow-down (Chrome DevTools) of the page in the tests of a slow browser. At 4x, CI's loaded
2-core machine starved such a page completely: a forced click and a fill were not answered in
120 s, twice, after the page had shown its controls (on this machine 4x and 16x with 2-3 CPU hogs
kept it answering within 4 s). viser's client (its websocket in a worker) applies every message it receives, with no flow
control back to the server, so a page slower than the stream of updates falls further behind the
longer it runs. CI's machine is about twice as slow as this one (its suite takes 13-15 min against
7): 2x there is about what 4x is here."""


SHOT = {"timeout": WAIT_MS, "animations": "disabled", "caret": "hide"}
"""Screenshot options: a screenshot waits for fonts and a fresh frame, slow on a loaded machine."""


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


def show_tab(page, name: str | None = None) -> None:
    """Open the plot tab ``name`` (the first tab if None) as a user's click does, and wait until
    it is selected. The click is forced (Playwright's wait for two steady animation frames takes
    3-8 s on a page rendering its 3D scene in software) and does not wait for navigations
    afterwards (a tab navigates nowhere; that wait, a DevTools round trip to the page, did not
    return in 120 s on CI's loaded machine, after the click had been delivered)."""
    tab = page.get_by_role("tab", name=name) if name is not None else page.get_by_role("tab").first
    tab.click(force=True, no_wait_after=True)
    assert wait_until(lambda: tab.get_attribute("aria-selected") == "true", WAIT_S), f"tab {name or 'first'} not shown"


def screenshot_plot_tabs(page, name: str) -> None:
    """Each plot tab, filled, saved as test-artifacts/dashboard-<name>-<tab>.png (the scene beside it)."""
    ARTIFACTS.mkdir(exist_ok=True)
    for tab in PLOT_TABS:
        show_tab(page, tab)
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
        # The first tab clicked, the next ones by the arrow key.
        if k == 0:
            show_tab(page, tab)
        else:
            page.keyboard.press("ArrowRight")
        assert wait_until(lambda tab=tab: page.get_by_role("tab", name=tab, selected=True).count() == 1, WAIT_S), f"{where}: tab {tab} not shown"
        if not wait_until(functools.partial(plots_shown_draw, page), WAIT_S):
            first = plots_drawn(page)
            time.sleep(0.5)
            second = plots_drawn(page)
            moved = [a["snapshot"] != b["snapshot"] for a, b in zip(first, second)]
            failures.append((where, tab, [(p["title"], p["drawn"], p["y"]) for p in second], moved))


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
