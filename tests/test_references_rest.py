"""Free references (``gains.free_references``, Table 2 rows beta and gamma) through the REST API,
on an in-process service: the same rule as the twin's, the same refusals naming the field."""

from __future__ import annotations

import math
import threading
import time

import pytest
from fastapi.testclient import TestClient

from server.live.api import create_app
from server.live.runtime import Runtime
from server.tools.experiments import ExperimentManager

MM = 1e-3


@pytest.fixture
def client():
    before = set(threading.enumerate())
    runtime = Runtime("balls", twin_id="references")
    runtime.start()
    try:
        with TestClient(create_app(runtime, ExperimentManager()), base_url="http://127.0.0.1") as http:
            assert http.put("/api/twin/mode", json={"mode": "indirect"}).status_code == 200
            yield http
    finally:
        runtime.stop()
    time.sleep(0.05)
    assert set(threading.enumerate()) <= before


def settings_now(http: TestClient) -> dict:
    """The twin's dotted settings once the commands sent so far are applied (next tick)."""
    deadline = time.monotonic() + 10.0
    tick = http.get("/api/twin").json()["tick"]
    while http.get("/api/twin").json()["tick"] <= tick + 1:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    return http.get("/api/twin/state").json()["settings"]


def test_the_catalog_says_which_setting_frees_the_derived_references(client):
    balls = next(r for r in client.get("/api/rigs").json() if r["name"] == "balls")
    indirect = next(m for m in balls["modes"] if m["name"] == "indirect")
    specs = {f"setpoint.{s['name']}": s for s in indirect["setpoints"]} | {f"gains.{g['name']}": g for g in indirect["gains"]}
    assert specs["setpoint.z1"]["derived"] and specs["setpoint.z1"]["freed_by"] == "gains.free_references"
    assert specs["gains.i0"]["derived"] and specs["gains.i0"]["freed_by"] == "gains.free_references"
    assert specs["gains.free_references"]["kind"] == "bool" and specs["gains.free_references"]["default"] == 0.0
    assert not specs["setpoint.z2"]["derived"] and specs["setpoint.z2"]["freed_by"] == ""
    assert "references_not_equilibrium" in [a["name"] for a in balls["alarms"]]


def test_by_default_setting_z1_in_indirect_is_409_naming_it(client):
    for method, path, body, field in (("PUT", "/api/twin/setpoint", {"z1": 17.44 * MM}, "setpoint.z1"),
                                      ("PATCH", "/api/twin/gains", {"i0": 0.40}, "gains.i0"),
                                      ("PATCH", "/api/twin/settings", {"setpoint.z1": 17.44 * MM}, "setpoint.z1")):
        answer = client.request(method, path, json=body)
        assert answer.status_code == 409 and answer.json()["field"] == field and "gains.free_references" in answer.json()["message"]


def test_with_the_switch_on_each_route_sets_the_references_and_the_alarm_says_so(client):
    # One PATCH of dotted settings: the switch and gamma's references together.
    answer = client.patch("/api/twin/settings", json={"setpoint.z1": 17.44 * MM, "gains.free_references": True, "gains.i0": 0.40,
                                                      "setpoint.z2": 35.80 * MM})
    assert answer.status_code == 200, answer.text
    settings = settings_now(client)
    assert settings["setpoint.z1"] == 17.44 * MM and settings["gains.i0"] == 0.40 and settings["gains.free_references"] == 1.0
    assert "references_not_equilibrium" in client.get("/api/twin").json()["alarms"]
    # Then each route on its own.
    assert client.put("/api/twin/setpoint", json={"z1": 17.30 * MM}).status_code == 200
    assert client.patch("/api/twin/gains", json={"i0": 0.39}).status_code == 200
    settings = settings_now(client)
    assert settings["setpoint.z1"] == 17.30 * MM and settings["gains.i0"] == 0.39
    # Off again: derived, and refused as input.
    assert client.patch("/api/twin/gains", json={"free_references": False}).status_code == 200
    settings = settings_now(client)
    assert settings["setpoint.z1"] != 17.30 * MM and math.isclose(settings["gains.i0"], 0.3948, abs_tol=1e-4)
    assert client.put("/api/twin/setpoint", json={"z1": 17.30 * MM}).status_code == 409


@pytest.mark.parametrize(("path", "body", "field"), [
    ("/api/twin/gains", {"free_references": 2}, "gains.free_references"),
    ("/api/twin/gains", {"free_references": "on"}, "gains.free_references"),
    ("/api/twin/settings", {"gains.free_references": True, "setpoint.z1": 0.05}, "setpoint.z1"),
    ("/api/twin/settings", {"gains.free_references": True, "setpoint.z1": "17.44"}, "setpoint.z1"),
    ("/api/twin/settings", {"gains.free_references": True, "gains.i0": 1.5}, "gains.i0"),
])
def test_bad_values_are_422_naming_the_field_and_change_nothing(client, path, body, field):
    before = settings_now(client)
    answer = client.patch(path, json=body)
    assert answer.status_code == 422 and answer.json()["field"] == field, answer.text
    assert settings_now(client) == before
