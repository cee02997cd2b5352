"""The REST API against what a web page the user happens to open, or a careless script, can send
(issue 12): a real ``maglev-twin serve`` on loopback, raw HTTP from ``http.client`` so that every
header is the test's own. Each refused request changes nothing (the twin is paused and stepped
around it, so a reset or a setpoint that slipped through would show)."""

from __future__ import annotations

import http.client
import json
from typing import Any

import pytest

from server.live.http_guard import MAX_JSON_DEPTH, json_depth
from tests.service import ServiceProcess

EVIL = "http://evil.example"


def send(service: ServiceProcess, method: str, path: str, body: bytes | None = None, headers: dict[str, str] | None = None,
         *, skip_host: bool = False) -> tuple[int, Any]:
    """(status, JSON body) of one request with exactly these headers (plus Host unless skipped)."""
    connection = http.client.HTTPConnection("127.0.0.1", service.api_port, timeout=10)
    try:
        connection.putrequest(method, "/api" + path, skip_host=skip_host, skip_accept_encoding=True)
        for name, value in (headers or {}).items():
            connection.putheader(name, value)
        if body is not None:
            connection.putheader("Content-Length", str(len(body)))
        connection.endheaders(body)
        response = connection.getresponse()
        data = response.read()
        return response.status, json.loads(data) if data and "json" in (response.getheader("content-type") or "") else data
    finally:
        connection.close()


JSON = {"Content-Type": "application/json"}


@pytest.fixture(scope="module")
def service():
    with ServiceProcess("--no-zenoh", twin_id="guard") as svc:
        svc.wait_ready()
        assert svc.request("PUT", "/twin/run", {"running": False})[0] == 200
        assert svc.request("PATCH", "/twin/params", {"sensor_noise": False})[0] == 200  # so that the PM sits still
        assert svc.request("POST", "/twin/reset")[0] == 200
        assert svc.request("POST", "/twin/step", {"ticks": 1500})[0] == 200  # the PM settles at 17.61 mm
        yield svc


def unchanged(service: ServiceProcess, action: Any) -> Any:
    """Run ``action``, step the paused twin a tick, and check neither a reset nor a setpoint
    nor a gain slipped through: the PM is where it was and the settings are the same."""
    before = service.get("/twin/state")
    result = action()
    assert service.request("POST", "/twin/step", {"ticks": 1})[0] == 200
    after = service.get("/twin/state")
    assert abs(after["channels"]["position/z1"] - before["channels"]["position/z1"]) < 1e-7  # a reset would put it at 17.0 mm
    assert after["settings"] == before["settings"] and after["pending_params"] == before["pending_params"]
    return result


def test_a_no_body_text_plain_reset_from_a_foreign_page_is_refused(service):
    status, body = unchanged(service, lambda: send(service, "POST", "/twin/reset", headers={"Content-Type": "text/plain", "Origin": EVIL}))
    assert status == 403 and body["field"] == "origin"


def test_a_json_write_from_a_foreign_page_is_refused_and_from_the_services_own_page_accepted(service):
    status, body = unchanged(service, lambda: send(service, "PUT", "/twin/setpoint", b'{"z1": 0.0175}', {**JSON, "Origin": EVIL}))
    assert status == 403 and body["field"] == "origin"
    for origin in ("null", f"http://127.0.0.1:{service.api_port + 1}"):  # a sandboxed frame; another port is another origin
        assert send(service, "PUT", "/twin/setpoint", b'{"z1": 0.0175}', {**JSON, "Origin": origin})[0] == 403
    own = f"http://127.0.0.1:{service.api_port}"  # Swagger UI at /docs is the service's own page
    assert send(service, "PUT", "/twin/setpoint", b'{"z1": 0.01761}', {**JSON, "Origin": own})[0] == 200


@pytest.mark.parametrize("host", ["rebind.evil.example", "rebind.evil.example:{port}", "127.0.0.1.evil.example"])
def test_a_host_header_that_is_not_ours_is_refused_for_reads_and_writes(service, host):
    host = host.format(port=service.api_port)
    status, body = send(service, "GET", "/twin", headers={"Host": host}, skip_host=True)
    assert status == 400 and body["field"] == "host"
    status, body = unchanged(service, lambda: send(service, "PUT", "/twin/setpoint", b'{"z1": 0.0175}', {**JSON, "Host": host}, skip_host=True))
    assert status == 400 and body["field"] == "host"


def test_the_names_we_are_bound_to_are_accepted_and_a_missing_or_doubled_host_is_not(service):
    for host in (f"127.0.0.1:{service.api_port}", f"localhost:{service.api_port}", "localhost", f"[::1]:{service.api_port}"):
        assert send(service, "GET", "/health", headers={"Host": host}, skip_host=True)[0] == 200, host
    assert send(service, "GET", "/health", skip_host=True)[0] == 400
    assert send(service, "GET", "/health", headers={"Host": "127.0.0.1", "host": "evil.example"}, skip_host=True)[0] == 400


@pytest.mark.parametrize("content_type", ["text/plain", "application/x-www-form-urlencoded", "multipart/form-data; boundary=x", None])
def test_writes_take_only_json(service, content_type):
    headers = {"Content-Type": content_type} if content_type else {}
    status, body = unchanged(service, lambda: send(service, "PUT", "/twin/setpoint", b'{"z1": 0.0175}', headers))
    assert status == 415 and body["field"] == "content-type"
    assert send(service, "PUT", "/twin/setpoint", b'{"z1": 0.01761}', {"Content-Type": "application/json; charset=utf-8"})[0] == 200
    assert send(service, "POST", "/twin/step", headers={})[0] == 200  # no body and no content type: a script's bare POST


def test_a_body_over_the_limit_is_refused_before_it_is_read_or_as_it_streams(service):
    big = b'{"rig": "balls", "commands": [' + b",".join([b'{"t": 0.1, "setpoint": {"z1": 0.0175}}'] * 40_000) + b"]}"
    assert len(big) > 1 << 20
    status, body = unchanged(service, lambda: send(service, "POST", "/experiments", big, JSON))
    assert status == 413 and body["field"] == "body"
    # Chunked, no Content-Length: refused once the stream passes the limit.
    connection = http.client.HTTPConnection("127.0.0.1", service.api_port, timeout=10)
    connection.request("POST", "/api/experiments", body=iter([big[i:i + 65536] for i in range(0, len(big), 65536)]),
                       headers={**JSON, "Transfer-Encoding": "chunked"}, encode_chunked=True)
    response = connection.getresponse()
    assert response.status == 413 and json.loads(response.read())["field"] == "body"
    connection.close()
    assert service.get("/health")["status"] == "ok"


@pytest.mark.parametrize("raw, field", [(b'{"z1": 0.5, "z1": 0.0176}', "z1"), (b'{"z1": 0.0176, "z1": 0.5}', "z1")])
def test_duplicate_keys_are_refused_naming_the_key_whichever_comes_last(service, raw, field):
    status, body = unchanged(service, lambda: send(service, "PUT", "/twin/setpoint", raw, JSON))
    assert status == 422 and body["field"] == field and "twice" in body["message"]
    nested = b'{"mode": "single", "gains.k1": 125, "gains.k1": 999}'
    status, body = unchanged(service, lambda: send(service, "PATCH", "/twin/settings", nested, JSON))
    assert status == 422 and body["field"] == "gains.k1"


WRITE_ROUTES = [("PUT", "/twin/setpoint"), ("PUT", "/twin/mode"), ("PATCH", "/twin/gains"), ("PATCH", "/twin/settings"),
                ("POST", "/twin/reset"), ("PUT", "/twin/run"), ("POST", "/experiments"), ("POST", "/sweeps")]


@pytest.mark.parametrize("method, path", WRITE_ROUTES)
def test_a_body_nested_too_deeply_is_refused_naming_the_body_on_every_write_route(service, method, path):
    """About 1000 levels of ``[`` (a 2 kB body) took the JSON parser past Python's recursion limit:
    500 with a traceback, on every write route (issue 25). Now 422 ``body``, and nothing changes."""
    for depth in (MAX_JSON_DEPTH + 1, 990, 1000, 100_000):
        for opener, closer in ((b"[", b"]"), (b'{"a":', b"}")):
            raw = opener * depth + b"1" + closer * depth
            status, body = unchanged(service, lambda raw=raw: send(service, method, path, raw, JSON))
            assert status == 422 and body["field"] == "body" and f"{depth} deep" in body["message"], (depth, status, body)
    if path != "/twin/reset":  # (a reset takes no body: this one would reset the twin)
        # At the limit, the body passes the guard and the route says what is wrong with it.
        status, body = unchanged(service, lambda: send(service, method, path, b"[" * MAX_JSON_DEPTH + b"]" * MAX_JSON_DEPTH, JSON))
        assert status == 422 and "deep" not in body["message"], body
    # Brackets inside strings are text, not nesting.
    assert json_depth(b'{"z1": "' + b"[" * 5000 + b'"}') == 1 and json_depth(rb'["\\", "]", "\"]"]') == 1
    assert service.get("/health")["status"] == "ok"


def test_with_a_token_the_scheme_is_case_insensitive_and_auth_comes_before_the_body():
    with ServiceProcess("--no-zenoh", "--token", "s3cret", twin_id="guard-token") as svc:
        for scheme in ("Bearer", "bearer", "BEARER"):
            status, _ = send(svc, "PUT", "/twin/setpoint", b'{"z1": 0.01761}', {**JSON, "Authorization": f"{scheme} s3cret"})
            assert status == 200, scheme
        # A malformed body without the token: 401, not 422 (nothing is said about the body).
        status, body = send(svc, "PUT", "/twin/setpoint", b'{"z1": "high"', JSON)
        assert status == 401 and body["field"] == "authorization"
        status, _ = send(svc, "PUT", "/twin/setpoint", b'{"z1": 0.0175}', {**JSON, "Authorization": "Basic czNjcmV0"})
        assert status == 401
        status, _ = send(svc, "PUT", "/twin/setpoint", b'{"z1": 0.0175}', {**JSON, "Authorization": "Bearer wrong"})
        assert status == 401
