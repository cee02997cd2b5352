"""The dashboard: scene and plot adapters (no browser), then the real thing in Debian's
chromium driven by Playwright against ``maglev-twin serve``."""

from __future__ import annotations

import io
import os
import re
import time
from pathlib import Path

import numpy as np
import pytest

from twin import make_rig
from web.plots import decimate, display_scale, plot_specs
from web.scenes import BallsScene, current_color

MM = 1e-3
ARTIFACTS = Path(__file__).resolve().parent.parent / "test-artifacts"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]


def sample(**values):
    channels = {name: float("nan") for name in make_rig("balls").info.channel_names}
    channels.update({k.replace("__", "/"): v for k, v in values.items()})
    return channels


def test_balls_scene_flips_the_downward_axis_and_hides_the_absent_target():
    scene = BallsScene()
    nodes = scene.nodes(sample(position__z1=17.6 * MM, setpoint__z1=17.61 * MM, current__coil=0.3), {"current_limit_a": 1.0})
    assert nodes["/rig/pm"].position == pytest.approx((0.0, 0.0, -17.6 * MM))
    assert nodes["/rig/ghost/pm"].position == pytest.approx((0.0, 0.0, -17.61 * MM))
    assert nodes["/rig/pm"].visible and not nodes["/rig/target"].visible and not nodes["/rig/ghost/target"].visible
    assert nodes["/rig/em/coil"].color == current_color(0.3, 1.0)
    segments = scene.gap_segments(nodes)
    assert segments.shape == (1, 2, 3)
    assert segments[0, 1, 2] - segments[0, 0, 2] == pytest.approx(-(17.6 - 5.0) * MM)  # the EM-PM gap


def test_balls_scene_magnifies_displacements_about_the_setpoint():
    scene = BallsScene()
    channels = sample(position__z1=17.62 * MM, setpoint__z1=17.61 * MM, position__z2=35.9 * MM, setpoint__z2=35.89 * MM, current__coil=0.4)
    nodes = scene.nodes(channels, {"target_stand_z_m": 36.89 * MM}, magnification=100.0)
    assert nodes["/rig/pm"].position[2] == pytest.approx(-(17.61 + 100 * 0.01) * MM)
    assert nodes["/rig/target"].position[2] == pytest.approx(-(35.89 + 100 * 0.01) * MM)
    assert nodes["/rig/target"].visible and nodes["/rig/stand"].visible
    assert len(scene.gap_segments(nodes)) == 2


def test_current_colour_runs_from_blue_to_red():
    assert current_color(0.0, 1.0) == (40, 0, 255)
    assert current_color(1.0, 1.0) == (255, 0, 0)
    assert current_color(5.0, 1.0) == current_color(1.0, 1.0)


def test_plot_specs_come_from_the_channel_catalog():
    channels = make_rig("balls").info.as_dict()["channels"]
    specs = {s.title: s for s in plot_specs(channels)}
    assert specs["positions vs setpoints"].channels == ("position/z1", "position/z2", "setpoint/z1", "setpoint/z2")
    assert specs["positions vs setpoints"].dashed == ("setpoint/z1", "setpoint/z2")
    assert specs["gaps"].channels == ("gap/em_pm", "gap/pm_target") and specs["gaps"].unit == "m"
    assert specs["currents"].channels == ("current/coil",) and specs["currents"].unit == "A"
    single = {s.title: s for s in plot_specs(channels, present=["position/z1", "setpoint/z1", "gap/em_pm", "current/coil", "error/z1"])}
    assert single["positions vs setpoints"].channels == ("position/z1", "setpoint/z1")


def test_decimation_bounds_the_points_and_keeps_the_peaks():
    t = np.arange(60_000) / 1000.0
    data = np.column_stack([np.sin(t), np.full_like(t, np.nan)])
    data[12_345, 0] = 5.0  # a one-sample spike
    td, dd = decimate(t, data, 1200)
    assert len(td) <= 1200 and dd.shape == (len(td), 2)
    assert dd[:, 0].max() == 5.0 and dd[:, 0].min() == pytest.approx(-1.0, abs=1e-3)
    assert np.all(np.isnan(dd[:, 1]))
    assert np.all(np.diff(td) >= 0)
    short_t, short_d = decimate(t[:500], data[:500], 1200)
    assert len(short_t) == 500


def test_display_scale_picks_a_readable_prefix():
    assert display_scale("m", np.array([0.0176, 0.018])) == (1e3, "mm")
    assert display_scale("m", np.array([2e-6, -3e-6])) == (1e6, "um")
    assert display_scale("A", np.array([0.4])) == (1e3, "mA")
    assert display_scale("1", np.array([1.0])) == (1.0, "1")


# --------------------------------------------------------------------------- in a real browser
@pytest.fixture(scope="module")
def browser():
    playwright_api = pytest.importorskip("playwright.sync_api")
    assert os.path.exists(CHROMIUM), "Debian chromium is required (make test installs it)"
    with playwright_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


@pytest.fixture(scope="module")
def served():
    from tests.service import ServiceProcess

    with ServiceProcess(twin_id="dash", dashboard=True) as svc:
        yield svc


def open_dashboard(browser, url):
    from playwright.sync_api import expect

    page = browser.new_page(viewport={"width": 1100, "height": 760})
    page.goto(url)
    expect(page.get_by_text("Connected", exact=True)).to_be_visible(timeout=30_000)
    expect(page.get_by_label("z1 [m]", exact=True)).to_be_visible(timeout=30_000)
    return page


def gui_row(page, label):
    return page.locator("div.mantine-Flex-root").filter(has=page.locator("label", has_text=re.compile(f"^{re.escape(label)}$"))).last


def canvas_busy_fraction(page) -> float:
    from PIL import Image

    png = page.locator("canvas").nth(1).screenshot()
    image = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    return float((np.abs(image - image[0, 0]).sum(axis=2) > 30).mean())


def wait_until(predicate, timeout=10.0):
    deadline = time.time() + timeout
    while time.time() < deadline:
        if predicate():
            return True
        time.sleep(0.05)
    return False


def test_dashboard_in_chromium_shows_panel_and_scene_and_follows_both_ways(browser, served):
    from playwright.sync_api import expect

    page = open_dashboard(browser, served.viser_url)
    expect(page.get_by_text("Plots")).to_be_visible()
    assert wait_until(lambda: canvas_busy_fraction(page) > 0.005, 20), "the 3D canvas looks blank"
    expect(page.get_by_text(re.compile(r"real-time factor"))).to_be_visible()

    # GUI -> twin: type a setpoint, read it back over REST.
    z1 = page.get_by_label("z1 [m]", exact=True)
    z1.fill("0.0175")
    z1.press("Enter")
    assert wait_until(lambda: served.get("/twin/state")["settings"]["setpoint.z1"] == 0.0175), served.get("/twin/state")["settings"]

    # REST -> GUI: a gain changed over REST shows in the slider's number box.
    assert served.request("PATCH", "/twin/gains", {"k1": 100})[0] == 200
    expect(gui_row(page, "k1 [A/m]").locator("input:not([type=hidden])")).to_have_value("100", timeout=10_000)

    # A value outside the travel is not sent: the panel says why, the twin's setpoint stays.
    z1.fill("0.5")
    expect(page.get_by_text(re.compile(r"Not sent.*setpoint\.z1.*outside"))).to_be_visible(timeout=10_000)
    assert served.get("/twin/state")["settings"]["setpoint.z1"] == 0.0175

    # A second browser is in step with the first.
    other = open_dashboard(browser, served.viser_url)
    expect(other.get_by_label("z1 [m]", exact=True)).to_have_value(re.compile(r"^0\.0175"), timeout=30_000)
    ARTIFACTS.mkdir(exist_ok=True)
    time.sleep(1.0)
    page.screenshot(path=str(ARTIFACTS / "dashboard.png"))
    other.close()
    page.close()
    served.request("PATCH", "/twin/settings", {"setpoint.z1": 0.01761, "gains.k1": 125})


def test_dashboard_mode_switch_rebuilds_controls_and_a_refused_command_shows_its_error(browser, served):
    from playwright.sync_api import expect

    page = open_dashboard(browser, served.viser_url)
    assert served.request("PUT", "/twin/mode", {"mode": "indirect"})[0] == 200
    expect(page.get_by_label("z2 [m]", exact=True)).to_be_visible(timeout=10_000)
    expect(gui_row(page, "k4 [A s/m]")).to_be_visible()
    # Pause from the GUI, the twin pauses; Step advances exactly one tick.
    page.get_by_role("button", name="Pause").click()
    assert wait_until(lambda: not served.get("/twin")["running"])
    tick = served.get("/twin")["tick"]
    page.get_by_role("button", name="Step").click()
    assert wait_until(lambda: served.get("/twin")["tick"] == tick + 1)
    page.get_by_role("button", name="Resume").click()
    assert wait_until(lambda: served.get("/twin")["running"])
    # Pause while running is fine; Step while running is refused by the runtime: the panel says why.
    page.get_by_role("button", name="Step").click()
    expect(page.get_by_text(re.compile(r"Refused.*running"))).to_be_visible(timeout=10_000)
    assert served.request("PUT", "/twin/mode", {"mode": "single"})[0] == 200
    page.close()


def test_the_remote_link_reaches_the_twin_over_rest_and_zenoh(served):
    from twin import ConflictError, ValidationError
    from web.link import RemoteLink

    link = RemoteLink(served.api.removesuffix("/api"), [served.zenoh_endpoint])
    try:
        assert link.twin_id == "dash" and link.rig_info()["name"] == "balls"
        assert wait_until(lambda: len(link.recent(1.0)[0]) > 500, 10)  # samples arrive over zenoh
        t, data, channels = link.recent(1.0)
        assert np.all(np.diff(t) > 0) and "position/z1" in channels
        link.command("setpoint", {"z1": 0.0176})
        assert wait_until(lambda: served.get("/twin/state")["settings"]["setpoint.z1"] == 0.0176)
        with pytest.raises(ValidationError) as caught:
            link.command("gains", {"k1": float("inf")})
        assert caught.value.field == "gains.k1"
        with pytest.raises(ConflictError) as caught:
            link.command("setpoint", {"z2": 0.035})
        assert caught.value.field == "setpoint.z2"
        link.command("setpoint", {"z1": 0.01761})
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

        assert wait_until(page_served, 60)
    finally:
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=10)
    assert process.returncode == 0, stderr
    assert f"http://127.0.0.1:{port}/" in stderr and "twin 'dash'" in stderr
