import os

import pytest

from app.core.config import Settings
from workers.runtime import configure_threads, current_connection, current_worker_name

VARS = ("NUMBA_THREADING_LAYER", "NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
        "OPENBLAS_NUM_THREADS", "OMP_WAIT_POLICY")


@pytest.fixture
def clean_env(monkeypatch):
    for v in VARS:
        monkeypatch.delenv(v, raising=False)
    return monkeypatch


def test_workers_split_the_cores_and_never_spin(clean_env):
    env = configure_threads(Settings(workers_per_host=2, torch_threads=1))
    cores = os.cpu_count() or 1
    assert env["NUMBA_NUM_THREADS"] == str(max(1, cores // 2))
    assert env["OMP_NUM_THREADS"] == "1"
    assert env["OMP_WAIT_POLICY"] == "PASSIVE"
    assert env["NUMBA_THREADING_LAYER"] == "workqueue"
    assert all(os.environ[k] == v for k, v in env.items())


def test_an_operators_environment_wins(clean_env):
    clean_env.setenv("OMP_NUM_THREADS", "3")
    env = configure_threads(Settings(torch_threads=1, numba_threads=2))
    assert env["OMP_NUM_THREADS"] == "3" and env["NUMBA_NUM_THREADS"] == "2"


def test_the_job_context_comes_from_rq_only_inside_a_job():
    # Inside a job these are RQ's current job's (the service tests run real ones);
    # outside one there is nothing to fall back on.
    for fn in (current_connection, current_worker_name):
        with pytest.raises(RuntimeError, match="RQ"):
            fn()


def test_a_job_a_dead_worker_took_off_its_queue_is_queued_again():
    """RQ takes a job's entry off the queue (BLPOP over the worker's queues) before the
    job starts; a worker killed in between left the job queued on no queue, for ever (the
    soak smoke test's hang). A reaper queues it again, the same attempt; a job that is
    still on its queue is left alone. Real Redis; queues no worker serves."""
    import time

    import redis
    from rq import Queue

    from app.service.jobs import PlannerService, rq_job_id
    from app.service.schemas import PlanRequest
    from app.service.store import WAITING, as_text, queued_keys
    from tests.app.conftest import REDIS_URL, make_settings
    from workers.runtime import Reaper

    r = redis.Redis.from_url(REDIS_URL)
    s = make_settings(queue_name="dttgf-test-redeliver", sync_queue_name="dttgf-test-redeliver-s")
    q = Queue(s.queue_name, connection=r)
    svc = PlannerService(r, s)
    req = PlanRequest(sites=[{"x": float(i), "y": float(i % 3)} for i in range(10)],
                      time_limit_s=1.0)
    taken, waiting = svc.submit(req).job_id, svc.submit(req).job_id
    try:
        # What the dead worker's dequeue did; the waiting job stays on the queue.
        popped = r.lpop(q.key)
        assert isinstance(popped, bytes) and popped.decode() == rq_job_id(taken, 0)
        reaper = Reaper(r, s)
        deadline = time.monotonic() + 30
        while svc.store.get(taken).get("redeliveries") is None:
            assert time.monotonic() < deadline, svc.store.get(taken)
            reaper.tick()
            time.sleep(0.2)
        again = rq_job_id(taken, 0, 1)
        h = svc.store.get(taken)
        assert (h["status"], h["attempts"], h["rq_job"]) == ("queued", "0", again)
        # At the front (it waited already), the other job's entry untouched, each counted
        # once by the admission control and the reapers.
        assert q.job_ids == [again, rq_job_id(waiting, 0)]
        assert svc.store.get(waiting)["rq_job"] == rq_job_id(waiting, 0)
        sizes = {as_text(k) for k in r.hkeys(queued_keys()[1])}
        assert {taken, waiting} <= sizes
        assert r.zscore(WAITING, taken) is not None
        for _ in range(3):  # on its queue again: left alone from now on
            reaper.tick()
        assert q.job_ids == [again, rq_job_id(waiting, 0)]
    finally:
        q.empty()
        for job_id in (taken, waiting):
            svc.cancel(job_id)
