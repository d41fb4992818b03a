"""Malformed requests get a 4xx problem+json naming the field, never a 5xx."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import redis
from fastapi.testclient import TestClient

from app.api.main import create_app
from tests.app.conftest import make_settings

OK = [{"x": 0, "y": 0}, {"x": 1, "y": 1}]


@pytest.fixture(scope="module")
def small(redis_client: redis.Redis) -> Iterator[TestClient]:
    # A parked queue: nothing here is meant to run.
    s = make_settings(queue_name="dttgf-test-validation", max_sites=50, sync_max_sites=10,
                      max_body_bytes=20_000, max_time_limit_s=100)
    with TestClient(create_app(s)) as c:
        yield c


CASES = [
    ({}, 422, "sites"),
    ({"sites": []}, 422, "sites"),
    ({"sites": "abc"}, 422, "sites"),
    ({"sites": [{}]}, 422, "sites[0]"),
    ({"sites": [{"lat": 10}]}, 422, "sites[0]"),
    ({"sites": [{"x": 1}]}, 422, "sites[0]"),
    ({"sites": [{"lat": 95, "lon": 0}]}, 422, "sites[0].lat"),
    ({"sites": [{"lat": -90.5, "lon": 0}]}, 422, "sites[0].lat"),
    ({"sites": [{"lat": 0, "lon": 181}]}, 422, "sites[0].lon"),
    ({"sites": [{"lat": "north", "lon": 0}]}, 422, "sites[0].lat"),
    ({"sites": [{"x": "NaN", "y": 0}]}, 422, "sites[0].x"),
    ({"sites": [{"x": 1, "y": "Infinity"}]}, 422, "sites[0].y"),
    ({"sites": [{"x": 1, "y": 2, "lat": 3, "lon": 4}]}, 422, "sites[0]"),
    ({"sites": [{"lat": 1, "lon": 2}, {"x": 1, "y": 2}]}, 422, "sites"),
    ({"sites": [{"id": "a", "x": 0, "y": 0}, {"id": "a", "x": 1, "y": 1}]}, 422, "sites"),
    ({"sites": [{"id": "a", "x": 0, "y": 0}, {"x": 1, "y": 1}]}, 422, "sites"),
    ({"sites": [{"id": "", "x": 0, "y": 0}]}, 422, "sites[0].id"),
    ({"sites": [{"x": 0, "y": 0, "z": 1}]}, 422, "sites[0].z"),
    ({"sites": OK, "solver": "nope"}, 422, "solver"),
    ({"sites": OK, "decoder": "nope"}, 422, "decoder"),
    ({"sites": OK, "time_limit_s": -1}, 422, "time_limit_s"),
    ({"sites": OK, "time_limit_s": 0}, 422, "time_limit_s"),
    ({"sites": OK, "time_limit_s": 1000}, 422, "time_limit_s"),
    ({"sites": OK, "seed": -3}, 422, "seed"),
    ({"sites": OK, "seed": 2**40}, 422, "seed"),
    ({"sites": OK, "warmup": "maybe"}, 422, "warmup"),
    ({"sites": OK, "home": 7}, 422, "home"),
    ({"sites": OK, "home": "nowhere"}, 422, "home"),
    ({"sites": OK, "solver_params": {"k": 0}}, 422, "solver_params"),
    ({"sites": OK, "decoder_params": {"bogus": 1}}, 422, "decoder_params.bogus"),
    # Host-only parameters of the learned solvers: a client must not pick files.
    ({"sites": OK, "solver": "pomo", "solver_params": {"checkpoint": "/etc/passwd"}}, 422,
     "solver_params.checkpoint"),
    ({"sites": OK, "solver": "gcn", "solver_params": {"device": "cuda"}}, 422,
     "solver_params.device"),
    ({"sites": OK, "solver": "gcn", "solver_params": {"batch_size": 0}}, 422, "solver_params"),
    ({"sites": OK, "colour": "red"}, 422, "colour"),
    ({"sites": [{"x": i, "y": 0} for i in range(51)]}, 413, "sites"),
]


@pytest.mark.parametrize(("body", "status", "field"), CASES)
def test_malformed_body_names_the_field(small: TestClient, body: dict, status: int,
                                        field: str) -> None:
    r = small.post("/v1/jobs", json=body)
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    doc = r.json()
    assert doc["status"] == status
    assert field in doc["detail"] or doc.get("field") == field, doc


def test_not_json_is_400(small: TestClient) -> None:
    r = small.post("/v1/jobs", content=b'{"sites": [', headers={"content-type": "application/json"})
    assert r.status_code == 400 and "JSON" in r.json()["detail"]


def test_oversized_body_is_413(small: TestClient) -> None:
    r = small.post("/v1/jobs", content=b" " * 30_000, headers={"content-type": "application/json"})
    assert r.status_code == 413


def test_sync_solve_limit_is_413(small: TestClient) -> None:
    r = small.post("/v1/solve", json={"sites": [{"x": i, "y": i % 3} for i in range(11)]})
    assert r.status_code == 413 and "synchronous" in r.json()["detail"]


def test_unknown_job_is_404(small: TestClient) -> None:
    for method, path in (("get", "/v1/jobs/nope"), ("get", "/v1/jobs/nope/result"),
                         ("delete", "/v1/jobs/nope")):
        r = getattr(small, method)(path)
        assert r.status_code == 404 and "nope" in r.json()["detail"]
