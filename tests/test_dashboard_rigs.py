"""The dashboard of a runtime in this process, in Debian's chromium: LAMSTF's and the Angstrom's,
a rig without a scene, typing into its fields, alarms and injected faults."""

from __future__ import annotations

import re
import time

import pytest

from tests.browser import (
    SLOW_PAGE,
    WAIT_MS,
    WAIT_S,
    canvas_busy_fraction,
    commands_since,
    dashboard_page,
    live_dashboard,
    plot_state,
    plots_filled,
    save_screenshot,
    type_number,
    type_slowly,
    wait_until,
)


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
        with dashboard_page(browser, f"http://127.0.0.1:{dashboard.port}/", throttle=SLOW_PAGE, errors=errors) as page:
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


def test_a_calibrated_param_typed_in_plant_as_built_takes_effect_at_the_reset(browser):
    """Balls: ``m1 [g]`` in the collapsed "Plant as built" folder, typed and Entered: the twin
    has it pending (not yet active), the panel says it takes effect at the next Reset, and the
    field keeps the typed value; Reset twin makes it active, and the PM then hangs lower."""
    from playwright.sync_api import expect

    errors: list[str] = []
    with live_dashboard("balls", "built-dash") as (runtime, dashboard):
        with dashboard_page(browser, f"http://127.0.0.1:{dashboard.port}/", errors=errors) as page:
            page.get_by_text("Plant as built", exact=True).click()  # the folder is collapsed by default
            type_number(page, "m1_kg [g]", "2.8")
            assert wait_until(lambda: runtime.latest()["pending_params"].get("params.m1_kg") == pytest.approx(0.0028), WAIT_S), runtime.latest()
            assert runtime.latest()["settings"]["params.m1_kg"] == pytest.approx(0.0026198, rel=1e-4)  # still the paper's until the reset
            expect(page.get_by_text("m1_kg takes effect at the next Reset.")).to_be_visible(timeout=WAIT_MS)
            expect(page.get_by_label("m1_kg [g]", exact=True)).to_have_value(re.compile(r"^2\.8$"), timeout=WAIT_MS)
            reference = runtime.latest()["settings"]["setpoint.z1"]
            page.get_by_role("button", name="Reset twin").click()
            assert wait_until(lambda: runtime.latest()["settings"]["params.m1_kg"] == pytest.approx(0.0028), WAIT_S), runtime.latest()
            assert not runtime.latest()["pending_params"]
            # 7 % heavier, under the paper's PD (no integral): it settles ~0.2 mm below its reference
            assert wait_until(lambda: runtime.latest()["channels"]["position/z1"] > reference + 1e-4, WAIT_S), runtime.latest()["channels"]
            expect(page.get_by_label("m1_kg [g]", exact=True)).to_have_value(re.compile(r"^2\.8$"), timeout=WAIT_MS)
        assert not errors, errors
