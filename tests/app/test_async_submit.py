"""The REST submit on the event loop (docs/decisions.md §26): the asyncio twin of the sync
submit writes the same job, counts in the same admission totals, rate windows and
idempotency records, and answers the same errors; large bodies keep the threaded path.
Against the real Redis."""

from __future__ import annotations

import asyncio
import json
import uuid
from collections.abc import Iterator

import grpc
import pytest
import redis
from fastapi.testclient import TestClient
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from limits import parse
from rq import Queue

from app.api.deps import INLINE_BODY_BYTES
from app.api.main import create_app
from app.grpc.gen.dttgf.v1 import route_planner_pb2 as pb
from app.grpc.gen.dttgf.v1 import route_planner_pb2_grpc as pb_grpc
from app.grpc.server import build_server
from app.service import admission
from app.service.access import Caller, KeyLimits, KeyRegistry
from app.service.body import count_sites, fits_uncounted
from app.service.errors import (
    IdempotencyInProgressError,
    QuotaExceededError,
    ServiceUnavailableError,
)
from app.service.jobs import PlannerService, Submitted
from app.service.schemas import PlanRequest
from app.service.store import (
    API_KEY_NAMES,
    API_KEYS,
    QUEUED_TOTALS,
    WAITING,
    connect_async,
    execute_async,
    job_key,
    jobs_key,
    owner_keys,
    script_writes,
    sites_key,
)
from dttgf_core.errors import TooLargeError
from tests.app.conftest import make_settings

# Queues no worker listens to: the jobs stay queued.
PARKED = {"queue_name": "dttgf-test-async", "sync_queue_name": "dttgf-test-async-sync"}


def plan(n: int, seed: int = 0) -> dict:
    return {"sites": [{"x": float(i * 3 % 101), "y": float(i * 7 % 97 + i / 1000)}
                      for i in range(n)], "seed": seed}


def unique(prefix: str) -> str:
    return f"{prefix}-{uuid.uuid4().hex[:8]}"


@pytest.fixture()
def keys(redis_client: redis.Redis) -> Iterator[KeyRegistry]:
    reg = KeyRegistry(redis_client)
    yield reg
    redis_client.delete(API_KEY_NAMES, API_KEYS)


@pytest.fixture()
def parked(redis_client: redis.Redis) -> Iterator[PlannerService]:
    svc = PlannerService(redis_client, make_settings(**PARKED))
    yield svc
    for name in PARKED.values():
        Queue(name, connection=redis_client).empty()


def _job_fields(r: redis.Redis, job_id: str) -> dict:
    h = r.hgetall(job_key(job_id))
    # What differs between two submits of one request: when, and the RQ id (the job's).
    for k in (b"created_at", b"rq_job"):
        h.pop(k)
    return h


def _rq_fields(r: redis.Redis, job_id: str) -> dict:
    h = r.hgetall(f"rq:job:{job_id}")
    for k in (b"created_at", b"enqueued_at", b"data", b"description"):
        h.pop(k, None)
    return h


def test_the_event_loop_submit_writes_what_the_sync_submit_writes(
        parked: PlannerService, redis_client: redis.Redis) -> None:
    r = redis_client
    req = PlanRequest.model_validate(plan(30))
    totals_before = int(r.hget(QUEUED_TOTALS, "count") or 0)
    a = parked.submit_job(req).view
    b = asyncio.run(parked.submit_job_async(req)).view
    assert a.job_id != b.job_id
    assert a.model_dump(exclude={"job_id", "created_at"}) == \
        b.model_dump(exclude={"job_id", "created_at"})
    assert _job_fields(r, a.job_id) == _job_fields(r, b.job_id)
    assert r.get(sites_key(a.job_id)) == r.get(sites_key(b.job_id))
    assert _rq_fields(r, a.job_id) == _rq_fields(r, b.job_id) != {}
    assert r.ttl(job_key(b.job_id)) > 0 and r.ttl(sites_key(b.job_id)) > 0
    queued = Queue(PARKED["queue_name"], connection=r).job_ids
    assert a.job_id in queued and b.job_id in queued
    for job in (a, b):
        assert r.zscore(jobs_key(), job.job_id) is not None
        assert r.zscore(WAITING, job.job_id) is not None
    # Both counted by one admission script, in the same totals.
    assert int(r.hget(QUEUED_TOTALS, "count") or 0) == totals_before + 2


def test_the_event_loop_submit_is_refused_by_the_same_quota(parked: PlannerService) -> None:
    who = Caller(name=unique("aq"), rate=parse("100/second"), max_jobs=2, max_sites=1000,
                 max_work=1e9)
    req = PlanRequest.model_validate(plan(12))
    parked.submit_job(req, caller=who)
    asyncio.run(parked.submit_job_async(req, caller=who))
    with pytest.raises(QuotaExceededError, match="max_jobs 2"):
        asyncio.run(parked.submit_job_async(req, caller=who))
    with pytest.raises(QuotaExceededError, match="max_jobs 2"):
        parked.submit_job(req, caller=who)
    with pytest.raises(TooLargeError, match="max_sites"):
        asyncio.run(parked.submit_job_async(
            PlanRequest.model_validate(plan(20)),
            caller=Caller(name=who.name, rate=who.rate, max_jobs=9, max_sites=19,
                          max_work=1e9)))


def test_an_idempotency_key_replays_across_the_two_paths(parked: PlannerService) -> None:
    who = Caller(name=unique("ai"), rate=parse("100/second"), max_jobs=10, max_sites=1000,
                 max_work=1e9)
    req = PlanRequest.model_validate(plan(12, seed=4))
    idem = str(uuid.uuid4())
    first = asyncio.run(parked.submit_job_async(req, caller=who, idempotency_key=idem))
    again = parked.submit_job(req, caller=who, idempotency_key=idem)
    back = asyncio.run(parked.submit_job_async(req, caller=who, idempotency_key=idem))
    assert not first.replayed and again.replayed and back.replayed
    assert first.view.job_id == again.view.job_id == back.view.job_id
    assert back.view.status == "queued" and back.view.n_sites == 12

    async def race(key: str) -> list[Submitted | BaseException]:
        return list(await asyncio.gather(
            *(parked.submit_job_async(req, caller=who, idempotency_key=key)
              for _ in range(2)), return_exceptions=True))

    for _ in range(3):
        out = asyncio.run(race(str(uuid.uuid4())))
        ids = {x.view.job_id for x in out if not isinstance(x, BaseException)}
        # One job: the loser got it too, or a 409 (the first was still being written).
        assert len(ids) == 1, out
        assert all(not isinstance(x, BaseException) or isinstance(x, IdempotencyInProgressError)
                   for x in out), out


def test_a_jobs_writes_go_in_the_admission_script(parked: PlannerService) -> None:
    # docs/decisions.md §29: every command of a new job's transaction (ours and RQ's) has
    # its key first, so the transaction runs inside the admission script, keys declared.
    # An RQ that wrote otherwise would fall back to the separate MULTI (slower, as right).
    req = PlanRequest.model_validate(plan(15))
    params = parked.validate(req)
    for owner in (None, "someone"):
        p, _ = parked._job_writes(req, "0" * 32, params, sync=False, owner=owner)
        tail = script_writes(p)
        assert tail is not None
        keys, args = tail
        assert len(keys) == len(p.command_stack) == args[0]
        assert len(keys) > 5
        p.reset()


def test_script_writes_refuses_commands_of_other_keys(redis_client: redis.Redis) -> None:
    p = redis_client.pipeline()
    p.multi()
    p.set("dttgf-test:a", b"1")
    p.hset("dttgf-test:h", mapping={"f": "v"})
    assert script_writes(p) == (["dttgf-test:a", "dttgf-test:h"],
                                [2, "SET", 1, b"1", "HSET", 2, "f", "v"])
    p.rename("dttgf-test:a", "dttgf-test:b")  # a second key: not the script's to touch
    assert script_writes(p) is None
    q = redis_client.pipeline()
    q.multi()
    q.register_script("return 1")(keys=["dttgf-test:a"], client=q)
    assert script_writes(q) is None


def test_the_scripted_writes_are_the_transactions_writes(
        parked: PlannerService, redis_client: redis.Redis,
        monkeypatch: pytest.MonkeyPatch) -> None:
    # One job through the admission script, one through the separate transaction (what a
    # transaction the script cannot run takes): the same keys, fields and queue entries.
    r = redis_client
    who = Caller(name=unique("sw"), rate=parse("100/second"), max_jobs=3, max_sites=1000,
                 max_work=1e9)
    req = PlanRequest.model_validate(plan(25))
    scripted = [parked.submit_job(req, caller=who).view,
                asyncio.run(parked.submit_job_async(req, caller=who)).view]
    monkeypatch.setattr(admission, "script_writes", lambda p: None)
    apart = asyncio.run(parked.submit_job_async(req, caller=who)).view
    for job in scripted:
        assert _job_fields(r, job.job_id) == _job_fields(r, apart.job_id) != {}
        assert _rq_fields(r, job.job_id) == _rq_fields(r, apart.job_id) != {}
        assert r.get(sites_key(job.job_id)) == r.get(sites_key(apart.job_id))
        assert r.zscore(jobs_key(who.name), job.job_id) is not None
    monkeypatch.undo()
    # Refused by the key's max_jobs: nothing of the job is written.
    queue = Queue(PARKED["queue_name"], connection=r)
    before, jobs = queue.count, r.zcard(jobs_key(who.name))
    with pytest.raises(QuotaExceededError):
        asyncio.run(parked.submit_job_async(req, caller=who))
    with pytest.raises(QuotaExceededError):
        parked.submit_job(req, caller=who)
    assert queue.count == before and r.zcard(jobs_key(who.name)) == jobs


def test_a_failed_scripted_submit_releases_its_admission(redis_client: redis.Redis) -> None:
    # The queue's key of the wrong type: RPUSH fails inside the script, after the
    # admission. The submit is a 503 and leaves no count and no idempotency record.
    r = redis_client
    names = {"queue_name": unique("dttgf-test-bad"), "sync_queue_name": unique("dttgf-test-s")}
    svc = PlannerService(r, make_settings(**names))
    who = Caller(name=unique("bad"), rate=parse("100/second"), max_jobs=5, max_sites=1000,
                 max_work=1e9)
    req = PlanRequest.model_validate(plan(10))
    bad = f"rq:queue:{names['queue_name']}"
    r.set(bad, b"not a list", ex=60)
    try:
        count = int(r.hget(QUEUED_TOTALS, "count") or 0)
        with pytest.raises(ServiceUnavailableError):
            svc.submit_job(req, caller=who, idempotency_key="k")
        with pytest.raises(ServiceUnavailableError):
            asyncio.run(svc.submit_job_async(req, caller=who, idempotency_key="k"))
        assert int(r.hget(QUEUED_TOTALS, "count") or 0) == count
        assert r.zcard(owner_keys(who.name)[0]) == 0
        r.delete(bad)
        done = asyncio.run(svc.submit_job_async(req, caller=who, idempotency_key="k"))
        assert not done.replayed and r.exists(job_key(done.view.job_id))
    finally:
        r.delete(bad)
        Queue(names["queue_name"], connection=r).empty()


def test_small_and_large_bodies_answer_alike(redis_client: redis.Redis) -> None:
    small, large = plan(20), plan(900)
    assert len(json.dumps(small)) <= INLINE_BODY_BYTES < len(json.dumps(large))
    bad_site = {"x": 1.0}
    with TestClient(create_app(make_settings(**PARKED))) as c:
        for body in (small, large):
            resp = c.post("/v1/jobs", json=body)
            assert resp.status_code == 202, resp.text
            job_id = resp.json()["job_id"]
            assert resp.headers["location"] == f"/v1/jobs/{job_id}"
            assert resp.json() == {"job_id": job_id, "status": "queued"}
            assert redis_client.hget(job_key(job_id), "n") == str(len(body["sites"])).encode()
            broken = {"sites": [*body["sites"][:-1], bad_site]}
            err = c.post("/v1/jobs", json=broken)
            assert err.status_code == 422, err.text
            assert err.json()["field"] == f"sites[{len(body['sites']) - 1}]"
            raw = json.dumps(body).encode().replace(b'"seed"', b'"s\xffeed"')
            unreadable = c.post("/v1/jobs", content=raw,
                                headers={"Content-Type": "application/json"})
            assert unreadable.status_code == 400, unreadable.text
    for name in PARKED.values():
        Queue(name, connection=redis_client).empty()


def test_each_event_loop_gets_its_own_client(redis_client: redis.Redis) -> None:
    # One app (one service) served on two loops in turn, as two test clients do: a client
    # whose connections belong to the first loop would fail on the second.
    app = create_app(make_settings(**PARKED))
    for _ in range(2):
        with TestClient(app) as c:
            assert c.post("/v1/jobs", json=plan(5)).status_code == 202
    for name in PARKED.values():
        Queue(name, connection=redis_client).empty()


def test_rest_and_grpc_count_in_one_rate_window(keys: KeyRegistry,
                                                redis_client: redis.Redis) -> None:
    key = keys.add(unique("win"), KeyLimits(rate="4/minute"))
    auth = {"Authorization": f"Bearer {key}"}
    server, port, reporter = build_server(make_settings(**PARKED), port=0, host="127.0.0.1")
    ch = grpc.insecure_channel(f"127.0.0.1:{port}")
    stub = pb_grpc.RoutePlannerStub(ch)
    meta = (("authorization", f"Bearer {key}"),)
    try:
        with TestClient(create_app(make_settings(**PARKED))) as c:
            seen = [c.get("/v1/jobs", headers=auth).headers["ratelimit-remaining"]]
            _, call = stub.ListJobs.with_call(pb.ListJobsRequest(), metadata=meta)
            seen.append(dict(call.trailing_metadata() or ())["ratelimit-remaining"])
            seen.append(c.get("/v1/jobs", headers=auth).headers["ratelimit-remaining"])
            _, call = stub.ListJobs.with_call(pb.ListJobsRequest(), metadata=meta)
            seen.append(dict(call.trailing_metadata() or ())["ratelimit-remaining"])
            assert seen == ["3", "2", "1", "0"]
            assert c.get("/v1/jobs", headers=auth).status_code == 429
            with pytest.raises(grpc.RpcError) as err:
                stub.ListJobs(pb.ListJobsRequest(), metadata=meta)
            assert err.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
    finally:
        ch.close()
        reporter.stop_event.set()
        server.stop(grace=None)


def test_execute_async_sends_one_transaction_and_refuses_scripts(
        redis_client: redis.Redis) -> None:
    settings = make_settings()
    name = f"dttgf-test-async:{uuid.uuid4().hex}"

    async def send() -> list[object]:
        ar = connect_async(settings)
        try:
            p = redis_client.pipeline()
            p.multi()
            p.set(name, b"1", ex=60)
            p.rpush(name + ":l", b"a", b"b")
            p.expire(name + ":l", 60)
            out = await execute_async(ar, p)
            q = redis_client.pipeline()
            q.multi()
            q.register_script("return 1")(keys=[name], client=q)
            with pytest.raises(ValueError, match="script"):
                await execute_async(ar, q)
            return out
        finally:
            await ar.aclose()

    assert asyncio.run(send()) == [True, 2, True]
    assert redis_client.get(name) == b"1" and redis_client.lrange(name + ":l", 0, -1) == [
        b"a", b"b"]
    redis_client.delete(name, name + ":l")


@given(st.integers(1, 60), st.integers(0, 80), st.booleans())
@settings(max_examples=200, deadline=None)
def test_a_body_short_enough_to_skip_counting_is_within_the_limits(
        max_sites: int, n: int, spaced: bool) -> None:
    sites = [{"x": i % 7, "y": 0} if i % 3 else i for i in range(n)]
    body = json.dumps({"sites": sites},
                      separators=(", ", ": ") if spaced else (",", ":")).encode()
    assume(fits_uncounted(len(body), max_sites))
    assert count_sites(body, max_sites) == n <= max_sites


def test_a_body_past_the_limit_is_never_too_short_to_count() -> None:
    # The densest sites array, one byte a site: max_sites + 1 of them must be counted.
    for max_sites in (1, 2, 10, 1000):
        body = json.dumps({"sites": [0] * (max_sites + 1)}, separators=(",", ":")).encode()
        assert not fits_uncounted(len(body), max_sites)
        with pytest.raises(TooLargeError):
            count_sites(body, max_sites)
