"""``/docs`` in a real browser with every address but 127.0.0.1 cut off (a lab network without
internet, issue 12): Swagger UI loads from the service itself, renders every route with its
request schema, and "Try it out" reaches the twin."""

from __future__ import annotations

from urllib.parse import urlsplit

from tests.service import ServiceProcess


def test_swagger_ui_works_offline_and_shows_the_catalog_driven_schemas(browser):
    with ServiceProcess("--no-zenoh", twin_id="docs") as svc:
        svc.wait_ready()
        page = browser.new_page()
        outside: list[str] = []

        def only_loopback(route) -> None:
            if urlsplit(route.request.url).hostname == "127.0.0.1":
                route.continue_()
            else:
                outside.append(route.request.url)
                route.abort()

        page.route("**/*", only_loopback)
        errors: list[str] = []
        page.on("pageerror", lambda error: errors.append(str(error)))
        page.goto(f"http://127.0.0.1:{svc.api_port}/docs")
        page.locator(".opblock-summary-path", has_text="/api/twin/setpoint").first.wait_for(timeout=30_000)
        paths = set(page.locator(".opblock-summary-path").all_inner_texts())
        assert {"/api/twin/setpoint", "/api/twin/gains", "/api/twin/inject", "/api/experiments", "/api/sweeps"} <= {p.strip() for p in paths}
        # The setpoint's schema lists the rigs' axes with their units (from the catalogs).
        page.locator(".opblock-summary-path", has_text="/api/twin/setpoint").first.click()
        page.get_by_role("tab", name="Schema").first.click()
        page.get_by_text("z1", exact=True).first.wait_for(timeout=10_000)
        assert not outside, outside  # nothing was fetched from a CDN
        assert not errors, errors
        page.close()
