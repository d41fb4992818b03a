"""Limits without keys (issue 18, docs/decisions.md §19): the queue cap, bounded sync
solves beside health checks that never wait, the body's sites counted while streamed,
client bounds on plug-in parameters, and 503s that keep Redis's details in the log.
Real Redis throughout; the jobs go to queues no worker serves."""

from __future__ import annotations

import dataclasses
import json
import logging
import math
import socket
import subprocess
import threading
import time
import typing
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import grpc
import pytest
import redis
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, assume, given
from hypothesis import settings as hsettings
from hypothesis import strategies as st
from pydantic import ValidationError
from rq import Queue

from app.api.main import create_app
from app.grpc.gen.dttgf.v1 import route_planner_pb2 as pb
from app.grpc.gen.dttgf.v1 import route_planner_pb2_grpc as pb_grpc
from app.grpc.server import build_server
from app.service.admission import Admission
from app.service.body import OTHER_VALUES, VALUES_PER_SITE, count_sites
from app.service.errors import STORE_FULL, STORE_UNREACHABLE, QueueFullError
from app.service.jobs import PlannerService, catalog
from app.service.limits import check_client_params, client_maxima, host_only_params
from app.service.schemas import MAX_PLANAR_M, PlanRequest
from app.service.store import RUNNING, JobStore, as_text, job_key, queued_keys
from dttgf_core.decoders import DECODERS
from dttgf_core.errors import InvalidInputError, TooLargeError
from dttgf_core.params import client_limits, field_types
from dttgf_core.subsolvers import SUBSOLVERS
from tests.app.conftest import free_port, make_settings, redis_server_binary

SITES = [{"x": 0, "y": 0}, {"x": 10, "y": 0}, {"x": 10, "y": 10}]
HEX_ID = "0123456789abcdef0123456789abcdef"


def sites(n: int) -> list[dict[str, float]]:
    return [{"x": float(i), "y": float(i % 7)} for i in range(n)]


@pytest.fixture()
def empty_queue(redis_client: redis.Redis) -> Iterator[None]:
    """The admission control's queued jobs, emptied (other tests leave parked jobs)."""
    redis_client.delete(*queued_keys())
    yield
    redis_client.delete(*queued_keys())


def queued_count(r: redis.Redis) -> int:
    return int(r.hlen(queued_keys()[1]))


# ------------------------------------------------------------------ the queue cap
def test_the_queue_cap_by_count_answers_503_with_retry_after(
        redis_client: redis.Redis, empty_queue: None) -> None:
    s = make_settings(queue_name="dttgf-test-limits-cap", max_queued_jobs=3)
    with TestClient(create_app(s)) as c:
        ids = [c.post("/v1/jobs", json={"sites": SITES}).json()["job_id"] for _ in range(3)]
        assert queued_count(redis_client) == 3
        full = c.post("/v1/jobs", json={"sites": SITES})
        assert full.status_code == 503, full.text
        assert full.headers["content-type"] == "application/problem+json"
        assert int(full.headers["retry-after"]) >= 1
        assert "queue is full" in full.json()["detail"]
        assert "DTTGF_MAX_QUEUED_JOBS" in full.json()["detail"]
        assert queued_count(redis_client) == 3  # a refusal writes nothing
        # A cancelled job leaves the queue: a place frees up.
        assert c.delete(f"/v1/jobs/{ids[0]}").json()["status"] == "cancelled"
        assert queued_count(redis_client) == 2
        assert c.post("/v1/jobs", json={"sites": SITES}).status_code == 202
        # Synchronous solves are bounded on their own (sync_max_concurrent), not here.
        assert c.post("/v1/jobs", json={"sites": SITES}).status_code == 503


def test_the_queue_cap_by_work(redis_client: redis.Redis, empty_queue: None) -> None:
    # Work is n_sites x time_limit_s (site-seconds), summed over the queued jobs.
    s = make_settings(queue_name="dttgf-test-limits-work", max_queued_work=1000,
                      max_time_limit_s=200)
    with TestClient(create_app(s)) as c:
        first = c.post("/v1/jobs", json={"sites": sites(10), "time_limit_s": 60})
        assert first.status_code == 202  # 600
        big = c.post("/v1/jobs", json={"sites": sites(10), "time_limit_s": 60})
        assert big.status_code == 503 and "DTTGF_MAX_QUEUED_WORK" in big.json()["detail"]
        assert int(big.headers["retry-after"]) >= 1
        assert c.post("/v1/jobs", json={"sites": sites(4), "time_limit_s": 50}).status_code \
            == 202  # 600 + 200
        c.delete(f"/v1/jobs/{first.json()['job_id']}")
        redis_client.delete(*queued_keys())
        # An empty queue takes any job, however large: no valid job waits for ever.
        huge = c.post("/v1/jobs", json={"sites": sites(50), "time_limit_s": 100})
        assert huge.status_code == 202, huge.text


def test_concurrent_submits_never_pass_the_cap(redis_client: redis.Redis,
                                               empty_queue: None) -> None:
    s = make_settings(queue_name="dttgf-test-limits-race", max_queued_jobs=5)
    svc = PlannerService(redis.Redis.from_url(s.redis_url or ""), s)
    req = PlanRequest(sites=SITES)
    outcomes: list[str] = []
    barrier = threading.Barrier(16)

    def submit() -> None:
        barrier.wait()
        for _ in range(2):
            try:
                svc.submit(req)
                outcomes.append("ok")
            except QueueFullError:
                outcomes.append("full")

    threads = [threading.Thread(target=submit) for _ in range(16)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert outcomes.count("ok") == 5 and outcomes.count("full") == 27
    assert queued_count(redis_client) == 5


def test_the_queued_view_cannot_drift(redis_client: redis.Redis, empty_queue: None) -> None:
    s = make_settings(queue_name="dttgf-test-limits-view", max_queued_jobs=1)
    adm = Admission(redis_client, s)
    zset, sizes, _ = queued_keys()
    # A job whose queued TTL ended (RQ dropped it) no longer counts, whatever was missed.
    redis_client.zadd(zset, {"stale": time.time() - 1})
    redis_client.hset(sizes, "stale", "100 10.0")
    adm.admit("a" * 32, 3, 2.0)
    assert redis_client.hkeys(sizes) == [b"a" * 32]
    with pytest.raises(QueueFullError):
        adm.admit("b" * 32, 3, 2.0)
    # A retried job was admitted once already: it is counted again without the check.
    adm.admit("c" * 32, 3, 2.0, force=True)
    assert queued_count(redis_client) == 2
    # Starting or finishing a job takes it out, in the same transaction.
    store = JobStore(redis_client, s)
    for job_id in ("a" * 32, "c" * 32):
        redis_client.hset(job_key(job_id), mapping={"status": "queued", "params": "{}"})
        redis_client.expire(job_key(job_id), 60)
    assert store.start("a" * 32, "w", 1, owner=None)
    store.finish("c" * 32, "cancelled", owner=None)
    assert queued_count(redis_client) == 0 and redis_client.zcard(zset) == 0
    redis_client.delete(job_key("a" * 32), job_key("c" * 32))
    redis_client.srem(RUNNING, "a" * 32)


def test_retry_after_estimates_from_the_queue_and_the_workers(redis_client: redis.Redis) -> None:
    s = make_settings(max_queued_jobs=4, max_queued_work=1e6, retry_after_max_s=600)
    adm = Admission(redis_client, s)
    adm._workers = (time.monotonic(), 2)  # two live workers (cached)
    # Four jobs of 100 s queued, cap 4: one must start first, at 2 workers ~ 50 s.
    assert adm.estimate_wait("jobs", 4, 4e5, 4000, 400, 100) == pytest.approx(50.0)
    # 2e5 site-seconds too many, drained at 2 workers x 1000 sites a second: 100 s.
    assert adm.estimate_wait("work", 4, 1.1e6, 4000, 400, 1e5) == pytest.approx(100.0)
    assert adm.estimate_wait("jobs", 4, 4e5, 4000, 4e6, 100) == 600  # capped
    assert adm.estimate_wait("jobs", 4, 1.0, 4, 0.004, 1) == 1.0  # at least a second
    adm._workers = (time.monotonic(), 0)
    assert adm.estimate_wait("jobs", 4, 4e5, 4000, 400, 100) == 600  # nobody drains it


# ------------------------------------------------------------- sync solves, health
def test_held_sync_solves_refuse_the_next_and_health_answers(redis_client: redis.Redis) -> None:
    n = 3
    s = make_settings(queue_name="dttgf-test-limits-sync-async",
                      sync_queue_name="dttgf-test-limits-sync", sync_max_concurrent=n,
                      sync_wait_margin_s=8)
    parked = Queue(s.sync_queue_name, connection=redis_client)
    parked.empty()
    answers: list[int] = []
    body = {"sites": SITES, "time_limit_s": 0.5}
    with TestClient(create_app(s)) as c:
        def solve() -> None:
            answers.append(c.post("/v1/solve", json=body).status_code)

        holders = [threading.Thread(target=solve) for _ in range(n)]
        for t in holders:
            t.start()
        deadline = time.monotonic() + 30
        while parked.count < n:  # each held solve has queued its job: its slot is taken
            assert time.monotonic() < deadline, parked.count
            time.sleep(0.02)
        # 40 more at once, as a burst of clients would: each is refused, none waits.
        extra: list[Any] = []
        burst = [threading.Thread(target=lambda: extra.append(c.post("/v1/solve", json=body)))
                 for _ in range(40)]
        for t in burst:
            t.start()
        for t in burst:
            t.join(timeout=30)
        assert len(extra) == 40 and all(r.status_code == 503 for r in extra)
        one = extra[0]
        assert "DTTGF_SYNC_MAX_CONCURRENT" in one.json()["detail"]
        assert int(one.headers["retry-after"]) >= 1
        assert all(t.is_alive() for t in holders)  # refused while the held ones wait
        assert parked.count == n  # the refused ones queued nothing
        t0 = time.perf_counter()
        health = c.get("/healthz")
        elapsed = time.perf_counter() - t0
        assert health.status_code == 200 and elapsed < 1.0, elapsed
        assert all(t.is_alive() for t in holders)
        for t in holders:
            t.join(timeout=60)
    # No worker served them: each ended with the 503 of a solve nobody finished.
    assert answers == [503] * n
    parked.empty()


def test_readyz_answers_503_when_redis_hangs() -> None:
    # A server that accepts connections and never answers: readiness must not wait for
    # the client's socket timeout (30 s here).
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(16)
    port = srv.getsockname()[1]
    conns: list[socket.socket] = []
    stop = threading.Event()

    def accept() -> None:
        srv.settimeout(0.1)
        while not stop.is_set():
            try:
                conns.append(srv.accept()[0])
            except OSError:
                continue

    th = threading.Thread(target=accept, daemon=True)
    th.start()
    s = make_settings(redis_url=f"redis://127.0.0.1:{port}/0", redis_socket_timeout_s=30,
                      ready_timeout_s=0.3)
    try:
        with TestClient(create_app(s)) as c:
            r = c.get("/readyz")
            assert r.status_code == 503, r.text
            assert "took more than 0.3 s" in r.json()["detail"]
            assert int(r.headers["retry-after"]) >= 1
            assert c.get("/healthz").status_code == 200
    finally:
        stop.set()
        th.join()
        for conn in conns:
            conn.close()
        srv.close()


# ------------------------------------------------------- 503s keep their details
def test_an_unreachable_store_is_a_generic_503_and_a_logged_detail(
        caplog: pytest.LogCaptureFixture) -> None:
    port = free_port()  # nothing listens there
    s = make_settings(redis_url=f"redis://127.0.0.1:{port}/0", redis_socket_timeout_s=1,
                      retry_after_s=7)
    caplog.set_level(logging.ERROR, logger="dttgf.service")
    with TestClient(create_app(s)) as c:
        for resp in (c.get(f"/v1/jobs/{HEX_ID}"), c.post("/v1/jobs", json={"sites": SITES}),
                     c.delete(f"/v1/jobs/{HEX_ID}"), c.get("/v1/jobs")):
            assert resp.status_code == 503, resp.text
            assert resp.json()["detail"] == STORE_UNREACHABLE
            assert resp.headers["retry-after"] == "7"
            assert str(port) not in resp.text and "111" not in resp.text
        # Even a malformed job id: whether the caller needs an API key is asked first.
        assert c.get("/v1/jobs/nope").status_code == 503
    assert str(port) in caplog.text  # the operator's log has the details
    server, gport, rep = build_server(s, port=0, host="127.0.0.1")
    try:
        with grpc.insecure_channel(f"127.0.0.1:{gport}") as ch:
            stub = pb_grpc.RoutePlannerStub(ch)
            with pytest.raises(grpc.RpcError) as err:
                stub.GetJob(pb.JobRef(job_id=HEX_ID))
            assert err.value.code() == grpc.StatusCode.UNAVAILABLE
            assert err.value.details() == STORE_UNREACHABLE
            assert ("retry-after", "7") in tuple(err.value.trailing_metadata() or ())
            with pytest.raises(grpc.RpcError) as err:
                stub.GetJob(pb.JobRef(job_id="nope"))
            assert err.value.code() == grpc.StatusCode.UNAVAILABLE
    finally:
        rep.stop_event.set()
        server.stop(grace=None)


def test_a_full_redis_is_a_503_that_says_so(tmp_path: Path) -> None:
    proc, r, url = _private_redis(tmp_path)
    try:
        s = make_settings(redis_url=url, queue_name="dttgf-test-oom")
        with TestClient(create_app(s)) as c:
            r.config_set("maxmemory", 1)  # policy noeviction: every write is refused
            full = c.post("/v1/jobs", json={"sites": SITES})
            assert full.status_code == 503 and full.json()["detail"] == STORE_FULL
            assert int(full.headers["retry-after"]) >= 1
            r.config_set("maxmemory", 0)
            assert c.post("/v1/jobs", json={"sites": SITES}).status_code == 202
    finally:
        proc.terminate()
        proc.wait()


def test_an_unexpected_error_is_a_generic_500(redis_client: redis.Redis,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    app = create_app(make_settings(queue_name="dttgf-test-limits-500"))
    with TestClient(app, raise_server_exceptions=False) as c:
        assert c.get("/v1/jobs/nope").status_code == 404  # creates the service

        def boom(job_id: str) -> None:
            raise RuntimeError("secret path /etc/dttgf/key")

        monkeypatch.setattr(app.state.service, "view", boom)
        r = c.get(f"/v1/jobs/{HEX_ID}")
        assert r.status_code == 500 and r.headers["content-type"] == "application/problem+json"
        assert "secret" not in r.text and "operator's log" in r.json()["detail"]


def test_a_job_cancelled_after_its_worker_read_it_stays_cancelled(
        redis_client: redis.Redis, empty_queue: None) -> None:
    s = make_settings(queue_name="dttgf-test-limits-start")
    svc = PlannerService(redis_client, s)
    job_id = svc.submit(PlanRequest(sites=SITES)).job_id
    assert svc.cancel(job_id).status == "cancelled"
    assert not svc.store.start(job_id, "late-worker", 1, owner=None)
    assert svc.view(job_id).status == "cancelled"
    assert not redis_client.sismember(RUNNING, job_id)
    # Cancelled while queued: no result, so its sites are dropped at once.
    assert not redis_client.exists(f"dttgf:job:{job_id}:sites")
    assert as_text(redis_client.hget(job_key(job_id), "status") or b"") == "cancelled"


# ------------------------------------------------------------- the body's sites
def test_count_sites_stops_at_the_limit() -> None:
    ok = json.dumps({"sites": sites(5), "vehicles": [{"id": "a"}]}).encode()
    assert count_sites(ok, 5) == 5
    head = b'{"home": 0, "sites": [' + b",".join([b'{"x": 1, "y": 2}'] * 6)
    # The limit is passed before the JSON error that follows: the count never reads it.
    with pytest.raises(TooLargeError) as err:
        count_sites(head + b", ]]]] not json", 5)
    assert err.value.field == "sites"
    # Only the top-level sites count; other arrays are bounded by the value budget.
    nested = json.dumps({"sites": sites(1), "solver_params": {"sites": sites(50)}}).encode()
    assert count_sites(nested, 5) == 1
    budget = 5 * VALUES_PER_SITE + OTHER_VALUES
    flood = json.dumps({"sites": sites(1), "decoder_params": {
        f"k{i}": 1 for i in range(budget)}}).encode()
    with pytest.raises(TooLargeError) as err:
        count_sites(flood, 5)
    assert err.value.field == "body"
    assert count_sites(b"not json at all", 5) == 0  # validation says what is wrong


def test_the_body_limit_follows_max_sites() -> None:
    assert make_settings(max_sites=1000).body_limit() == 1000 * 320 + 1024 * 1024
    assert make_settings(max_body_bytes=5000).body_limit() == 5000
    # The default fits 100,000 sites with 64-character ids and every optional field.
    site = {"id": "s" * 64, "lat": -12.345678901234567, "lon": -123.45678901234567,
            "alt_m": -999.9999999999999, "hold_s": 86399.99999999999}
    assert len(json.dumps(site, indent=4)) * 100_000 < make_settings().body_limit()


# ------------------------------------------------------ plug-in parameters
def _registries() -> list[tuple[str, Any, str]]:
    return [(field, reg, name) for field, reg in (("solver", SUBSOLVERS), ("decoder", DECODERS))
            for name in reg.names()]


def _numeric(tp: Any) -> bool:
    args = typing.get_args(tp) or (tp,)
    return any(a in (int, float) for a in args)


# Numeric fields with no client bound, and why none is needed. Keep it short: every
# other number a client sends is bounded where its field is declared.
UNBOUNDED = {
    ("decoder", "mcts", "alpha"): "a weight in the selection score; sizes no work",
    ("decoder", "mcts", "beta"): "a scale of the weight update; sizes no work",
    ("decoder", "mcts", "p_min"): "a probability threshold; candidates are capped by count",
    ("solver", "softdist", "tau"): "a softmax temperature; sizes no work",
}
def _params_class(field: str, name: str) -> Any:
    cls = (SUBSOLVERS if field == "solver" else DECODERS).params_class(name)
    assert cls is not None, name
    return cls


NUMERIC_FIELDS = [(field, name, f.name) for field, _, name in _registries()
                  for f in dataclasses.fields(_params_class(field, name))
                  if _numeric(field_types(_params_class(field, name))[f.name])]


@pytest.mark.parametrize(("field", "name", "param"), NUMERIC_FIELDS)
def test_every_numeric_parameter_is_bounded_host_only_or_listed(field: str, name: str,
                                                                 param: str) -> None:
    limit = client_limits(_params_class(field, name)).get(param)
    if "thread" in param or param in ("checkpoint", "device"):
        assert limit is not None and limit.host_only, (name, param)
    elif (field, name, param) in UNBOUNDED:
        assert limit is None, f"{name}.{param} is bounded now: drop it from UNBOUNDED"
    else:
        assert limit is not None and (limit.host_only or limit.maximum is not None), \
            f"{field} {name}: {param} needs a client_max (or a reason in UNBOUNDED)"


BOUNDED = [(field, name, param, top) for field, reg, name in _registries()
           for param, top in client_maxima(reg.params_class(name)).items()]


@pytest.mark.parametrize(("field", "name", "param", "top"), BOUNDED)
def test_a_value_past_the_client_bound_is_refused_naming_it(field: str, name: str,
                                                            param: str, top: float) -> None:
    reg = SUBSOLVERS if field == "solver" else DECODERS
    tp = field_types(reg.params_class(name))[param]
    value: int | float = top + 1 if int in (typing.get_args(tp) or (tp,)) else top * 2
    with pytest.raises(InvalidInputError) as err:
        check_client_params(field, reg, name, {param: value})
    assert err.value.field == f"{field}_params.{param}"


@pytest.mark.parametrize(("field", "name", "param"),
                         [(f, n, p) for f, reg, n in _registries()
                          for p in host_only_params(reg.params_class(n))])
def test_host_only_parameters_are_refused_and_not_listed(field: str, name: str,
                                                         param: str) -> None:
    reg = SUBSOLVERS if field == "solver" else DECODERS
    with pytest.raises(InvalidInputError) as err:
        check_client_params(field, reg, name, {param: 1})
    assert err.value.field == f"{field}_params.{param}"
    cat = catalog()
    info = next(i for i in (cat.solvers if field == "solver" else cat.decoders)
                if i.name == name)
    assert param not in info.params


def test_the_catalog_lists_the_client_bounds() -> None:
    cat = catalog()
    mcts = next(d for d in cat.decoders if d.name == "mcts")
    assert "threads" not in mcts.params and mcts.maxima["candidates"] == 50
    softdist = next(s for s in cat.solvers if s.name == "softdist")
    assert softdist.maxima["subgraph_size"] == 200


# ------------------------------------------------------ strict site types
SCALARS = st.one_of(st.none(), st.booleans(), st.integers(-10**12, 10**12),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=6),
                    st.lists(st.integers(), max_size=2))


@given(x=SCALARS)
@hsettings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
def test_a_planar_coordinate_is_a_bounded_number(x: object) -> None:
    assume(x is not None)  # a missing x is another error (a planar site needs both)
    ok = isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) and \
        abs(x) <= MAX_PLANAR_M
    body = json.dumps({"sites": [{"x": x, "y": 0}, {"x": 0, "y": 1}]})
    try:
        PlanRequest.model_validate_json(body)
        accepted = True
    except ValidationError as exc:
        accepted = False
        assert exc.errors()[0]["loc"] == ("sites", 0, "x"), exc
    assert accepted == ok, (x, body)


@given(lat=SCALARS)
@hsettings(max_examples=100, deadline=None)
def test_a_latitude_is_a_number_in_range(lat: object) -> None:
    assume(lat is not None)  # a missing lat is another error (needs both lat and lon)
    ok = isinstance(lat, int | float) and not isinstance(lat, bool) and math.isfinite(lat) \
        and -90 <= lat <= 90
    body = json.dumps({"sites": [{"lat": lat, "lon": 1}]})
    try:
        PlanRequest.model_validate_json(body)
        accepted = True
    except ValidationError:
        accepted = False
    assert accepted == ok, body


def test_job_ids_are_what_submit_makes() -> None:
    from app.service.store import check_job_id

    check_job_id(uuid.uuid4().hex)
    for bad in ("nope", uuid.uuid4().hex + ":sites", uuid.uuid4().hex.upper(), "", "*"):
        with pytest.raises(Exception, match="no job"):
            check_job_id(bad)


# ------------------------------------------------------------------ finished results
def _private_redis(tmp_path: Path, *extra: str) -> tuple[subprocess.Popen, redis.Redis, str]:
    port = free_port()
    proc = subprocess.Popen([redis_server_binary(), "--port", str(port), "--bind", "127.0.0.1",
                             "--save", "", "--appendonly", "no", "--dir", str(tmp_path),
                             *extra], stdout=subprocess.DEVNULL)
    r = redis.Redis(port=port)
    for _ in range(100):
        try:
            r.ping()
            break
        except redis.ConnectionError:
            time.sleep(0.05)
    return proc, r, f"redis://127.0.0.1:{port}/0"


def _result(n: int) -> dict[str, Any]:
    """What a worker stores for a plan of ``n`` sites (the fields that take the room)."""
    return {"tour": [f"s{i}" for i in range(n)], "tour_indices": list(range(n)),
            "length_m": float(n), "routes": []}


def test_the_oldest_finished_jobs_are_evicted_past_the_count(tmp_path: Path) -> None:
    proc, r, url = _private_redis(tmp_path)
    try:
        s = make_settings(redis_url=url, queue_name="dttgf-test-finished", max_finished_jobs=3)
        svc = PlannerService(r, s)
        req = PlanRequest(sites=sites(20), time_limit_s=1.0)
        ids = [svc.submit(req).job_id for _ in range(6)]
        for job_id in ids[:5]:
            svc.store.finish(job_id, "succeeded", owner=None, result=_result(20), length_m=20.0)
        # The two oldest finished are gone with every key of theirs and their list entry;
        # the queued one is untouched.
        for job_id in ids[:2]:
            assert not r.exists(job_key(job_id), f"{job_key(job_id)}:sites")
        listed = {j.job_id for j in svc.list_jobs(limit=100).jobs}
        assert listed == set(ids[2:])
        assert [svc.view(j).status for j in ids[2:]] == ["succeeded"] * 3 + ["queued"]
        assert svc.store.get(ids[2])["result"] == _result(20)
    finally:
        proc.terminate()
        proc.wait()


def test_finished_results_never_fill_redis_so_submits_keep_being_stored(
        tmp_path: Path) -> None:
    """Redis with a maxmemory (policy noeviction, as serve and compose run it): finishing
    far more results than it holds keeps them within max_finished_bytes, and every submit
    is stored. With the budget at the maxmemory instead, a submit meets the full Redis:
    a 503 saying so (the positive control), never a 500."""
    proc, r, url = _private_redis(tmp_path, "--maxmemory", str(8 * 2**20),
                                  "--maxmemory-policy", "noeviction")
    try:
        base = int(r.info("memory")["used_memory"])
        for budget, expect_full in ((2 * 2**20, False), (64 * 2**20, True)):
            r.flushdb()
            s = make_settings(redis_url=url, queue_name="dttgf-test-finished-mem",
                              max_finished_bytes=budget)
            with TestClient(create_app(s)) as c:
                store = JobStore(r, s)
                codes: list[int] = []
                body = {"sites": sites(2000), "time_limit_s": 1}
                for _ in range(150):  # ~65 KB each: 10 MB of results in all
                    resp = c.post("/v1/jobs", json=body)
                    codes.append(resp.status_code)
                    if resp.status_code != 202:
                        break
                    try:
                        store.finish(resp.json()["job_id"], "succeeded", owner=None,
                                     result=_result(2000), length_m=1.0)
                    except redis.exceptions.OutOfMemoryError:
                        if not expect_full:
                            raise
                        resp = c.post("/v1/jobs", json=body)
                        codes.append(resp.status_code)
                        break
                if codes[-1] != 202:
                    assert codes[-1] == 503 and resp.json()["detail"] == STORE_FULL, resp.text
                kept = sum(int(v) for v in r.hvals("dttgf:finished:bytes"))
            if expect_full:
                assert codes[-1] == 503, codes
            else:
                assert codes == [202] * 150
                assert kept <= budget
                assert int(r.info("memory")["used_memory"]) - base < 8 * 2**20
    finally:
        proc.terminate()
        proc.wait()


def test_the_cached_client_limits_are_not_shared_out() -> None:
    # Read once a params class (docs/decisions.md §29): a caller changing its copy of the
    # maxima changes neither the next caller's nor what submits are checked against.
    from dttgf_core.decoders import DECODERS

    cls = next(c for c in map(DECODERS.params_class, DECODERS.names())
               if c is not None and client_maxima(c))
    first = client_maxima(cls)
    key = next(iter(first))
    first[key] = -1
    assert client_maxima(cls)[key] != -1
    assert isinstance(host_only_params(cls), frozenset)
