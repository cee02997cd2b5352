"""Every plot of every mode of every rig draws its data, in Debian's chromium (a file of its own:
the suite's longest, it runs beside the other dashboard tests)."""

from __future__ import annotations

import math
import re

import pytest

from tests.browser import (
    WAIT_S,
    check_every_plot_draws,
    dashboard_page,
    live_dashboard,
    plots_drawn,
    save_screenshot,
    show_tab,
    wait_until,
)

FOUND_BLANK = {("balls", "single"): ("Errors", "errors"), ("angstrom", "velocity"): ("Positions", "x position")}
"""(rig, mode) -> (tab, plot title) of the plots a user found blank: one series with no data in
the mode (the target's error, a position setpoint), NaN, made uPlot's range NaN."""


def check_named_plot_draws_and_its_legend_reads(page, tab: str, title: str) -> None:
    """The plot ``title`` (its start) in ``tab`` draws its trace, and its legend gives the value
    under the cursor (without a cursor it reads "--")."""
    show_tab(page, tab)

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
                show_tab(page)
                save_screenshot(page, f"dashboard-modes-{rig}-{mode}.png")
    assert not failures, failures
    assert not errors, errors
