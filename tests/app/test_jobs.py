"""End-to-end: REST API in-process, real Redis, real worker processes."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest
import redis
from fastapi.testclient import TestClient

from app.api.main import create_app
from app.service.jobs import DETERMINISTIC_TIMEOUT_FACTOR, PlannerService, rq_job_id
from app.service.schemas import PlanRequest
from app.service.store import RUNNING, heat_key, job_key, sites_key, tri_key, workers_alive
from dttgf_core.subsolvers.softdist import SoftDist
from tests.app.conftest import (
    WorkerPool,
    free_port,
    job_field,
    make_settings,
    redis_server_binary,
    wait_status,
)
from tests.naive import is_permutation

TERMINAL = {"succeeded", "failed", "cancelled"}


def planar_sites(n: int, seed: int, scale: float = 5000.0) -> list[dict]:
    pts = np.random.default_rng(seed).random((n, 2)) * scale
    return [{"id": f"p{i}", "x": float(x), "y": float(y)} for i, (x, y) in enumerate(pts)]


def closed_length(pts: np.ndarray, tour: list[int]) -> float:
    p = pts[tour + tour[:1]]
    return float(np.hypot(*np.diff(p, axis=0).T).sum())


def haversine_closed(lat: np.ndarray, lon: np.ndarray, tour: list[int]) -> float:
    r = 6_371_008.8
    t = tour + tour[:1]
    la, lo = np.radians(lat[t]), np.radians(lon[t])
    dla, dlo = np.diff(la), np.diff(lo)
    a = np.sin(dla / 2) ** 2 + np.cos(la[:-1]) * np.cos(la[1:]) * np.sin(dlo / 2) ** 2
    return float((2 * r * np.arcsin(np.sqrt(a))).sum())


def test_submit_poll_result(client: TestClient, redis_client: redis.Redis,
                            pool: WorkerPool) -> None:
    sites = planar_sites(300, 1)
    resp = client.post("/v1/jobs", json={"sites": sites, "home": "p17", "time_limit_s": 1.5,
                                         "decoder": "ls", "seed": 3})
    assert resp.status_code == 202
    job_id = resp.json()["job_id"]
    assert resp.headers["location"] == f"/v1/jobs/{job_id}"
    statuses: list[str] = []
    fractions: list[float] = []
    deadline = time.monotonic() + 60
    while True:
        view = client.get(f"/v1/jobs/{job_id}").json()
        if not statuses or statuses[-1] != view["status"]:
            statuses.append(view["status"])
        fractions.append(view["progress"].get("fraction", 0.0))
        if view["status"] in TERMINAL:
            break
        assert time.monotonic() < deadline, view
        time.sleep(0.02)
    # Polled every 20 ms, a 1.5 s run is always seen running; it may leave the
    # queue before the first poll.
    assert statuses in (["queued", "running", "succeeded"], ["running", "succeeded"]), statuses
    assert fractions == sorted(fractions) and fractions[-1] == 1.0
    # The worker recorded on the job is the one RQ ran it on, by its heartbeat name.
    assert job_field(redis_client, job_id, "worker") in workers_alive(redis_client)
    res = client.get(f"/v1/jobs/{job_id}/result").json()
    assert res["tour"][0] == "p17" and res["tour_indices"][0] == 17
    assert is_permutation(np.array(res["tour_indices"]), 300)
    pts = np.array([(s["x"], s["y"]) for s in sites])
    assert math.isclose(res["length_m"], closed_length(pts, res["tour_indices"]), rel_tol=1e-9)
    assert res["solver"] == "softdist" and res["decoder"] == "ls" and res["seed"] == 3
    assert set(res["timings"]) >= {"delaunay", "decode"}
    # Without vehicles the plan is the tour: one closed route from home.
    (route,) = res["routes"]
    assert route["sites"] == res["tour"] and route["closed"]
    # The same sum in another order: equal up to rounding.
    assert math.isclose(route["length_m"], res["length_m"], rel_tol=1e-12)
    assert route["coordinates"] == [[sites[i]["x"], sites[i]["y"]] for i in res["tour_indices"]]


def test_result_is_409_until_finished(client: TestClient, pool: WorkerPool) -> None:
    job = client.post("/v1/jobs", json={"sites": planar_sites(2000, 2), "time_limit_s": 3}).json()
    r = client.get(f"/v1/jobs/{job['job_id']}/result")
    assert r.status_code == 409
    assert r.headers["content-type"].startswith("application/problem+json")
    wait_status(client, job["job_id"], TERMINAL)
    assert client.get(f"/v1/jobs/{job['job_id']}/result").status_code == 200


def test_geographic_sites_start_at_home_and_match_haversine(client: TestClient,
                                                            pool: WorkerPool) -> None:
    rng = np.random.default_rng(4)
    lat = 59.3 + rng.random(150) * 0.3
    lon = 18.0 + rng.random(150) * 0.5
    sites = [{"id": i, "lat": float(a), "lon": float(b)}
             for i, (a, b) in enumerate(zip(lat, lon, strict=True))]
    job = client.post("/v1/jobs", json={"sites": sites, "home": 42, "time_limit_s": 1}).json()
    assert wait_status(client, job["job_id"], TERMINAL)["status"] == "succeeded"
    res = client.get(f"/v1/jobs/{job['job_id']}/result").json()
    assert res["tour"][0] == 42
    hav = haversine_closed(lat, lon, res["tour_indices"])
    assert abs(res["length_m"] / hav - 1) < 0.005


def test_cancel_queued_job_never_runs(redis_client: redis.Redis, pool: WorkerPool) -> None:
    parked = {"queue_name": "dttgf-test-parked"}
    with TestClient(create_app(make_settings(**parked))) as c:
        job = c.post("/v1/jobs", json={"sites": planar_sites(50, 5)}).json()
        assert c.get(f"/v1/jobs/{job['job_id']}").json()["status"] == "queued"
        assert c.delete(f"/v1/jobs/{job['job_id']}").json()["status"] == "cancelled"
        # A worker on that queue now drains it: the cancelled job must not run.
        pool.start({"DTTGF_QUEUE_NAME": "dttgf-test-parked"}, burst=True).wait(timeout=300)
        view = c.get(f"/v1/jobs/{job['job_id']}").json()
        assert view["status"] == "cancelled" and view["started_at"] is None
        assert c.get(f"/v1/jobs/{job['job_id']}/result").status_code == 409
        # No result, so nothing to export: its sites went when it was cancelled.
        assert not redis_client.exists(sites_key(job["job_id"]))


def test_cancel_running_job_keeps_best_tour(client: TestClient, pool: WorkerPool) -> None:
    job = client.post("/v1/jobs", json={"sites": planar_sites(3000, 6), "time_limit_s": 60,
                                        "decoder": "ls"}).json()
    deadline = time.monotonic() + 60
    while True:
        view = client.get(f"/v1/jobs/{job['job_id']}").json()
        if view["status"] == "running" and view["progress"].get("stage") == "decode":
            break
        assert time.monotonic() < deadline, view
        time.sleep(0.05)
    t = time.monotonic()
    client.delete(f"/v1/jobs/{job['job_id']}")
    view = wait_status(client, job["job_id"], TERMINAL, timeout=10)
    assert view["status"] == "cancelled"
    assert time.monotonic() - t < 2.5
    res = client.get(f"/v1/jobs/{job['job_id']}/result").json()
    assert res["status"] == "cancelled" and is_permutation(np.array(res["tour_indices"]), 3000)
    # Its best plan is its result, so it keeps its sites: the exports still work.
    csv = client.get(f"/v1/jobs/{job['job_id']}/result?format=csv")
    assert csv.status_code == 200 and len(csv.text.splitlines()) > 3000


def test_repeat_hits_the_caches(client: TestClient, redis_client: redis.Redis,
                                pool: WorkerPool) -> None:
    from dttgf_core.cache import graph_digest, heatmap_digest
    from dttgf_core.instance import make_instance
    from dttgf_core.sampling import SamplingParams
    from dttgf_core.subsolvers import get_subsolver

    sites = planar_sites(800, 7)
    body = {"sites": sites, "time_limit_s": 0.5}
    first = client.post("/v1/jobs", json=body).json()["job_id"]
    assert wait_status(client, first, TERMINAL)["status"] == "succeeded"
    second = client.post("/v1/jobs", json=body).json()["job_id"]
    assert wait_status(client, second, TERMINAL)["status"] == "succeeded"
    a = client.get(f"/v1/jobs/{first}/result").json()
    b = client.get(f"/v1/jobs/{second}/result").json()
    assert a["cache"] == {"triangulation": False, "heatmap": False}
    assert b["cache"] == {"triangulation": True, "heatmap": True}
    assert "delaunay" not in b["timings"] and "subsolve" not in b["timings"]
    # Under the names ARCHITECTURE.md gives, with the core's digests.
    unit = make_instance([(s["x"], s["y"]) for s in sites]).unit
    sub = get_subsolver("softdist")
    assert isinstance(sub, SoftDist)
    assert redis_client.exists(tri_key(graph_digest(unit)))
    assert redis_client.exists(heat_key(heatmap_digest(unit, "softdist", sub.params, sub.version,
                                                       SamplingParams())))
    # Another solver's heatmap is not that one: the graph is shared, the heatmap is not.
    third = client.post("/v1/jobs", json={**body, "solver": "insertion"}).json()["job_id"]
    assert wait_status(client, third, TERMINAL)["status"] == "succeeded"
    c = client.get(f"/v1/jobs/{third}/result").json()
    assert c["cache"] == {"triangulation": True, "heatmap": False}


def test_killed_worker_job_still_finishes(client: TestClient, redis_client: redis.Redis,
                                          pool: WorkerPool) -> None:
    job = client.post("/v1/jobs", json={"sites": planar_sites(2000, 8), "time_limit_s": 6}).json()
    job_id = job["job_id"]
    wait_status(client, job_id, {"running"} | TERMINAL)
    worker = job_field(redis_client, job_id, "worker")
    pid = int(worker.split("-")[-2])
    os.kill(pid, signal.SIGKILL)
    view = wait_status(client, job_id, TERMINAL, timeout=60)
    # Retried once on the surviving worker.
    assert view["status"] == "succeeded", view
    assert view["attempts"] == 2
    assert job_field(redis_client, job_id, "worker") != worker


def test_lost_sync_job_is_retried_on_the_sync_queue(redis_client: redis.Redis) -> None:
    from rq import Queue
    from rq.job import Job

    from workers.runtime import Reaper

    # Queues no worker listens to, so the retry stays where it was put.
    settings = make_settings(queue_name="dttgf-test-lost-async",
                             sync_queue_name="dttgf-test-lost-sync")
    sync_q = Queue(settings.sync_queue_name, connection=redis_client)
    async_q = Queue(settings.queue_name, connection=redis_client)
    svc = PlannerService(redis_client, settings)
    try:
        req = PlanRequest(sites=[{"x": float(i), "y": float(i % 3)} for i in range(10)],
                          time_limit_s=1.0)
        job_id = svc.submit(req, sync=True).job_id
        # What a worker that died during the first attempt leaves: running, no lease.
        svc.store.start(job_id, "lost-host-1-abcdef", 1, owner=None)
        Reaper(redis_client, settings).tick()
        # The session's workers run reapers too: whichever claimed it, it is queued again.
        deadline = time.monotonic() + 10
        while svc.store.get(job_id)["status"] != "queued":
            assert time.monotonic() < deadline, svc.store.get(job_id)
            time.sleep(0.05)
        retry_id = rq_job_id(job_id, 1)
        h = svc.store.get(job_id)
        assert h["rq_job"] == retry_id and h["lost_worker"] == "lost-host-1-abcdef"
        assert sync_q.job_ids[0] == retry_id and retry_id not in async_q.job_ids
        job = Job.fetch(retry_id, connection=redis_client)
        assert job.ttl == settings.pending_ttl_s
        assert job.timeout == math.ceil(1.0 + settings.job_timeout_margin_s)
        assert job.args == (job_id,)
    finally:
        sync_q.empty()
        async_q.empty()


def test_deterministic_jobs_repeat_their_tour(client: TestClient, pool: WorkerPool,
                                              redis_client: redis.Redis) -> None:
    from rq.job import Job

    body = {"sites": planar_sites(500, 21), "time_limit_s": 0.5, "deterministic": True,
            "seed": 4}
    ids = [client.post("/v1/jobs", json=body).json()["job_id"] for _ in range(2)]
    # Its time limit is a work budget: RQ allows a slower machine more time for it.
    job = Job.fetch(ids[0], connection=redis_client)
    assert job.timeout == math.ceil(0.5 * DETERMINISTIC_TIMEOUT_FACTOR
                                    + make_settings().job_timeout_margin_s)
    results = []
    for job_id in ids:
        assert wait_status(client, job_id, TERMINAL)["status"] == "succeeded"
        results.append(client.get(f"/v1/jobs/{job_id}/result").json())
    assert results[0]["tour"] == results[1]["tour"]
    assert results[0]["deterministic"] and results[1]["deterministic"]
    plain = client.post("/v1/jobs", json={**body, "deterministic": False}).json()["job_id"]
    assert wait_status(client, plain, TERMINAL)["status"] == "succeeded"
    assert not client.get(f"/v1/jobs/{plain}/result").json()["deterministic"]


def test_a_job_whose_state_redis_lost_stays_lost(client: TestClient, pool: WorkerPool,
                                                 redis_client: redis.Redis) -> None:
    job_id = client.post("/v1/jobs", json={"sites": planar_sites(2000, 23),
                                           "time_limit_s": 20}).json()["job_id"]
    wait_status(client, job_id, {"running"})
    # What a FLUSHALL or an empty restart does to this job while its worker runs it.
    redis_client.delete(job_key(job_id), sites_key(job_id))
    gone = client.get(f"/v1/jobs/{job_id}")
    assert gone.status_code == 404 and gone.headers["content-type"].startswith(
        "application/problem+json")
    # The worker notices at its next progress write and stops, long before its 20 s,
    # without bringing the job back as a shell of progress fields.
    deadline = time.monotonic() + 10
    while redis_client.sismember(RUNNING, job_id):
        assert time.monotonic() < deadline, "the worker kept running a lost job"
        time.sleep(0.05)
    assert not redis_client.exists(job_key(job_id))
    assert client.get(f"/v1/jobs/{job_id}").status_code == 404
    # A shell left by an older writer is reported as lost, with the reason, not a 500.
    redis_client.hset(job_key(job_id), mapping={"progress": "{}"})
    try:
        lost = client.get(f"/v1/jobs/{job_id}")
        assert lost.status_code == 404 and "was lost" in lost.json()["detail"]
    finally:
        redis_client.delete(job_key(job_id))


def test_redis_down_gives_503_then_recovers(tmp_path: Path) -> None:
    port = free_port()
    cmd = [redis_server_binary(), "--port", str(port), "--bind", "127.0.0.1", "--save", "",
           "--appendonly", "no", "--dir", str(tmp_path)]

    def start() -> subprocess.Popen:
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
        r = redis.Redis(port=port)
        for _ in range(100):
            try:
                r.ping()
                return p
            except redis.ConnectionError:
                time.sleep(0.05)
        raise RuntimeError("private redis did not start")

    server = start()
    settings = make_settings(redis_url=f"redis://127.0.0.1:{port}/0", redis_socket_timeout_s=1)
    body = {"sites": planar_sites(20, 9)}
    try:
        with TestClient(create_app(settings)) as c:
            ok = c.post("/v1/jobs", json=body)
            assert ok.status_code == 202
            job_id = ok.json()["job_id"]
            server.terminate()
            server.wait()
            for resp in (c.post("/v1/jobs", json=body), c.get(f"/v1/jobs/{job_id}"),
                         c.get("/readyz"), c.delete(f"/v1/jobs/{job_id}")):
                assert resp.status_code == 503, resp.text
                assert resp.headers["content-type"].startswith("application/problem+json")
            assert c.get("/healthz").status_code == 200
            server = start()
            again = c.post("/v1/jobs", json=body)
            assert again.status_code == 202
    finally:
        server.terminate()
        server.wait()


def test_sync_solve(client: TestClient, pool: WorkerPool) -> None:
    sites = planar_sites(200, 10)
    r = client.post("/v1/solve", json={"sites": sites, "time_limit_s": 0.5})
    assert r.status_code == 200
    assert is_permutation(np.array(r.json()["tour_indices"]), 200)


def test_readyz_and_solvers(client: TestClient, pool: WorkerPool) -> None:
    ready = client.get("/readyz")
    # A count: worker names carry hostnames and PIDs, which /readyz shows nobody.
    assert ready.status_code == 200 and ready.json()["workers"] >= 2
    assert all(name not in ready.text for name in workers_alive(pool.r))
    cat = client.get("/v1/solvers").json()
    from dttgf_core.decoders import DECODERS
    from dttgf_core.subsolvers import SUBSOLVERS

    assert [s["name"] for s in cat["solvers"]] == SUBSOLVERS.names()
    assert [d["name"] for d in cat["decoders"]] == DECODERS.names()
    # Every decoder says what ends it, as the registry has it.
    assert [d["stops"] for d in cat["decoders"]] == [DECODERS.stops(n) for n in DECODERS.names()]
    assert all(d["stops"] for d in cat["decoders"])
    pomo = next(s for s in cat["solvers"] if s["name"] == "pomo")
    assert pomo["kind"] == "one-stage" and pomo["params"]["augment"] == 8
    assert not {"checkpoint", "device", "threads"} & set(pomo["params"])


@pytest.mark.parametrize("solver", ["pomo", "gcn"])
def test_learned_solvers_plan_in_the_workers(client: TestClient, pool: WorkerPool,
                                             solver: str) -> None:
    body = {"sites": planar_sites(300, 11), "solver": solver, "decoder": "sample2opt",
            "time_limit_s": 2}
    job = client.post("/v1/jobs", json=body).json()["job_id"]
    assert wait_status(client, job, TERMINAL)["status"] == "succeeded"
    res = client.get(f"/v1/jobs/{job}/result").json()
    assert is_permutation(np.array(res["tour_indices"]), 300)
    assert "subsolve" in res["timings"]


def test_host_checkpoint_setting_reaches_the_solver(tmp_path: Path) -> None:
    from app.core.config import Settings
    from workers.jobs import host_solver_params

    s = Settings(pomo_checkpoint=str(tmp_path / "p.pt"))
    assert host_solver_params(s, "pomo", {"augment": 2}) == {
        "augment": 2, "checkpoint": str(tmp_path / "p.pt")}
    assert host_solver_params(s, "gcn", {}) == {}
    assert host_solver_params(Settings(), "pomo", {"augment": 2}) == {"augment": 2}


def test_a_failed_submit_leaves_nothing_behind(redis_client: redis.Redis,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """The job, its sites, its index entry and its queue entry are one transaction: when
    Redis fails during the submit, the client gets a 503 and no half-written job stays
    queued forever (the soak found one when Redis stopped between two round trips)."""
    from rq import Queue

    import app.service.jobs as jobs_mod
    from app.service.store import JOBS

    queue = "dttgf-test-atomic-submit"
    real = jobs_mod.enqueue

    def failing(*args: object, **kw: object) -> None:
        real(*args, **kw)  # type: ignore[arg-type]
        raise redis.ConnectionError("Redis went away mid-submit")

    before = set(redis_client.keys("dttgf:job:*"))
    index_before = set(redis_client.zrange(JOBS, 0, -1))
    monkeypatch.setattr(jobs_mod, "enqueue", failing)
    with TestClient(create_app(make_settings(queue_name=queue))) as c:
        r = c.post("/v1/jobs", json={"sites": [{"x": 0, "y": 0}, {"x": 1, "y": 2},
                                                {"x": 3, "y": 1}]})
    assert r.status_code == 503, r.text
    assert set(redis_client.keys("dttgf:job:*")) == before
    assert Queue(queue, connection=redis_client).count == 0
    assert set(redis_client.zrange(JOBS, 0, -1)) == index_before
    # The control: the same submit with the real enqueue is queued, job and queue entry.
    monkeypatch.setattr(jobs_mod, "enqueue", real)
    with TestClient(create_app(make_settings(queue_name=queue))) as c:
        ok = c.post("/v1/jobs", json={"sites": [{"x": 0, "y": 0}, {"x": 1, "y": 2},
                                                 {"x": 3, "y": 1}]})
    assert ok.status_code == 202, ok.text
    assert Queue(queue, connection=redis_client).count == 1
    assert redis_client.exists(job_key(ok.json()["job_id"]))
    Queue(queue, connection=redis_client).empty()
