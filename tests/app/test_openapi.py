"""Property-based checks of the OpenAPI schema with schemathesis: no 5xx."""

from __future__ import annotations

from typing import Any

import redis
import schemathesis
from hypothesis import HealthCheck, settings

from app.api.main import create_app
from tests.app.conftest import make_settings

# Jobs go to a parked queue that no worker serves, with small limits, so the
# generated requests are cheap. /v1/solve and /readyz are left out: with no
# worker serving that queue their designed answer is 503.
APP = create_app(make_settings(queue_name="dttgf-test-schemathesis", max_sites=200,
                               max_time_limit_s=5, sync_max_sites=10))
schema = schemathesis.openapi.from_asgi("/openapi.json", APP)


@schema.exclude(path="/v1/solve").exclude(path="/readyz").parametrize()
@settings(max_examples=15, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
def test_no_server_errors(case: Any, redis_client: redis.Redis) -> None:
    response = case.call()
    assert response.status_code < 500, (case, response.status_code, response.text[:500])


def test_the_schema_documents_fleets_and_exports() -> None:
    from typing import get_args

    from app.service.schemas import ExportFormat
    from dttgf_core.export import FORMATS, MEDIA_TYPES

    assert get_args(ExportFormat) == FORMATS
    doc = APP.openapi()
    op = doc["paths"]["/v1/jobs/{job_id}/result"]["get"]
    params = {p["name"]: p for p in op["parameters"]}
    fmt = params["format"]["schema"]
    enum = next(s["enum"] for s in fmt["anyOf"] if "enum" in s)
    assert tuple(enum) == FORMATS and params["format"]["description"]
    assert params["route"]["schema"]["anyOf"][0]["minimum"] == 0
    assert set(op["responses"]["200"]["content"]) == {*MEDIA_TYPES.values(), "application/zip"}
    assert op["responses"]["422"]["content"] == PROBLEM_CONTENT
    req = doc["components"]["schemas"]["PlanRequest"]
    example = req["examples"][0]
    assert example["vehicles"] and example["objective"] == "min_max"
    # The example is a valid request, and the schema names every vehicle field.
    from app.service.schemas import PlanRequest
    from dttgf_core.routing.spec import VEHICLE_KEYS

    assert PlanRequest(**example).vehicles
    assert set(doc["components"]["schemas"]["VehicleSpec"]["properties"]) == set(VEHICLE_KEYS)
    route = doc["components"]["schemas"]["RouteResult"]["properties"]
    assert "[lat, lon]" in route["coordinates"]["description"]


# ---------------------------------------------------------------- the document itself
DOC = APP.openapi()
OPERATIONS = [(path, method, op) for path, ops in DOC["paths"].items()
              for method, op in ops.items()]
PROBLEM_CONTENT = {"application/problem+json": {
    "schema": {"$ref": "#/components/schemas/Problem"}}}


def test_every_operation_is_tagged_and_described() -> None:
    declared = {t["name"] for t in DOC["tags"]}
    assert all(t.get("description") for t in DOC["tags"])
    for path, method, op in OPERATIONS:
        assert op.get("tags") and set(op["tags"]) <= declared, (method, path)
        assert len(op.get("description", "")) > 20, (method, path)


def test_every_error_response_is_a_problem() -> None:
    problem = DOC["components"]["schemas"]["Problem"]
    assert {"type", "title", "status", "detail", "field", "errors"} <= set(
        problem["properties"])
    seen = 0
    for path, method, op in OPERATIONS:
        for code, resp in op["responses"].items():
            if int(code) >= 400:
                seen += 1
                assert resp["content"] == PROBLEM_CONTENT, (method, path, code)
                assert resp["description"], (method, path, code)
    assert seen >= 10
    assert "HTTPValidationError" not in DOC["components"]["schemas"]


def test_the_request_examples_cover_both_site_kinds_and_are_accepted(
        redis_client: redis.Redis) -> None:
    from fastapi.testclient import TestClient

    from app.service.schemas import PlanRequest

    for path in ("/v1/jobs", "/v1/solve"):
        body = DOC["paths"][path]["post"]["requestBody"]["content"]["application/json"]
        examples = body["examples"]
        kinds = {PlanRequest(**e["value"]).kind for e in examples.values()}
        assert kinds == {"geo", "planar"}, path
    site_examples = DOC["components"]["schemas"]["Site"]["examples"]
    from app.service.schemas import Site

    assert {Site(**e).kind for e in site_examples} == {"geo", "planar"}
    with TestClient(APP) as c:  # the parked queue: accepted, never run
        for name, e in DOC["paths"]["/v1/jobs"]["post"]["requestBody"]["content"][
                "application/json"]["examples"].items():
            r = c.post("/v1/jobs", json=e["value"])
            assert r.status_code == 202, (name, r.text)


def test_docs_and_redoc_load_every_asset_from_this_server() -> None:
    import re

    from fastapi.testclient import TestClient

    with TestClient(APP) as c:
        for page, kinds in (("/docs", ("text/css", "javascript", "image/png")),
                            ("/redoc", ("javascript", "image/png"))):
            html = c.get(page).text
            assert "http://" not in html and "https://" not in html, page
            refs = re.findall(r'(?:src|href)="([^"]+)"', html)
            assert len(refs) >= len(kinds), (page, refs)
            for ref in refs:
                assert ref.startswith("/"), (page, ref)
                r = c.get(ref)
                assert r.status_code == 200 and len(r.content) > 1000, (page, ref)
            types = " ".join(c.get(ref).headers["content-type"] for ref in refs)
            assert all(k in types for k in kinds), (page, types)
        assert c.get("/openapi.json").json()["info"]["title"] == DOC["info"]["title"]


def test_framework_errors_are_problems_too() -> None:
    from fastapi.testclient import TestClient

    with TestClient(APP) as c:
        r = c.get("/v1/no-such-route")
        assert r.status_code == 404 and "/v1/no-such-route" in r.json()["detail"]
        r2 = c.put("/v1/solvers")
        assert r2.status_code == 405 and r2.headers["allow"] == "GET, OPTIONS"
        r3 = c.post("/v1/jobs", content=b"\xff\xfe{", headers={
            "content-type": "application/json"})
        assert r3.status_code == 400 and "UTF-8" in r3.json()["detail"]
        r4 = c.post("/v1/jobs", content=b"sites", headers={"content-type": "text/plain"})
        assert r4.status_code == 422 and "application/json" in r4.json()["detail"]
        for resp in (r, r2, r3, r4):
            assert resp.headers["content-type"] == "application/problem+json"
            body = resp.json()
            assert body["status"] == resp.status_code and body["title"] != "Error"


def test_the_schema_documents_api_keys_and_idempotency() -> None:
    assert DOC["components"]["securitySchemes"]["apiKey"] == {
        "type": "http", "scheme": "bearer",
        "description": DOC["components"]["securitySchemes"]["apiKey"]["description"]}
    for path, ops in DOC["paths"].items():
        for op in ops.values():
            # Optional ({}) while no key exists; health and the docs stay open.
            assert op.get("security") == ([{}, {"apiKey": []}] if path.startswith("/v1/")
                                          else None), path
    submit = DOC["paths"]["/v1/jobs"]["post"]
    (idem,) = [p for p in submit["parameters"] if p["name"] == "Idempotency-Key"]
    assert idem["in"] == "header" and "retry" in idem["description"]
    assert {"401", "409", "429"} <= set(submit["responses"])
    assert "Retry-After" in submit["responses"]["429"]["headers"]
