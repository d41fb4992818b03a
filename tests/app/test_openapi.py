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
    assert op["responses"]["422"]["content"] == {"application/problem+json": {}}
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
