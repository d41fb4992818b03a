"""JobCallbacks publish the best tour so far: throttled, rotated to home, versioned,
with the job's TTL, and once more when the decode stage ends (real Redis)."""

from __future__ import annotations

import json
import os
import uuid
from collections.abc import Iterator

import numpy as np
import pytest
import redis

from app.service import codec
from app.service.store import JobStore, as_bytes, as_text, best_key, job_key
from dttgf_core.callbacks import TourCallbacks
from tests.app.conftest import REDIS_URL, make_settings
from workers.jobs import JobCallbacks


@pytest.fixture()
def job() -> Iterator[tuple[redis.Redis, JobStore, str]]:
    r = redis.Redis.from_url(REDIS_URL)
    try:
        r.ping()
    except redis.ConnectionError as exc:
        pytest.fail(f"these tests need a real Redis at {REDIS_URL}: {exc}")
    job_id = uuid.uuid4().hex
    r.hset(job_key(job_id), mapping={"status": "running", "params": "{}"})
    r.expire(job_key(job_id), 500)
    yield r, JobStore(r, make_settings()), job_id
    r.delete(job_key(job_id), best_key(job_id))


def _callbacks(r: redis.Redis, store: JobStore, job_id: str, home: int = 2) -> JobCallbacks:
    return JobCallbacks(r, store, job_id, time_limit=5.0, interval=0.01, cancel_poll=0.1,
                        tour_interval=1000.0, home=home)


def _best(r: redis.Redis, job_id: str) -> dict[str, object]:
    raw = {as_text(k): v for k, v in r.hgetall(best_key(job_id)).items()}
    return {"tour": codec.unpack(as_bytes(raw["tour"]))["tour"].tolist(),
            "version": int(raw["version"]), "stage": as_text(raw["stage"]),
            "length": float(raw["length"])}


def _progress(r: redis.Redis, job_id: str) -> dict:
    return json.loads(r.hget(job_key(job_id), "progress") or "{}")


def test_tours_are_throttled_rotated_versioned_and_final(job) -> None:
    r, store, job_id = job
    cb = _callbacks(r, store, job_id)
    assert isinstance(cb, TourCallbacks)
    cb.on_stage_start("decode")
    cb.on_improvement("decode", 10.0, 0.1)
    assert cb.wants_tour()  # the first tour is always wanted
    cb.on_tour("decode", np.array([0, 1, 2, 3], dtype=np.int32), 10.0)
    assert _best(r, job_id) == {"tour": [2, 3, 0, 1], "version": 1, "stage": "decode",
                                "length": 10.0}
    assert _progress(r, job_id)["tour_version"] == 1
    # The best tour lives as long as the job's hash.
    assert abs(r.ttl(best_key(job_id)) - r.ttl(job_key(job_id))) <= 1
    # Within the interval: not wanted, so the search maps no tour.
    cb.on_improvement("decode", 9.0, 0.2)
    assert not cb.wants_tour()
    # The decode stage ends with an improvement unpublished: the final tour is wanted.
    cb.on_stage_end("decode", 1.0)
    assert cb.wants_tour()
    cb.on_tour("decode", np.array([3, 2, 1, 0], dtype=np.int32), 9.0)
    assert _best(r, job_id)["version"] == 2 and _best(r, job_id)["tour"] == [2, 1, 0, 3]
    assert _progress(r, job_id)["tour_version"] == 2
    # A retry goes on from the published versions; with nothing new the decode end
    # wants no tour.
    again = _callbacks(r, store, job_id)
    assert again.tour_version == 2
    again.on_stage_end("decode", 1.0)
    assert not again.wants_tour()


def test_a_lost_job_gets_no_tour_and_stops(job) -> None:
    r, store, job_id = job
    cb = _callbacks(r, store, job_id, home=0)
    r.delete(job_key(job_id))
    assert cb.wants_tour()
    cb.on_tour("decode", np.arange(4, dtype=np.int32), 3.0)
    assert cb.lost and cb.should_stop() and cb.tour_version == 0
    assert not r.exists(best_key(job_id)) and not r.exists(job_key(job_id))
    assert not cb.wants_tour()


def test_failures_tell_clients_only_what_is_meant_for_them() -> None:
    """One burst worker runs four jobs of a parked queue: a job that plans keeps its sites;
    one that fails on a bug records a generic message (the traceback goes to the worker's
    log); one that fails with a DTTGFError keeps its message; one cancelled while queued
    dropped its sites at once and never runs. Every job left the admission control's
    queued jobs (docs/decisions.md §19), and its API key's (§22): the four are one key's."""
    import subprocess

    from limits import parse

    from app.service.access import Caller
    from app.service.jobs import PlannerService
    from app.service.schemas import PlanRequest
    from app.service.store import owner_keys, queued_keys, sites_key
    from tests.app.conftest import WorkerPool
    from workers.jobs import INTERNAL_ERROR

    r = redis.Redis.from_url(REDIS_URL)
    queue = "dttgf-test-worker-failures"
    s = make_settings(queue_name=queue)
    svc = PlannerService(r, s)
    req = PlanRequest(sites=[{"x": float(i), "y": float(i * i % 11)} for i in range(20)],
                      time_limit_s=0.2)
    who = Caller(name=f"worker-test-{os.getpid()}", rate=parse("100/second"), max_jobs=10,
                 max_sites=100, max_work=1e6)
    ok, bug, gone, cancelled = (svc.submit(req, caller=who).job_id for _ in range(4))
    active, queued_sizes = owner_keys(who.name)
    assert r.zcard(active) == 4 and r.hlen(queued_sizes) == 4
    r.set(sites_key(bug), b"not a codec blob", keepttl=True)
    r.delete(sites_key(gone))
    svc.cancel(cancelled)
    assert not r.exists(sites_key(cancelled))  # no result: nothing to export
    proc = WorkerPool(r).start({"DTTGF_QUEUE_NAME": queue}, burst=True)
    try:
        _, err = proc.communicate(timeout=600)
    except subprocess.TimeoutExpired:
        proc.kill()
        raise
    log = err.decode(errors="replace")
    assert svc.view(ok).status == "succeeded"
    assert r.ttl(sites_key(ok)) > 0  # the result's exports need them
    failed = svc.view(bug)
    assert failed.status == "failed" and failed.error is not None
    assert failed.error.type == "InternalError"
    assert failed.error.message == INTERNAL_ERROR.format(bug)
    assert f"job {bug} failed" in log and "Traceback" in log
    lost = svc.view(gone).error
    assert lost is not None and lost.message == "the job's sites expired before it ran"
    view = svc.view(cancelled)
    assert view.status == "cancelled" and view.started_at is None
    zset, sizes, _ = queued_keys()
    for job_id in (ok, bug, gone, cancelled):
        assert not r.hexists(sizes, job_id) and r.zscore(zset, job_id) is None
    # Done, failed (a bug, a DTTGFError) and cancelled: each left its key's counts.
    assert r.zcard(active) == 0 and r.hlen(queued_sizes) == 0
