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
    # Strict types: numbers are numbers, booleans booleans (issue 18).
    ({"sites": [{"x": True, "y": 0}]}, 422, "sites[0].x"),
    ({"sites": [{"x": "1.5", "y": 0}]}, 422, "sites[0].x"),
    ({"sites": [{"lat": 10, "lon": False}]}, 422, "sites[0].lon"),
    ({"sites": [{"x": 0, "y": 0, "alt_m": "60"}]}, 422, "sites[0].alt_m"),
    ({"sites": [{"id": True, "x": 0, "y": 0}]}, 422, "sites[0].id"),
    ({"sites": [{"id": "a" * 257, "x": 0, "y": 0}]}, 422, "sites[0].id"),
    ({"sites": OK, "home": True}, 422, "home"),
    ({"sites": OK, "seed": "3"}, 422, "seed"),
    ({"sites": OK, "seed": 1.0}, 422, "seed"),
    ({"sites": OK, "warmup": "true"}, 422, "warmup"),
    ({"sites": OK, "deterministic": 1}, 422, "deterministic"),
    ({"sites": OK, "time_limit_s": "2"}, 422, "time_limit_s"),
    ({"sites": OK, "vehicles": [{"max_distance_m": "900"}]}, 422, "vehicles[0].max_distance_m"),
    # Planar coordinates are bounded (a span of 1e308 overflowed the planner).
    ({"sites": [{"x": 1e308, "y": 0}, {"x": 0, "y": 0}]}, 422, "sites[0].x"),
    ({"sites": [{"x": 0, "y": 0}, {"x": 0, "y": -1.5e8}]}, 422, "sites[1].y"),
    # Parameters: each value checked against its field's type, naming field and type.
    ({"sites": OK, "decoder_params": {"k": "five"}}, 422, "decoder_params.k"),
    ({"sites": OK, "decoder_params": {"k": True}}, 422, "decoder_params.k"),
    ({"sites": OK, "decoder_params": {"k": 2.5}}, 422, "decoder_params.k"),
    ({"sites": OK, "decoder_params": {"candidates": 3}}, 422, "decoder_params.candidates"),
    ({"sites": OK, "decoder": "mcts", "decoder_params": {"patience": "soon"}}, 422,
     "decoder_params.patience"),
    ({"sites": OK, "solver_params": {"tau": "hot"}}, 422, "solver_params.tau"),
    ({"sites": OK, "decoder_params": {"k": 0}}, 422, "decoder_params.k"),
    # Parameters that pick threads are the host's, for every solver and decoder.
    ({"sites": OK, "decoder": "mcts", "decoder_params": {"threads": 3000}}, 422,
     "decoder_params.threads"),
    ({"sites": OK, "decoder_params": {"threads": 2}}, 422, "decoder_params.threads"),
    ({"sites": OK, "solver": "pomo", "solver_params": {"threads": 64}}, 422,
     "solver_params.threads"),
    # Parameters that size the work get a client bound.
    ({"sites": OK, "solver": "insertion", "solver_params": {"subgraph_size": 4000}}, 422,
     "solver_params.subgraph_size"),
    ({"sites": OK, "solver_params": {"subgraph_size": 201}}, 422, "solver_params.subgraph_size"),
    ({"sites": OK, "decoder": "sample2opt", "decoder_params": {"samples": 10**9}}, 422,
     "decoder_params.samples"),
    ({"sites": OK, "decoder": "mcts", "decoder_params": {"candidates": 500}}, 422,
     "decoder_params.candidates"),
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


def test_a_type_error_says_what_was_expected(small: TestClient) -> None:
    r = small.post("/v1/jobs", json={"sites": OK, "decoder_params": {"k": "five"}})
    assert r.json()["detail"] == "decoder_params.k: expected an integer, got 'five'"
    r = small.post("/v1/jobs", json={"sites": OK, "decoder": "mcts",
                                     "decoder_params": {"threads": 3000}})
    assert "server's settings" in r.json()["detail"]


def test_sites_are_counted_before_the_body_is_parsed(small: TestClient) -> None:
    # 51 sites, then a body cut short: the count stops at the 51st, before the JSON
    # error, so the answer is the 413 naming sites (not a 400).
    sites = ",".join(f'{{"x": {i}, "y": 0}}' for i in range(51))
    r = small.post("/v1/jobs", content=('{"sites": [' + sites + ', {"x": ').encode(),
                   headers={"content-type": "application/json"})
    assert r.status_code == 413, r.text
    assert r.json()["field"] == "sites" and "50" in r.json()["detail"]
    r = small.post("/v1/solve", content=('{"sites": [' + sites + "]}").encode(),
                   headers={"content-type": "application/json"})
    assert r.status_code == 413 and "synchronous" in r.json()["detail"]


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


def test_a_key_name_beside_a_job_id_is_404(small: TestClient) -> None:
    # /v1/jobs/<id>:sites named another Redis key of the job (a WRONGTYPE 503): an id is
    # 32 lowercase hex digits, anything else is unknown without asking Redis.
    job_id = small.post("/v1/jobs", json={"sites": OK}).json()["job_id"]
    assert small.get(f"/v1/jobs/{job_id}").status_code == 200
    for suffix in (":sites", ":best", ":cancel", ":lease", "X"):
        for method, path in (("get", f"/v1/jobs/{job_id}{suffix}"),
                             ("get", f"/v1/jobs/{job_id}{suffix}/result"),
                             ("get", f"/v1/jobs/{job_id}{suffix}/best"),
                             ("delete", f"/v1/jobs/{job_id}{suffix}")):
            r = getattr(small, method)(path)
            assert r.status_code == 404, (path, r.text)
    assert small.get(f"/v1/jobs/{job_id.upper()}").status_code == 404


def test_every_method_of_a_path_is_allowed_and_options_lists_them(small: TestClient) -> None:
    job = "/v1/jobs/0123456789abcdef0123456789abcdef"
    for method, path, allow in (("put", job, "DELETE, GET, OPTIONS"),
                                ("post", job, "DELETE, GET, OPTIONS"),
                                ("delete", "/v1/jobs", "GET, OPTIONS, POST"),
                                ("get", "/v1/solve", "OPTIONS, POST")):
        r = small.request(method, path)
        assert r.status_code == 405 and r.headers["allow"] == allow, (method, path, r.headers)
        assert r.headers["content-type"] == "application/problem+json"
        opt = small.options(path)
        assert opt.status_code == 204 and opt.headers["allow"] == allow, (path, opt.headers)
    assert small.options("/v1/no-such-route").status_code == 404
