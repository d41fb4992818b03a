"""API keys, per-key limits and idempotent submits (app/service/access.py, §22), over REST
and gRPC against the real Redis; the job-ending paths that need a worker are in
tests/workers/test_jobs.py."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator

import grpc
import pytest
import redis
from fastapi.testclient import TestClient
from google.rpc import error_details_pb2, status_pb2
from grpc_health.v1 import health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection_pb2, reflection_pb2_grpc
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from app.api.main import create_app
from app.grpc.gen.dttgf.v1 import route_planner_pb2 as pb
from app.grpc.gen.dttgf.v1 import route_planner_pb2_grpc as pb_grpc
from app.grpc.server import build_server
from app.service.access import (
    Caller,
    KeyLimits,
    KeyRegistry,
    bearer_token,
    caller_for,
    key_digest,
)
from app.service.errors import QuotaExceededError
from app.service.jobs import PlannerService
from app.service.schemas import PlanRequest
from app.service.store import (
    API_KEY_NAMES,
    API_KEYS,
    JobStore,
    job_key,
    jobs_key,
    owner_keys,
    queued_keys,
)
from dttgf_core.errors import TooLargeError
from tests.app.conftest import REDIS_URL, make_settings

SITES = [{"x": float(i * 10), "y": float(i * i % 13)} for i in range(12)]
# Queues no worker listens to: these tests's jobs stay queued unless a test runs one.
PARKED = {"queue_name": "dttgf-test-access", "sync_queue_name": "dttgf-test-access-sync"}


def body(seed: int = 0, n: int = 12) -> dict:
    return {"sites": SITES[:n] if n <= len(SITES) else
            [{"x": float(i), "y": float(i * 7 % 11)} for i in range(n)], "seed": seed}


@pytest.fixture()
def keys(redis_client: redis.Redis) -> Iterator[KeyRegistry]:
    """A key registry; every key is removed afterwards, so the rest of the suite runs open."""
    reg = KeyRegistry(redis_client)
    yield reg
    redis_client.delete(API_KEYS, API_KEY_NAMES)


def unique(prefix: str) -> str:
    # Rate windows and per-key sets live on in Redis: a fresh name per test.
    return f"{prefix}-{uuid.uuid4().hex[:8]}"


@pytest.fixture()
def app_client(redis_client: redis.Redis) -> Iterator[TestClient]:
    with TestClient(create_app(make_settings(**PARKED))) as c:
        yield c


def bearer(key: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"}


# ------------------------------------------------------------------ keys
@given(st.text(min_size=1, max_size=40))
@settings(max_examples=50, deadline=None)
def test_bearer_token_takes_the_token_of_a_bearer_value_only(token: str) -> None:
    assume(token.strip() and " " not in token.strip() and token == token.strip())
    assert bearer_token(f"Bearer {token}") == token
    assert bearer_token(f"bearer  {token} ") == token
    assert bearer_token(f"Basic {token}") is None
    assert bearer_token(token) is None or token.lower() == "bearer"


def test_keys_are_stored_hashed_and_never_in_clear(keys: KeyRegistry,
                                                   redis_client: redis.Redis) -> None:
    name = unique("fleet")
    key = keys.add(name, KeyLimits(rate="7/second", max_jobs=3))
    assert key.startswith("dttgf_") and len(key) >= 40
    assert redis_client.hexists(API_KEYS, key_digest(key))
    for name_ in (API_KEYS, API_KEY_NAMES):
        for stored in redis_client.hgetall(name_).values():
            assert key.encode() not in stored
    (rec,) = [r for r in keys.list() if r.name == name]
    assert rec.revoked_at is None and rec.limits.max_jobs == 3
    with pytest.raises(ValueError, match="exists"):
        keys.add(name)
    keys.revoke(name)
    assert not redis_client.hexists(API_KEYS, key_digest(key))
    with pytest.raises(ValueError, match="no live key"):
        keys.revoke(name)
    # A revoked name may get a new key.
    assert keys.add(name) != key
    with pytest.raises(ValueError, match="letters"):
        keys.add("no spaces")
    with pytest.raises(ValueError, match="rate"):
        keys.add(unique("x"), KeyLimits(rate="fast"))


def test_limits_default_to_the_settings() -> None:
    from app.service.access import KeyRecord

    s = make_settings(key_rate="9/minute", key_max_jobs=4, max_sites=500,
                      max_time_limit_s=10)
    c = caller_for(KeyRecord(name="a", created_at=0.0), s)
    assert (c.rate.amount, c.rate.get_expiry(), c.max_jobs, c.max_sites, c.max_work) == (
        9, 60, 4, 500, 5000.0)
    own = caller_for(KeyRecord(name="a", created_at=0.0,
                               limits=KeyLimits(rate="2/second", max_sites=7)), s)
    assert (own.rate.amount, own.max_sites, own.max_jobs) == (2, 7, 4)


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    import os

    env = {**os.environ, "DTTGF_REDIS_URL": REDIS_URL}
    return subprocess.run([sys.executable, "-m", "app.cli", "keys", *args], env=env,
                          capture_output=True, text=True, timeout=120)


def test_keys_command_adds_lists_and_revokes(keys: KeyRegistry, app_client: TestClient) -> None:
    name = unique("cli")
    res = run_cli("add", name, "--rate", "3/second", "--max-jobs", "2", "--max-sites", "50")
    assert res.returncode == 0, res.stderr
    key = res.stdout.strip().splitlines()[-1]
    assert key.startswith("dttgf_") and " " not in key
    assert app_client.get("/v1/jobs", headers=bearer(key)).status_code == 200
    listed = run_cli("list")
    assert listed.returncode == 0 and name in listed.stdout and key not in listed.stdout
    assert "max_jobs 2" in listed.stdout and "max_sites 50" in listed.stdout
    assert run_cli("add", name).returncode == 2  # a live key of that name exists
    assert run_cli("revoke", name).returncode == 0
    assert "revoked" in run_cli("list").stdout
    assert app_client.get("/v1/jobs", headers=bearer(key)).status_code == 401


# ------------------------------------------------------------------ REST access
def test_open_until_a_key_exists_then_every_request_needs_one(
        keys: KeyRegistry, app_client: TestClient, redis_client: redis.Redis) -> None:
    c = app_client
    redis_client.delete(API_KEYS, API_KEY_NAMES)
    opened = c.post("/v1/jobs", json=body())
    assert opened.status_code == 202 and "ratelimit-limit" not in opened.headers
    key = keys.add(unique("a"))
    for method, path in (("GET", "/v1/jobs"), ("GET", f"/v1/jobs/{opened.json()['job_id']}"),
                         ("POST", "/v1/jobs"), ("GET", "/v1/solvers")):
        resp = c.request(method, path, json=body() if method == "POST" else None)
        assert resp.status_code == 401, (path, resp.text)
        assert resp.headers["content-type"] == "application/problem+json"
        assert resp.headers["www-authenticate"].startswith("Bearer")
        wrong = c.request(method, path, headers=bearer(key + "x"))
        assert wrong.status_code == 401 and key not in wrong.text
    # The key is asked for before the body is read: a body that is not JSON is a 401 too.
    assert c.post("/v1/jobs", content=b"{not json",
                  headers={"content-type": "application/json"}).status_code == 401
    # Health, the console and the docs stay open; /readyz names no worker (no host, PID).
    assert c.get("/healthz").status_code == 200
    assert c.get("/readyz").status_code in (200, 503)
    assert c.get("/").status_code == 200
    ok = c.get("/v1/solvers", headers=bearer(key))
    assert ok.status_code == 200
    # A job made in open mode has no owner: no key sees it.
    assert c.get(f"/v1/jobs/{opened.json()['job_id']}", headers=bearer(key)).status_code == 404


def test_a_key_sees_and_cancels_only_its_own_jobs(keys: KeyRegistry,
                                                  app_client: TestClient) -> None:
    c = app_client
    a, b = keys.add(unique("a")), keys.add(unique("b"))
    job = c.post("/v1/jobs", json=body(), headers=bearer(a))
    assert job.status_code == 202
    job_id = job.json()["job_id"]
    assert c.get(f"/v1/jobs/{job_id}", headers=bearer(a)).status_code == 200
    for method, path in (("GET", f"/v1/jobs/{job_id}"), ("GET", f"/v1/jobs/{job_id}/best"),
                         ("GET", f"/v1/jobs/{job_id}/sites"),
                         ("GET", f"/v1/jobs/{job_id}/result"),
                         ("GET", f"/v1/jobs/{job_id}/result?format=csv"),
                         ("DELETE", f"/v1/jobs/{job_id}")):
        resp = c.request(method, path, headers=bearer(b))
        assert resp.status_code == 404, (method, path, resp.text)
    assert c.get(f"/v1/jobs/{job_id}", headers=bearer(a)).json()["status"] == "queued"
    listed_a = [j["job_id"] for j in c.get("/v1/jobs", headers=bearer(a)).json()["jobs"]]
    listed_b = [j["job_id"] for j in c.get("/v1/jobs", headers=bearer(b)).json()["jobs"]]
    assert listed_a == [job_id] and listed_b == []
    assert c.delete(f"/v1/jobs/{job_id}", headers=bearer(a)).json()["status"] == "cancelled"


def test_rate_limit_is_429_with_retry_after_and_ratelimit_headers(
        keys: KeyRegistry, app_client: TestClient) -> None:
    key = keys.add(unique("rate"), KeyLimits(rate="3/second"))
    seen = []
    for _ in range(4):
        resp = app_client.get("/v1/jobs", headers=bearer(key))
        seen.append((resp.status_code, resp.headers.get("ratelimit-remaining")))
        assert resp.headers["ratelimit-limit"] == "3"
        assert resp.headers["ratelimit-policy"] == "3;w=1"
        assert 0 <= int(resp.headers["ratelimit-reset"]) <= 1
    assert seen == [(200, "2"), (200, "1"), (200, "0"), (429, "0")]
    assert resp.headers["content-type"] == "application/problem+json"
    assert resp.headers["retry-after"] == "1" and "rate" in resp.json()["detail"]
    # Every response of a keyed caller carries them, errors too (a 404 here).
    time.sleep(1.05)
    missing = app_client.get(f"/v1/jobs/{'0' * 32}", headers=bearer(key))
    assert missing.status_code == 404 and missing.headers["ratelimit-remaining"] == "2"


def test_a_key_over_its_rate_is_refused_without_asking_redis_until_its_window_has_room(
        keys: KeyRegistry, app_client: TestClient) -> None:
    name = unique("full")
    key = keys.add(name, KeyLimits(rate="2/second"))
    codes = [app_client.get("/v1/solvers", headers=bearer(key)).status_code for _ in range(3)]
    assert codes == [200, 200, 429]
    # Revoked now, but this process knows the window is full: a 429 still (no Redis
    # call tells it of the revocation), with the same fields.
    keys.revoke(name)
    again = app_client.get("/v1/solvers", headers=bearer(key))
    assert again.status_code == 429 and again.headers["ratelimit-remaining"] == "0"
    assert again.headers["retry-after"] == "1"
    time.sleep(1.05)
    assert app_client.get("/v1/solvers", headers=bearer(key)).status_code == 401


def test_quota_of_jobs_sites_and_work_per_key(keys: KeyRegistry, app_client: TestClient,
                                              redis_client: redis.Redis) -> None:
    c = app_client
    key = keys.add(unique("quota"), KeyLimits(max_jobs=2, max_sites=12, max_work=30.0))
    h = bearer(key)
    first = c.post("/v1/jobs", json={**body(), "time_limit_s": 2}, headers=h)  # 24 site-s
    assert first.status_code == 202
    # Work: 24 queued + 12 x 1 > 30.
    over = c.post("/v1/jobs", json={**body(), "time_limit_s": 1}, headers=h)
    assert over.status_code == 429, over.text
    assert "max_work" in over.json()["detail"] and int(over.headers["retry-after"]) >= 1
    assert "ratelimit-limit" in over.headers
    second = c.post("/v1/jobs", json={**body(n=3), "time_limit_s": 1}, headers=h)
    assert second.status_code == 202
    full = c.post("/v1/jobs", json={**body(n=3), "time_limit_s": 0.1}, headers=h)
    assert full.status_code == 429 and "max_jobs 2" in full.json()["detail"]
    assert int(full.headers["retry-after"]) >= 1
    # Sites: a 413 naming sites (waiting never makes a job fit).
    big = c.post("/v1/jobs", json=body(n=13), headers=h)
    assert big.status_code == 413 and big.json()["field"] == "sites"
    # Another key is not held up by this one's quota.
    other = keys.add(unique("other"))
    assert c.post("/v1/jobs", json=body(), headers=bearer(other)).status_code == 202
    # Cancelling one makes room again (the release on cancel).
    c.delete(f"/v1/jobs/{first.json()['job_id']}", headers=h)
    assert c.post("/v1/jobs", json={**body(n=3), "time_limit_s": 0.1},
                  headers=h).status_code == 202


# ------------------------------------------------------------------ admission releases
def caller(name: str, **over: float) -> Caller:
    from limits import parse

    lim = {"max_jobs": 10, "max_sites": 1000, "max_work": 1e6, **over}
    return Caller(name=name, rate=parse("1000/second"), max_jobs=int(lim["max_jobs"]),
                  max_sites=int(lim["max_sites"]), max_work=float(lim["max_work"]))


def key_counts(r: redis.Redis, owner: str) -> tuple[int, int]:
    active, sizes = owner_keys(owner)
    return int(r.zcard(active)), int(r.hlen(sizes))


def test_the_key_counts_follow_a_job_through_start_retry_and_failure(
        redis_client: redis.Redis) -> None:
    from workers.runtime import Reaper

    r = redis_client
    s = make_settings(**PARKED, max_attempts=2)
    svc = PlannerService(r, s)
    who = caller(unique("life"))
    req = PlanRequest.model_validate(body())
    job_id = svc.submit(req, caller=who).job_id
    assert key_counts(r, who.name) == (1, 1)
    assert r.zscore(jobs_key(who.name), job_id) is not None
    # Running: still one of its jobs, no longer queued work.
    assert svc.store.start(job_id, "lost-host-1-abc", 1, owner=who.name)
    assert key_counts(r, who.name) == (1, 0)
    # Its worker dies; the reaper queues it again: queued work again, counted once.
    r.delete(f"dttgf:job:{job_id}:lease")
    # reap_running, not tick: a new reaper waits a lease TTL before it reaps (§24).
    reap = Reaper(r, s)
    reap.reap_running()
    assert svc.view(job_id).status == "queued" and key_counts(r, who.name) == (1, 1)
    # It dies once more: failed for good, and out of every count.
    assert svc.store.start(job_id, "lost-host-2-abc", 2, owner=who.name)
    reap.reap_running()
    assert svc.view(job_id).status == "failed"
    assert key_counts(r, who.name) == (0, 0)
    zset, sizes, _ = queued_keys()
    assert r.zscore(zset, job_id) is None and not r.hexists(sizes, job_id)


def test_cancel_while_queued_releases_and_a_full_key_is_429(redis_client: redis.Redis) -> None:
    r = redis_client
    svc = PlannerService(r, make_settings(**PARKED))
    who = caller(unique("cancel"), max_jobs=1)
    req = PlanRequest.model_validate(body())
    job_id = svc.submit(req, caller=who).job_id
    with pytest.raises(QuotaExceededError, match="max_jobs 1"):
        svc.submit(req, caller=who)
    assert key_counts(r, who.name) == (1, 1)  # the refused submit wrote nothing
    svc.cancel(job_id, owner=who.name)
    assert key_counts(r, who.name) == (0, 0)
    svc.submit(req, caller=who)
    # Expired members (RQ dropped the job at its queued TTL) are swept at the next submit.
    active, _ = owner_keys(who.name)
    r.zadd(active, {"f" * 32: time.time() - 1})
    assert key_counts(r, who.name) == (2, 1)
    svc.cancel(svc.list_jobs(owner=who.name).jobs[0].job_id, owner=who.name)
    svc.submit(req, caller=who)
    assert r.zscore(active, "f" * 32) is None


def test_sync_jobs_count_for_their_key_only(redis_client: redis.Redis) -> None:
    r = redis_client
    svc = PlannerService(r, make_settings(**PARKED))
    who = caller(unique("sync"), max_jobs=1)
    req = PlanRequest.model_validate(body())
    job_id = svc.submit(req, sync=True, caller=who).job_id
    zset, _, _ = queued_keys()
    assert key_counts(r, who.name) == (1, 0) and r.zscore(zset, job_id) is None
    with pytest.raises(QuotaExceededError):
        svc.submit(req, sync=True, caller=who)
    with pytest.raises(TooLargeError, match="max_sites"):
        svc.validate(PlanRequest.model_validate(body(n=20)), caller=caller("t", max_sites=19))
    JobStore(r, svc.settings).finish(job_id, "failed", owner=who.name)
    assert key_counts(r, who.name) == (0, 0)


# ------------------------------------------------------------------ idempotency
def test_a_retry_with_the_same_idempotency_key_returns_the_first_job(
        keys: KeyRegistry, app_client: TestClient) -> None:
    c = app_client
    a, b = keys.add(unique("idem")), keys.add(unique("idem"))
    idem = {"Idempotency-Key": f'"{uuid.uuid4()}"'}
    first = c.post("/v1/jobs", json=body(), headers={**bearer(a), **idem})
    again = c.post("/v1/jobs", json=body(), headers={**bearer(a), **idem})
    assert first.status_code == again.status_code == 202
    assert first.json()["job_id"] == again.json()["job_id"]
    assert again.headers["idempotent-replayed"] == "true"
    assert again.headers["location"] == first.headers["location"]
    assert "idempotent-replayed" not in first.headers
    assert len(c.get("/v1/jobs", headers=bearer(a)).json()["jobs"]) == 1
    # The same key with another body: 422 naming it (the IETF draft).
    other = c.post("/v1/jobs", json=body(seed=1), headers={**bearer(a), **idem})
    assert other.status_code == 422 and other.json()["field"] == "Idempotency-Key"
    # Keys are per API key: another key's same Idempotency-Key is a job of its own.
    theirs = c.post("/v1/jobs", json=body(), headers={**bearer(b), **idem})
    assert theirs.status_code == 202 and theirs.json()["job_id"] != first.json()["job_id"]
    bad = c.post("/v1/jobs", json=body(), headers={**bearer(a), "Idempotency-Key": "x" * 256})
    assert bad.status_code == 422


def test_two_concurrent_retries_make_one_job(redis_client: redis.Redis) -> None:
    svc = PlannerService(redis_client, make_settings(**PARKED))
    who = caller(unique("race"))
    req = PlanRequest.model_validate(body())
    for _ in range(5):
        idem = str(uuid.uuid4())
        out: list[object] = []
        go = threading.Barrier(2)

        def submit(idem: str = idem, out: list[object] = out,
                   go: threading.Barrier = go) -> None:
            go.wait()
            try:
                out.append(svc.submit_job(req, caller=who, idempotency_key=idem).view.job_id)
            except Exception as exc:
                out.append(exc)

        threads = [threading.Thread(target=submit) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        ids = {x for x in out if isinstance(x, str)}
        # One job; the loser got it too, or a 409 (the first was still being written).
        assert len(ids) == 1, out
        assert all(isinstance(x, str) or type(x).__name__ == "IdempotencyInProgressError"
                   for x in out), out
        assert svc.submit_job(req, caller=who, idempotency_key=idem).view.job_id in ids
    assert len(svc.list_jobs(owner=who.name).jobs) == 5


def test_a_failed_submit_forgets_its_idempotency_key(redis_client: redis.Redis) -> None:
    svc = PlannerService(redis_client, make_settings(**PARKED))
    who = caller(unique("fail"), max_jobs=1)
    req = PlanRequest.model_validate(body())
    svc.submit(req, caller=who)
    with pytest.raises(QuotaExceededError):
        svc.submit_job(req, caller=who, idempotency_key="k1")
    # Nothing was recorded: once there is room the same key submits.
    svc.cancel(svc.list_jobs(owner=who.name).jobs[0].job_id, owner=who.name)
    done = svc.submit_job(req, caller=who, idempotency_key="k1")
    assert not done.replayed and redis_client.exists(job_key(done.view.job_id))


# ------------------------------------------------------------------ gRPC
@pytest.fixture()
def grpc_channel(redis_client: redis.Redis) -> Iterator[grpc.Channel]:
    server, port, reporter = build_server(make_settings(**PARKED), port=0, host="127.0.0.1")
    ch = grpc.insecure_channel(f"127.0.0.1:{port}")
    yield ch
    ch.close()
    reporter.stop_event.set()
    server.stop(grace=None)


@pytest.fixture()
def grpc_stub(grpc_channel: grpc.Channel) -> pb_grpc.RoutePlannerStub:
    return pb_grpc.RoutePlannerStub(grpc_channel)


def grpc_request(seed: int = 0, request_id: str = "", n: int = len(SITES),
                 time_limit_s: float | None = None) -> pb.PlanRequest:
    sites = [pb.Site(x=s["x"], y=s["y"]) for s in body(seed, n)["sites"]]
    msg = pb.PlanRequest(sites=sites, seed=seed, request_id=request_id)
    if time_limit_s is not None:
        msg.time_limit_s = time_limit_s
    return msg


def meta(key: str) -> tuple[tuple[str, str]]:
    return (("authorization", f"Bearer {key}"),)


def retry_info(err: grpc.RpcError) -> error_details_pb2.RetryInfo:
    raw = dict(err.trailing_metadata() or ())["grpc-status-details-bin"]
    status = status_pb2.Status.FromString(raw)
    info = error_details_pb2.RetryInfo()
    assert status.details[0].Unpack(info)
    return info


def test_grpc_keys_ownership_limits_and_request_id(keys: KeyRegistry,
                                                   grpc_stub: pb_grpc.RoutePlannerStub) -> None:
    stub = grpc_stub
    a = keys.add(unique("ga"), KeyLimits(max_jobs=2))
    b = keys.add(unique("gb"))
    slow = keys.add(unique("gs"), KeyLimits(rate="2/second"))
    with pytest.raises(grpc.RpcError) as err:
        stub.ListJobs(pb.ListJobsRequest())
    assert err.value.code() == grpc.StatusCode.UNAUTHENTICATED
    with pytest.raises(grpc.RpcError) as err:
        stub.GetJob(pb.JobRef(job_id="0" * 32), metadata=meta(a + "x"))
    assert err.value.code() == grpc.StatusCode.UNAUTHENTICATED and a not in err.value.details()
    job, call = stub.SubmitJob.with_call(grpc_request(request_id="r1"), metadata=meta(a))
    trailing = dict(call.trailing_metadata() or ())
    assert trailing["ratelimit-limit"] == "100" and "ratelimit-remaining" in trailing
    again = stub.SubmitJob(grpc_request(request_id="r1"), metadata=meta(a))
    assert again.job_id == job.job_id
    with pytest.raises(grpc.RpcError) as err:
        stub.SubmitJob(grpc_request(seed=3, request_id="r1"), metadata=meta(a))
    assert err.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    # Another key: NOT_FOUND for a's job, and its list is empty.
    for rpc in (stub.GetJob, stub.CancelJob, stub.GetBestTour):
        with pytest.raises(grpc.RpcError) as err:
            rpc(pb.JobRef(job_id=job.job_id), metadata=meta(b))
        assert err.value.code() == grpc.StatusCode.NOT_FOUND
    with pytest.raises(grpc.RpcError) as err:
        stub.GetResult(pb.ResultRequest(job_id=job.job_id), metadata=meta(b))
    assert err.value.code() == grpc.StatusCode.NOT_FOUND
    with pytest.raises(grpc.RpcError) as err:
        next(iter(stub.WatchJob(pb.JobRef(job_id=job.job_id), metadata=meta(b))))
    assert err.value.code() == grpc.StatusCode.NOT_FOUND
    assert not stub.ListJobs(pb.ListJobsRequest(), metadata=meta(b)).jobs
    # A key over its rate (2/s): RESOURCE_EXHAUSTED with RetryInfo, then room again.
    for _ in range(2):
        stub.ListJobs(pb.ListJobsRequest(), metadata=meta(slow))
    with pytest.raises(grpc.RpcError) as err:
        stub.ListJobs(pb.ListJobsRequest(), metadata=meta(slow))
    assert err.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
    assert retry_info(err.value).retry_delay.seconds >= 1
    assert dict(err.value.trailing_metadata() or ())["ratelimit-remaining"] == "0"
    time.sleep(1.05)
    stub.ListJobs(pb.ListJobsRequest(), metadata=meta(slow))
    assert [j.job_id for j in stub.ListJobs(pb.ListJobsRequest(), metadata=meta(a)).jobs] == [
        job.job_id]
    # a's quota: a second job fits, a third is RESOURCE_EXHAUSTED with RetryInfo.
    stub.SubmitJob(grpc_request(seed=1), metadata=meta(a))
    with pytest.raises(grpc.RpcError) as err:
        stub.SubmitJob(grpc_request(seed=2), metadata=meta(a))
    assert err.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
    assert "max_jobs 2" in (err.value.details() or "")
    assert retry_info(err.value).retry_delay.seconds >= 1
    assert stub.CancelJob(pb.JobRef(job_id=job.job_id), metadata=meta(a)).status == (
        pb.JOB_STATUS_CANCELLED)


def test_grpc_watch_ends_with_the_rate_limit_trailers(keys: KeyRegistry,
                                                      grpc_stub: pb_grpc.RoutePlannerStub
                                                      ) -> None:
    stub = grpc_stub
    a = keys.add(unique("wa"), KeyLimits(rate="50/minute"))
    b = keys.add(unique("wb"))
    job = stub.SubmitJob(grpc_request(seed=11), metadata=meta(a))
    stub.CancelJob(pb.JobRef(job_id=job.job_id), metadata=meta(a))
    # A watch of a finished job: one update, then the end, with the fields of its count.
    call = stub.WatchJob(pb.JobRef(job_id=job.job_id), metadata=meta(a))
    updates = list(call)
    assert [u.job.status for u in updates] == [pb.JOB_STATUS_CANCELLED]
    trailing = dict(call.trailing_metadata() or ())
    assert trailing["ratelimit-limit"] == "50" and trailing["ratelimit-policy"] == "50;w=60"
    assert int(trailing["ratelimit-remaining"]) == 47  # submit, cancel, watch
    # A watch that fails after it was counted (another key's job) carries them too.
    call = stub.WatchJob(pb.JobRef(job_id=job.job_id), metadata=meta(b))
    with pytest.raises(grpc.RpcError) as err:
        list(call)
    assert err.value.code() == grpc.StatusCode.NOT_FOUND
    assert dict(err.value.trailing_metadata() or ())["ratelimit-limit"] == "100"


def test_an_idempotency_record_never_outlives_its_job(redis_client: redis.Redis) -> None:
    from app.service.admission import idempotency_ttl
    from app.service.jobs import idempotency_record

    s = make_settings(**PARKED, idempotency_ttl_s=10**7, pending_ttl_s=3600)
    assert idempotency_ttl(s) == 3600
    assert idempotency_ttl(make_settings(idempotency_ttl_s=60)) == 60
    svc = PlannerService(redis_client, s)
    who = caller(unique("ttl"))
    req = PlanRequest.model_validate(body())
    svc.submit_job(req, caller=who, idempotency_key="ttl-1")
    record, _ = idempotency_record(who.name, "ttl-1", req)
    assert 3590 <= redis_client.ttl(record) <= 3600


def test_grpc_per_key_sites_and_work_a_revoked_key_and_open_health(
        keys: KeyRegistry, grpc_channel: grpc.Channel) -> None:
    stub = pb_grpc.RoutePlannerStub(grpc_channel)
    name = unique("gq")
    key = keys.add(name, KeyLimits(max_jobs=5, max_sites=12, max_work=30.0))
    # Keys exist: health and reflection still answer a caller without one.
    health = health_pb2_grpc.HealthStub(grpc_channel)
    assert health.Check(health_pb2.HealthCheckRequest(service="")).status in (
        health_pb2.HealthCheckResponse.SERVING, health_pb2.HealthCheckResponse.NOT_SERVING)
    refl = reflection_pb2_grpc.ServerReflectionStub(grpc_channel)
    names = {s.name for resp in refl.ServerReflectionInfo(iter([
        reflection_pb2.ServerReflectionRequest(list_services="")]))
        for s in resp.list_services_response.service}
    assert "dttgf.v1.RoutePlanner" in names
    # Work: 12 sites x 2 s queued; 12 x 1 more passes max_work 30, with RetryInfo.
    first = stub.SubmitJob(grpc_request(time_limit_s=2), metadata=meta(key))
    with pytest.raises(grpc.RpcError) as err:
        stub.SubmitJob(grpc_request(seed=1, time_limit_s=1), metadata=meta(key))
    assert err.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
    assert "max_work" in (err.value.details() or "")
    assert retry_info(err.value).retry_delay.seconds >= 1
    # Sites: past the key's max_sites, RESOURCE_EXHAUSTED naming sites, and no retry
    # advice (as REST's 413: no wait makes the job fit).
    with pytest.raises(grpc.RpcError) as err:
        stub.SubmitJob(grpc_request(seed=2, n=13, time_limit_s=0.1), metadata=meta(key))
    assert err.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
    assert (err.value.details() or "").startswith("sites")
    trailing = dict(err.value.trailing_metadata() or ())
    assert "retry-after" not in trailing and "grpc-status-details-bin" not in trailing
    assert trailing["ratelimit-limit"] == "100"
    # Revoked: every call of the key is UNAUTHENTICATED, its own job's too.
    keys.revoke(name)
    for rpc in (stub.GetJob, stub.CancelJob):
        with pytest.raises(grpc.RpcError) as err:
            rpc(pb.JobRef(job_id=first.job_id), metadata=meta(key))
        assert err.value.code() == grpc.StatusCode.UNAUTHENTICATED
        assert key not in (err.value.details() or "")
