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
