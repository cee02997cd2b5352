"""The REST API fuzzed against its own OpenAPI schema (issue 12), on a real service over HTTP:
schemathesis generates schema-valid and schema-invalid requests for every route (a bounded
number each). No 5xx, every status and body as the schema declares, and every rejected request
leaves the twin as it was (its rig, mode, settings, pending params, run state)."""

from __future__ import annotations

import re

import pytest

from tests.service import ServiceProcess

schemathesis = pytest.importorskip("schemathesis")
from hypothesis import HealthCheck, Phase, given, settings  # noqa: E402  (after the importorskip)
from hypothesis.errors import Unsatisfiable  # noqa: E402
from schemathesis import GenerationMode  # noqa: E402
from schemathesis.checks import not_a_server_error  # noqa: E402
from schemathesis.specs.openapi.checks import (  # noqa: E402
    content_type_conformance,
    response_schema_conformance,
    status_code_conformance,
)

EXAMPLES = 20
"""Per route and generation mode: ~20 routes x 2 x 20 requests, about half a minute."""
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_schema_conformance]


@pytest.fixture(scope="module")
def service():
    with ServiceProcess("--no-zenoh", twin_id="fuzz") as svc:
        svc.wait_ready()
        yield svc


def snapshot(service: ServiceProcess) -> dict:
    twin, state = service.get("/twin"), service.get("/twin/state")
    return {"rig": twin["rig"], "mode": twin["mode"], "running": twin["running"], "speed": twin["speed"],
            "settings": state["settings"], "pending": state["pending_params"]}


def test_every_route_answers_schema_fuzzing_without_5xx_or_a_change_when_it_refuses(service):
    base = f"http://127.0.0.1:{service.api_port}"
    schema = schemathesis.openapi.from_url(f"{base}/openapi.json")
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
                case.validate_response(response, checks=CHECKS)
            except (Exception, BaseExceptionGroup) as error:  # collect them all, with the request that caused each
                failures.append(f"{label} {mode.value}: {type(error).__name__}: {str(error)[:400]}\n  {case.as_curl_command()[:300]}")
                return
            if response.status_code >= 400 and snapshot(service) != before:
                failures.append(f"{label}: a refused request ({response.status_code}) changed the twin\n  {case.as_curl_command()[:300]}")

        try:
            run()
        except Unsatisfiable:  # nothing of the route can be made invalid (GET /health has no input)
            assert mode == GenerationMode.NEGATIVE, label

    for result in schema.get_all_operations():
        operation = result.ok()
        for mode in (GenerationMode.POSITIVE, GenerationMode.NEGATIVE):
            fuzz(operation.label, mode, operation.as_strategy(generation_mode=mode))
    assert calls[0] > 100
    # One example per (route, kind of failure), so that the report shows every distinct one.
    distinct = {(f.split(":")[0], tuple(re.findall(r"- (ST\d+ [^\n]+)", f)) or f[:80]): f for f in failures}
    assert not failures, f"{len(failures)} failures, {len(distinct)} distinct:\n" + "\n".join(distinct.values())
    health = service.get("/health")
    assert health["status"] == "ok" and health["ready"]
