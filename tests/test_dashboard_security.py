"""The dashboard's websocket guard (web/guard.py) against real ``maglev-twin serve`` processes:
foreign origins and missing tokens are refused on the upgrade (the ``websockets`` client
library, as a hostile page or script would connect), the dashboard's own page still works in
Debian's chromium, and the viser internals the guard hooks into are checked explicitly."""

from __future__ import annotations

import http.client
import inspect
import re
import socket
from pathlib import Path

import pytest
import viser

from server.wire.origins import normalize_origin
from tests.browser import WAIT_MS, WAIT_S, blank_page, dashboard_page, restore_defaults, type_number, wait_until
from tests.service import ServiceProcess, free_port, port_is_free
from web.guard import Guard, dashboard_url

TOKEN = "SECRET-tok/en"  # a '/' checks the quoting in the printed URL
FRIEND = "http://friend.example"
NO_ENV_TOKEN = {"MAGLEV_TWIN_TOKEN": ""}


def probe(url: str, *, origin: str | None = None, headers: dict[str, str] | None = None) -> int | str:
    """``"open"`` when the viser websocket at ``url`` accepts us (and sends its first message),
    else the HTTP status of the refused upgrade. (The sync client: Playwright's sync API owns
    this thread's event loop.)"""
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    try:
        with connect(url, origin=origin, additional_headers=headers, subprotocols=[f"viser-v{viser.__version__}"], open_timeout=WAIT_S) as ws:
            assert ws.subprotocol == f"viser-v{viser.__version__}"
            ws.recv(timeout=WAIT_S)  # viser's handler took the connection
            return "open"
    except InvalidStatus as refused:
        return refused.response.status_code


def http_get(port: int, path: str, headers: dict[str, str] | None = None) -> tuple[int, dict[str, str], str]:
    """(status, headers, start of the body) of one GET, redirects not followed."""
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    try:
        conn.request("GET", path, headers=headers or {})
        response = conn.getresponse()
        return response.status, {k.lower(): v for k, v in response.getheaders()}, response.read(2000).decode(errors="replace")
    finally:
        conn.close()


def printed_dashboard_url(svc: ServiceProcess) -> str:
    """The dashboard URL of the banner (printed before /health answers, so already written)."""
    printed = svc.stderr
    if match := re.search(r"^\s+dashboard\s+(\S+)", printed, re.MULTILINE):
        return match.group(1)
    raise AssertionError(f"no dashboard URL in the banner: {printed}")


@pytest.fixture(scope="module")
def pages_port():
    """Another web server on loopback with a blank page: where the foreign page comes from.
    (Chromium itself refuses a public page's websocket to loopback; the attack it lets
    through starts from a local origin, another port here, and the guard must refuse it.)"""
    import threading
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    class Blank(BaseHTTPRequestHandler):
        def do_GET(self):
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.end_headers()
            self.wfile.write(b"<html><body>another page</body></html>")

        def log_message(self, *args):
            pass

    server = ThreadingHTTPServer(("127.0.0.1", 0), Blank)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    yield server.server_address[1]
    server.shutdown()
    server.server_close()


@pytest.fixture(scope="module")
def open_svc(pages_port):
    """No token (loopback); two more origins allowed: FRIEND, and the pages server as localhost."""
    allowed = ["--dashboard-origin", FRIEND + "/", "--dashboard-origin", f"http://localhost:{pages_port}"]
    with ServiceProcess("--no-zenoh", *allowed, twin_id="sec", dashboard=True, env=NO_ENV_TOKEN) as svc:
        svc.banner_url = printed_dashboard_url(svc)
        yield svc


@pytest.fixture(scope="module")
def token_module_svc():
    with ServiceProcess("--no-zenoh", "--token", TOKEN, twin_id="sectok", dashboard=True, env=NO_ENV_TOKEN) as svc:
        svc.banner_url = printed_dashboard_url(svc)
        yield svc


@pytest.fixture
def token_svc(token_module_svc):
    """The module's token service, returned to the catalog's defaults before the test and after it."""
    bearer = {"Authorization": f"Bearer {TOKEN}"}
    restore_defaults(token_module_svc, headers=bearer)
    yield token_module_svc
    restore_defaults(token_module_svc, headers=bearer)


# ------------------------------------------------------------------ the hook into viser itself
def test_the_viser_internals_the_guard_hooks_into_are_unchanged():
    """If this fails, viser changed: re-read web/guard.py's docstring and re-check the hook
    (serve_viser refuses to start an unguarded dashboard, so the failure will not be silent)."""
    import websockets.asyncio.server
    from viser.infra import _infra

    version = tuple(int(part) for part in re.findall(r"\d+", viser.__version__)[:3])
    assert (1, 1, 1) <= version < (1, 2), f"web/guard.py was checked against viser 1.1.x, this is {viser.__version__}"
    worker = inspect.getsource(_infra.WebsockServer._background_worker)
    assert "websockets.asyncio.server.serve(" in worker and "def viser_http_server(" in worker
    assert re.search(r"process_request=\(?\s*viser_http_server", worker)
    assert "origins=" not in worker  # viser still vets no Origin itself
    assert callable(websockets.asyncio.server.serve)
    # Why a cookie: the client builds its websocket URL from the page URL without the query
    # (the sources ship next to the compressed build).
    app = (Path(viser.__file__).parent / "client" / "src" / "App.tsx").read_text()
    default_server = app[app.index("const getDefaultServerFromUrl"):][:400]
    assert 'split("?")[0]' in default_server


def test_the_guard_fails_closed_when_viser_no_longer_takes_the_hook(monkeypatch):
    import web.guard

    port = free_port()
    monkeypatch.setattr(web.guard, "VISER_PROCESS_REQUEST", "a_name_viser_does_not_use")
    with pytest.raises(RuntimeError, match="guard"):
        web.guard.serve_viser("127.0.0.1", port)
    assert wait_until(lambda: port_is_free(port), WAIT_S), "the unguarded viser server was left running"


def test_a_guarded_server_in_process_refuses_a_foreign_origin():
    from web.guard import serve_viser

    server = serve_viser("127.0.0.1", free_port())
    try:
        url = f"ws://127.0.0.1:{server.get_port()}"
        assert probe(url, origin="http://evil.example") == 403
        assert probe(url, origin=f"http://127.0.0.1:{server.get_port()}") == "open"
    finally:
        server.stop()


# ------------------------------------------------------------------------------ pure helpers
def test_origins_are_normalized_as_browsers_send_them():
    assert normalize_origin("HTTP://Friend.Example:80/") == "http://friend.example"
    assert normalize_origin("https://h.example:8443") == "https://h.example:8443"
    assert normalize_origin("http://[::1]:8080") == "http://[::1]:8080"
    for bad in ("ftp://x", "friend.example", "http://x/path", "http://x:99999", "null"):
        with pytest.raises(ValueError):
            normalize_origin(bad)
    assert dashboard_url("0.0.0.0", 8080) == "http://127.0.0.1:8080/"
    assert dashboard_url("::1", 8080, "a/b c") == "http://[::1]:8080/?token=a%2Fb%20c"


def test_own_origin_means_same_host_and_port_as_the_request_on_a_name_nobody_else_can_rebind():
    guard = Guard("127.0.0.1", [FRIEND])
    assert guard.origin_allowed("http://127.0.0.1:8080", "127.0.0.1:8080")
    assert guard.origin_allowed("http://localhost:8080", "localhost:8080")
    assert guard.origin_allowed("http://localhost:9000", "localhost:9000")  # ssh -L 9000:localhost:8080
    assert guard.origin_allowed(FRIEND, "127.0.0.1:8080")
    assert not guard.origin_allowed("http://127.0.0.1:3000", "127.0.0.1:8080")  # another local web app
    assert not guard.origin_allowed("http://evil.example:8080", "evil.example:8080")  # DNS rebinding
    assert not guard.origin_allowed("null", "127.0.0.1:8080")
    assert not guard.origin_allowed("http://127.0.0.1:8080", None)
    wildcard = Guard("0.0.0.0")
    here = socket.gethostname().lower()
    assert wildcard.origin_allowed(f"http://{here}:8080", f"{here}:8080")
    assert wildcard.origin_allowed("http://192.168.1.5:8080", "192.168.1.5:8080")
    assert Guard("twin.lab.example").origin_allowed("https://twin.lab.example", "twin.lab.example")


def test_a_dashboard_bound_off_loopback_gets_a_token():
    from server.settings import ServiceSettings, resolve_token

    assert ServiceSettings(host="127.0.0.1").resolved_token() is None
    assert len(ServiceSettings(host="127.0.0.1", dashboard_host="0.0.0.0").resolved_token()) > 16
    assert ServiceSettings(host="127.0.0.1", dashboard_host="0.0.0.0", dashboard=False).resolved_token() is None
    assert ServiceSettings(host="0.0.0.0", token="abc").resolved_token() == "abc"
    assert resolve_token(None, ["127.0.0.1"]) is None and len(resolve_token(None, ["0.0.0.0"])) > 16


# ------------------------------------------------------------------------------- no token
def test_a_foreign_origin_is_refused_and_the_dashboards_own_is_accepted(open_svc):
    port = open_svc.viser_port
    url = f"ws://127.0.0.1:{port}"
    assert open_svc.banner_url == f"http://127.0.0.1:{port}/"
    assert probe(url, origin="http://evil.example") == 403
    assert probe(url, origin=f"http://127.0.0.1:{free_port()}") == 403  # another port on the same host
    assert probe(url, origin="null") == 403  # a file:// page or a sandboxed frame
    assert probe(url, origin=f"http://127.0.0.1:{port}") == "open"
    assert probe(f"ws://localhost:{port}", origin=f"http://localhost:{port}") == "open"
    assert probe(url, origin=FRIEND) == "open"  # --dashboard-origin
    assert probe(url) == "open"  # no Origin: not a browser; no token needed on loopback


def test_the_dashboards_own_page_works_in_chromium_and_another_page_cannot_reach_it(browser, open_svc, pages_port):
    with dashboard_page(browser, open_svc.viser_url):
        pass

    # The attack itself: another page, in the same browser, opening the websocket. The same
    # page under an allowed origin is the control: the browser connects, the guard decides.
    script = """async ([url, protocol]) => await new Promise((resolve) => {
        const ws = new WebSocket(url, [protocol]);
        ws.onopen = () => { ws.close(); resolve("open"); };
        ws.onerror = () => resolve("refused");
        setTimeout(() => resolve("timeout"), 60000);
    })"""
    outcomes = {}
    for origin in (f"http://127.0.0.1:{pages_port}", f"http://localhost:{pages_port}"):
        with blank_page(browser) as other:
            other.goto(f"{origin}/")
            outcomes[origin] = other.evaluate(script, [f"ws://127.0.0.1:{open_svc.viser_port}/", f"viser-v{viser.__version__}"])
    assert outcomes == {f"http://127.0.0.1:{pages_port}": "refused", f"http://localhost:{pages_port}": "open"}


# ---------------------------------------------------------------------------------- token
def test_with_a_token_the_websocket_needs_it(token_svc):
    port = token_svc.viser_port
    own = f"http://127.0.0.1:{port}"
    url = f"ws://127.0.0.1:{port}/"
    assert probe(url, origin=own) == 401
    assert probe(url + "?token=wrong", origin=own) == 401
    assert probe(url, origin=own, headers={"Cookie": "maglev_twin_dashboard_0123456789ab=forged"}) == 401
    assert probe(url) == 401  # no Origin does not exempt a script from the token
    assert probe(url + f"?token={TOKEN.replace('/', '%2F')}", origin="http://evil.example") == 403  # the token does not excuse the origin
    assert probe(url + f"?token={TOKEN.replace('/', '%2F')}", origin=own) == "open"
    assert probe(url, headers={"Authorization": f"Bearer {TOKEN}"}) == "open"  # a script with the token

    # The page: without the token a short 401 text; with it, a redirect to "/" that sets the
    # session cookie, which then opens both the page and the websocket.
    status, _, body = http_get(port, "/")
    assert status == 401 and "needs its token" in body
    assert http_get(port, "/?token=wrong")[0] == 401
    status, headers, _ = http_get(port, f"/?token={TOKEN.replace('/', '%2F')}&darkMode")
    assert status == 303 and headers["location"] == "/?darkMode="
    cookie = headers["set-cookie"].split(";")[0]
    assert TOKEN not in cookie and "HttpOnly" in headers["set-cookie"] and "SameSite=Lax" in headers["set-cookie"]
    status, headers, _ = http_get(port, "/", {"Cookie": f"other=1; {cookie}"})
    assert status == 200 and headers["content-type"].startswith("text/html")
    assert probe(url, origin=own, headers={"Cookie": cookie}) == "open"


def test_with_a_token_the_printed_url_opens_a_working_dashboard_and_the_bare_one_does_not(browser, token_svc):
    from playwright.sync_api import expect

    port = token_svc.viser_port
    assert token_svc.banner_url == f"http://127.0.0.1:{port}/?token=SECRET-tok%2Fen"
    with dashboard_page(browser, token_svc.banner_url) as page:
        assert "token" not in page.url  # the redirect took it out of the address bar
        type_number(page, "z1 [mm]", "17.5")
        assert wait_until(lambda: token_svc.get("/twin/state")["settings"]["setpoint.z1"] == pytest.approx(0.0175), WAIT_S), (
            token_svc.get("/twin/state")["settings"])
        page.reload()  # the session cookie keeps it working
        expect(page.get_by_text("Connected", exact=True)).to_be_visible(timeout=WAIT_MS)

    for bare in (token_svc.viser_url, f"{token_svc.viser_url}?token=wrong"):
        with blank_page(browser) as stranger:  # a fresh context: no cookie
            response = stranger.goto(bare)
            assert response is not None and response.status == 401
            expect(stranger.get_by_text(re.compile("needs its token"))).to_be_visible(timeout=WAIT_MS)
            assert stranger.get_by_text("Connected", exact=True).count() == 0
    assert token_svc.get("/twin/state")["settings"]["setpoint.z1"] == pytest.approx(0.0175)
