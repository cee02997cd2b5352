"""``maglev-twin dashboard --connect EP`` and its Twin picker, with real processes: a router, two
twins on different rigs joined to it, the dashboard discovering them (no ``--api``), in
Debian's chromium driven by Playwright."""

from __future__ import annotations

import concurrent.futures
import contextlib
import re
import subprocess
import sys
import urllib.request
from pathlib import Path

import pytest

from tests.browser import WAIT_MS, WAIT_S, dashboard_page, plot_state, plots_filled, restore_defaults, type_number, wait_until
from tests.service import ServiceProcess, free_port, interrupt, port_is_free

DASH = "\u2014"


@contextlib.contextmanager
def router():
    """``maglev-twin router`` on a free loopback port; yields its endpoint."""
    port = free_port()
    process = subprocess.Popen(
        [sys.executable, "-m", "server", "router", "--listen", f"tcp/127.0.0.1:{port}"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
    )
    try:
        assert wait_until(lambda: not port_is_free(port) or process.poll() is not None, WAIT_S) and process.poll() is None, process.stderr.read()
        yield f"tcp/127.0.0.1:{port}"
    finally:
        interrupt(process)


def twin(rig: str, twin_id: str, endpoint: str) -> ServiceProcess:
    """``maglev-twin serve --rig RIG --twin-id ID --zenoh-connect EP --no-dashboard`` (a client of the router)."""
    return ServiceProcess("--rig", rig, twin_id=twin_id, connect=endpoint)


@contextlib.contextmanager
def dashboard(endpoint: str, log: Path, *extra: str):
    """``maglev-twin dashboard --connect EP`` on a free port, its scene lit plainly (``tests.service.ServiceProcess``
    says why); yields (its URL, its stderr file)."""
    port = free_port()
    with log.open("w") as err:
        process = subprocess.Popen(
            [sys.executable, "-m", "server", "dashboard", "--connect", endpoint, "--viser-port", str(port), "--light-scene", *extra], stderr=err, text=True,
        )

    def page_served() -> bool:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2) as response:
                return response.status == 200
        except OSError:
            return process.poll() is not None

    try:
        assert wait_until(lambda: page_served() and "Ctrl-C stops" in log.read_text(), WAIT_S) and process.poll() is None, log.read_text()
        yield f"http://127.0.0.1:{port}/", log
    finally:
        interrupt(process)
    assert process.returncode == 0, log.read_text()


def both_seen(service: ServiceProcess, ids: set[str]) -> bool:
    return {t["twin_id"] for t in service.get("/network")["twins"] if t.get("answered")} >= ids


@pytest.fixture(scope="module")
def joined():
    """A router and two twins joined to it, ``b`` (balls) and ``l`` (lamstf), both started at once."""
    with router() as endpoint, contextlib.ExitStack() as stack:
        twins = {"b": twin("balls", "b", endpoint), "l": twin("lamstf", "l", endpoint)}
        with concurrent.futures.ThreadPoolExecutor(2) as pool:
            started = [pool.submit(service.__enter__) for service in twins.values()]
            for service in twins.values():
                stack.callback(service.__exit__, None, None, None)  # stopped even if the other failed
            for future in started:
                future.result()
        assert wait_until(lambda: both_seen(twins["b"], set(twins)), WAIT_S), twins["b"].get("/network")
        yield endpoint, twins


@pytest.fixture
def network(joined):
    """The module's router and twins, both twins returned to their rig's defaults (running, at
    speed 1) before the test and again after it, whatever it did or left."""
    endpoint, twins = joined
    rigs = {"b": "balls", "l": "lamstf"}

    def restore() -> None:
        for twin_id, service in twins.items():
            restore_defaults(service, rigs[twin_id])

    restore()
    yield endpoint, twins
    restore()


def twin_dropdown(page):
    return page.get_by_role("combobox", name="Twin", exact=True)


def test_the_picker_lists_both_twins_shows_the_first_and_commands_reach_the_twin_picked(browser, network, tmp_path):
    """The dashboard shows ``b`` (first by id) and lists ``l`` too; ``l`` picked, the scene,
    status, controls and plots are lamstf's, and Pause and a gain typed in the panel reach ``l``
    (its REST API), not ``b``; ``b`` picked again, the panel is balls' again."""
    from playwright.sync_api import expect

    endpoint, twins = network
    b, lamstf = twins["b"], twins["l"]
    gains_of_b = b.get("/twin/state")["settings"]
    errors: list[str] = []
    with dashboard(endpoint, tmp_path / "dashboard.log") as (url, log):
        assert "for twin 'b' at " + b.api in log.read_text()
        with dashboard_page(browser, url, errors=errors) as page:  # z1 [mm]: balls' controls
            picker = twin_dropdown(page)
            expect(picker).to_have_value(re.compile(rf"^b {DASH} balls \("), timeout=WAIT_MS)
            expect(page.get_by_text("rig balls, mode single · twin id b", exact=True)).to_be_visible(timeout=WAIT_MS)
            picker.click()
            options = page.get_by_role("option")
            expect(options).to_have_count(2, timeout=WAIT_MS)
            assert [re.sub(r" \(.*", "", text) for text in options.all_inner_texts()] == [f"b {DASH} balls", f"l {DASH} lamstf"]
            options.filter(has_text=f"l {DASH} lamstf").click()

            expect(page.get_by_label("theta_y [mrad]", exact=True)).to_be_visible(timeout=WAIT_MS)
            expect(page.get_by_text("rig lamstf, mode digital · twin id l", exact=True)).to_be_visible(timeout=WAIT_MS)
            expect(page.get_by_label("z1 [mm]", exact=True)).to_be_hidden(timeout=WAIT_MS)
            expect(picker).to_have_value(re.compile(rf"^l {DASH} lamstf \("), timeout=WAIT_MS)
            assert wait_until(lambda: plots_filled(page), WAIT_S), plot_state(page)
            titles = {p["title"] for p in plot_state(page)}
            assert {"theta_y angle and setpoint [µrad]", "theta_y angle and setpoint [mrad]"} & titles and not any("z1" in t for t in titles), titles

            type_number(page, "omega_z [rad/s]", "100")
            assert wait_until(lambda: lamstf.get("/twin/state")["settings"]["gains.omega_z"] == 100.0, WAIT_S)
            expect(page.get_by_text(re.compile(r"^gains omega_z = 100"))).to_be_visible(timeout=WAIT_MS)  # l's event list
            page.get_by_role("button", name="Pause").click()
            assert wait_until(lambda: not lamstf.get("/twin")["running"], WAIT_S), lamstf.get("/twin")
            assert b.get("/twin")["running"] and b.get("/twin/state")["settings"] == gains_of_b

            picker.click()
            page.get_by_role("option").filter(has_text=f"b {DASH} balls").click()
            expect(page.get_by_label("z1 [mm]", exact=True)).to_be_visible(timeout=WAIT_MS)
            expect(page.get_by_text("rig balls, mode single · twin id b", exact=True)).to_be_visible(timeout=WAIT_MS)
            expect(page.get_by_text(re.compile(r"^gains omega_z"))).to_have_count(0, timeout=WAIT_MS)  # l's events are not b's
    assert not errors, errors


def test_the_remote_link_retargets_and_keeps_nothing_of_the_previous_twin(network):
    """``RemoteLink.target``: the samples and events kept are the new twin's only, from the
    moment it is targeted; commands go to the new twin."""
    from web.link import RemoteLink

    endpoint, twins = network
    link = RemoteLink(twins["b"].api, [endpoint])
    try:
        assert wait_until(lambda: len(link.samples(1.0)) > 100, WAIT_S)
        generation = link.generation
        link.target(twins["l"].api.removesuffix("/api"))
        assert link.twin_id == "l" and link.api == twins["l"].api and link.generation == generation + 1
        assert link.events_since(0) == (0, [])
        block = link.samples(1.0)
        assert not len(block) or "position/z1" not in block.channels  # none of b's samples kept
        assert wait_until(lambda: len(link.samples(1.0)) > 100, WAIT_S)
        assert "angle/theta_y" in link.samples(1.0).channels and link.rig_info()["name"] == "lamstf"
        link.command("setpoint", {"z": 0.0002})
        assert wait_until(lambda: twins["l"].get("/twin/state")["settings"]["setpoint.z"] == 0.0002, WAIT_S)
        assert wait_until(lambda: any(e["kind"] == "setpoint" for e in link.events_since(0)[1]), WAIT_S)
    finally:
        link.close()


def test_on_an_empty_network_the_dashboard_waits_shows_a_twin_that_starts_and_says_when_it_leaves(browser, tmp_path):
    """No twin yet: one line on stderr, "no twin found" in the panel; a twin started later is
    shown without a reload; stopped, the status line says it has left, its last data kept."""
    from playwright.sync_api import expect

    with router() as endpoint, dashboard(endpoint, tmp_path / "dashboard.log") as (url, log):
        assert "no twin found on " + endpoint in log.read_text()
        with dashboard_page(browser, url, ready_label="Twin") as page:
            expect(page.get_by_text(re.compile("no twin found on the network"))).to_be_visible(timeout=WAIT_MS)
            expect(twin_dropdown(page)).to_have_value("no twin found", timeout=WAIT_MS)
            with twin("balls", "late", endpoint):
                expect(page.get_by_label("z1 [mm]", exact=True)).to_be_visible(timeout=WAIT_MS)
                expect(page.get_by_text("rig balls, mode single · twin id late", exact=True)).to_be_visible(timeout=WAIT_MS)
                expect(twin_dropdown(page)).to_have_value(re.compile(rf"^late {DASH} balls \("), timeout=WAIT_MS)
                assert wait_until(lambda: plots_filled(page), WAIT_S), plot_state(page)
            expect(page.get_by_text(re.compile(r"twin 'late' (has left the network|does not answer)"))).to_be_visible(timeout=WAIT_MS)
            expect(page.get_by_text(re.compile(r"twin 'late' has left the network"))).to_be_visible(timeout=WAIT_MS)
            expect(twin_dropdown(page)).to_have_value(f"late {DASH} not seen", timeout=WAIT_MS)
            assert plots_filled(page)  # the last data stays


def test_twin_picks_the_twin_shown_first_and_must_match_api(network, tmp_path):
    """``--twin l`` shows ``l`` (not the first by id); ``--api`` of ``b`` with ``--twin l`` is
    refused (exit 2) naming both."""
    endpoint, twins = network
    with dashboard(endpoint, tmp_path / "dashboard.log", "--twin", "l") as (_url, log):
        assert "for twin 'l' at " + twins["l"].api in log.read_text()
    refused = subprocess.run(
        [sys.executable, "-m", "server", "dashboard", "--connect", endpoint, "--api", twins["b"].api, "--twin", "l", "--viser-port", str(free_port())],
        capture_output=True, text=True, timeout=60,
    )
    assert refused.returncode == 2 and "the twin at --api" in refused.stderr and "'b', not 'l'" in refused.stderr, refused.stderr


class _Dropdown:
    def __init__(self, options, initial_value):
        self.options, self.value, self.callbacks = tuple(options), initial_value, []

    def on_update(self, callback):
        self.callbacks.append(callback)

    def pick(self, label):  # as a browser does
        from types import SimpleNamespace

        self.value = label
        for callback in self.callbacks:
            callback(SimpleNamespace(client_id=1, target=self))


class _Gui:
    def add_dropdown(self, label, options, initial_value, hint=""):
        self.dropdown = _Dropdown(options, initial_value)
        return self.dropdown


def test_the_picker_lists_the_twins_seen_keeps_the_shown_one_and_takes_picks():
    """TwinPicker without a network: labels, a twin that leaves (gone from the list unless it is
    the one shown, which stays as "not seen"), a pick of a twin that does not answer ignored."""
    from web.picker import NONE_FOUND, TwinPicker

    seen = [[]]
    b = {"twin_id": "b", "answered": True, "rig": "balls", "hostname": "pc1", "api_url": "http://pc1:8000/api"}
    l_ = {"twin_id": "l", "answered": True, "rig": "lamstf", "hostname": "pc2", "api_url": "http://pc2:8000/api", "token_required": True}
    quiet = {"twin_id": "q", "answered": False}
    gui = _Gui()
    picker = TwinPicker(gui, None, refresh_s=0.02, discover=lambda _session, _timeout: list(seen[0]))
    try:
        def refreshed():
            version = picker.version
            return wait_until(lambda: picker.refresh() or picker.version > version, WAIT_S)

        assert refreshed() and picker.first_choice() is None
        picker.sync(None)
        assert gui.dropdown.value == NONE_FOUND
        seen[0] = [b, l_, quiet]
        assert wait_until(lambda: picker.refresh() and len(picker.twins) == 3, WAIT_S)
        assert picker.first_choice() is b
        picker.sync("b")
        assert gui.dropdown.options == (f"b {DASH} balls (pc1)", f"l {DASH} lamstf (pc2) [token]", f"q {DASH} not answering")
        assert gui.dropdown.value == f"b {DASH} balls (pc1)"
        gui.dropdown.pick(f"q {DASH} not answering")
        assert picker.take_pick() is None  # does not answer: nothing to show
        gui.dropdown.pick(f"l {DASH} lamstf (pc2) [token]")
        assert picker.take_pick() is l_ and picker.take_pick() is None
        picker.sync("l")
        seen[0] = [b]
        assert wait_until(lambda: picker.refresh() and "l" not in picker.twins, WAIT_S)
        picker.sync("l")
        assert gui.dropdown.options == (f"b {DASH} balls (pc1)", f"l {DASH} not seen") and gui.dropdown.value == f"l {DASH} not seen"
        assert picker.lost("l") is not None and picker.lost("b") is None and picker.lost("never") is None
        picker.sync("b")
        assert gui.dropdown.options == (f"b {DASH} balls (pc1)",)  # a twin gone is listed no more
    finally:
        picker.close()
