"""The REST API fuzzed against its own OpenAPI schema (issues 12 and 25), on a real service of each
rig over HTTP: schemathesis generates schema-valid and schema-invalid requests for every route (a
bounded number each) and runs every check it has, as ``schemathesis.toml`` at the repository's
root configures them (``st run URL/openapi.json`` from there runs the same). No 5xx; every
status, header and body as the schema declares; a schema-valid request accepted (or 409: it
fits after a mode or rig switch) and a schema-invalid one refused; the ``Allow`` of a 405 lists
the path's methods; and every refused request leaves the twin as it was (its rig, mode,
settings, pending params, run state)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.service import ServiceProcess

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, Phase, given, settings  # noqa: E402  (after the importorskip)
from hypothesis.errors import Unsatisfiable  # noqa: E402
from schemathesis import GenerationMode  # noqa: E402
from schemathesis.config import SchemathesisConfig  # noqa: E402

CONFIG = Path(__file__).resolve().parents[1] / "schemathesis.toml"
EXAMPLES = 6
"""Per route, generation mode and rig: ~23 routes x 2 x 6 requests, 8-15 s a rig. (`st run`
from the repository's root, with its coverage phase, sends about 6,000 a rig in a minute.)"""
LAST = ("PUT /api/twin/rig",)
"""Fuzzed after the others, here only (``schemathesis.toml`` leaves it out of ``st run``): a
schema-valid body switches the twin to another rig, whose document then differs from the one the
run read."""


def config() -> SchemathesisConfig:
    """``schemathesis.toml``, with every route it leaves out put back (``LAST``)."""
    loaded = SchemathesisConfig.from_path(CONFIG)
    for operation in loaded.projects.default.operations.operations:
        operation.enabled = True
    return loaded


@pytest.fixture(scope="module", params=["balls", "lamstf", "angstrom"])
def service(request):
    with ServiceProcess("--no-zenoh", "--rig", request.param, twin_id=f"fuzz-{request.param}") as svc:
        svc.wait_ready()
        yield svc


def snapshot(service: ServiceProcess) -> dict:
    twin, state = service.get("/twin"), service.get("/twin/state")
    return {"rig": twin["rig"], "mode": twin["mode"], "running": twin["running"], "speed": twin["speed"],
            "settings": state["settings"], "pending": state["pending_params"]}


def test_the_openapi_document_and_its_examples_are_the_twins_rig(service):
    """``/docs`` on an Angstrom twin showed balls' examples, which that twin refused (issue 25):
    each write route's example is the rig's own and the twin accepts it; the names, modes and
    speeds are the rig's. A 405 lists every method of its path (GET and POST at /api/experiments)."""
    import json
    import urllib.request

    twin = service.get("/twin")
    document = json.load(urllib.request.urlopen(f"http://127.0.0.1:{service.api_port}/openapi.json", timeout=30))
    assert f"This twin's rig: {twin['rig']}" in document["info"]["description"]
    info = next(r for r in service.get("/rigs") if r["name"] == twin["rig"])
    mode_body = document["paths"]["/api/twin/mode"]["put"]["requestBody"]["content"]["application/json"]
    assert mode_body["schema"]["properties"]["mode"]["enum"] == sorted(m["name"] for m in info["modes"])
    run_body = document["paths"]["/api/twin/run"]["put"]["requestBody"]["content"]["application/json"]
    assert run_body["schema"]["properties"]["speed"]["anyOf"][0]["maximum"] == info["max_speed"]
    tried = 0
    for path, methods in document["paths"].items():
        for method, operation in methods.items():
            example = operation.get("requestBody", {}).get("content", {}).get("application/json", {}).get("example")
            if example is None or path.endswith(("/rig", "/reset")):
                continue
            status, body = service.request(method.upper(), path.removeprefix("/api"), example)
            assert status in (200, 202), (path, example, body)
            tried += 1
    assert tried >= 11
    from server.live.api.schemas import BRANCH_MAX_S
    from server.tools.experiments import MAX_EXPERIMENT_S

    assert BRANCH_MAX_S == MAX_EXPERIMENT_S  # a what-if is an experiment from a rebuilt state
    request = urllib.request.Request(f"http://127.0.0.1:{service.api_port}/api/experiments", method="OPTIONS")
    with pytest.raises(urllib.error.HTTPError) as refused:
        urllib.request.urlopen(request, timeout=30)
    assert refused.value.code == 405 and refused.value.headers["Allow"] == "GET, POST"


def test_every_route_passes_every_schemathesis_check_and_a_refusal_changes_nothing(service):
    base = f"http://127.0.0.1:{service.api_port}"
    schema = schemathesis.openapi.from_url(f"{base}/openapi.json", config=config())
    failures: list[str] = []
    calls = [0]

    def fuzz(label: str, mode: GenerationMode, strategy) -> None:
        @settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), phases=[Phase.generate],
                  database=None, derandomize=True)
        @given(case=strategy)
        def run(case) -> None:
            before = snapshot(service)
            response = case.call(base_url=base, timeout=30)
            calls[0] += 1
            try:
                case.validate_response(response)  # every check that schemathesis.toml enables for this route
            except (Exception, BaseExceptionGroup) as error:  # collect them all, with the request that caused each
                failures.append(f"{label} {mode.value}: {type(error).__name__}: {str(error)[:400]}\n  {case.as_curl_command()[:300]}")
                return
            if response.status_code >= 400 and snapshot(service) != before:
                failures.append(f"{label}: a refused request ({response.status_code}) changed the twin\n  {case.as_curl_command()[:300]}")

        try:
            run()
        except Unsatisfiable:  # nothing of the route can be made invalid (GET /health has no input)
            assert mode == GenerationMode.NEGATIVE, label

    operations = sorted((result.ok() for result in schema.get_all_operations()), key=lambda op: op.label in LAST)
    for operation in operations:
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
            fuzz(operation.label, mode, operation.as_strategy(generation_mode=mode))
    assert calls[0] > 100
    # One example per (route, kind of failure), so that the report shows every distinct one.
    distinct = {(f.split(":")[0], tuple(re.findall(r"- (ST\d+ [^\n]+)", f)) or f[:80]): f for f in failures}
    assert not failures, f"{len(failures)} failures, {len(distinct)} distinct:\n" + "\n".join(distinct.values())
    health = service.get("/health")
    assert health["status"] == "ok" and health["ready"]
