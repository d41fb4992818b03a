"""``python -m workers`` rides out a Redis restart in the same process (no crash loop)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import redis
from fastapi.testclient import TestClient

from app.api.main import create_app
from app.service.store import workers_alive
from tests.app.conftest import ENV, free_port, make_settings, redis_server_binary, wait_status


def _redis(port: int, data: Path) -> subprocess.Popen:
    p = subprocess.Popen([redis_server_binary(), "--port", str(port), "--bind", "127.0.0.1",
                          "--save", "", "--appendonly", "yes", "--dir", str(data)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    r = redis.Redis(port=port)
    for _ in range(200):
        try:
            r.ping()
            return p
        except redis.RedisError:
            time.sleep(0.05)
    raise RuntimeError("redis-server did not start")


def test_the_worker_waits_for_redis_and_takes_jobs_again(tmp_path: Path) -> None:
    """Started while Redis is down, the worker waits for it (same process) instead of
    exiting; it then survives a Redis restart and runs a job submitted afterwards."""
    port = free_port()
    url = f"redis://127.0.0.1:{port}/0"
    r = redis.Redis.from_url(url)
    env = {**ENV, "DTTGF_REDIS_URL": url}
    log = tmp_path / "worker.log"
    with open(log, "w") as f:
        worker = subprocess.Popen([sys.executable, "-m", "workers"],
                                  env={**os.environ, **env}, stdout=f, stderr=f, text=True)
    server = None
    try:
        deadline = time.monotonic() + 600  # a cold numba cache compiles first
        while "Redis unreachable" not in log.read_text():
            assert worker.poll() is None, log.read_text()[-3000:]
            assert time.monotonic() < deadline
            time.sleep(0.2)
        time.sleep(3)
        assert worker.poll() is None, log.read_text()[-3000:]
        server = _redis(port, tmp_path)
        while not workers_alive(r):
            assert worker.poll() is None, log.read_text()[-3000:]
            assert time.monotonic() < deadline
            time.sleep(0.2)
        assert server is not None
        server.terminate()  # SIGTERM: Redis shuts down (the AOF is kept)
        server.wait(timeout=30)
        time.sleep(6)  # longer than the first backoffs: the worker must not exit meanwhile
        assert worker.poll() is None, "the worker exited while Redis was down"
        server = _redis(port, tmp_path)
        with TestClient(create_app(make_settings(redis_url=url))) as c:
            sites = [{"x": float(i % 13), "y": float(i // 13)} for i in range(50)]
            job = c.post("/v1/jobs", json={"sites": sites, "time_limit_s": 0.3}).json()
            view = wait_status(c, job["job_id"], {"succeeded", "failed"}, timeout=120)
            assert view["status"] == "succeeded", view
        assert worker.poll() is None
    finally:
        worker.terminate()
        try:
            worker.wait(timeout=30)
        except subprocess.TimeoutExpired:
            worker.kill()
        if server is not None:
            server.terminate()
            server.wait(timeout=30)
    assert worker.returncode == 0, log.read_text()[-3000:]


def test_a_redis_outage_longer_than_the_lease_costs_the_running_job_nothing(
        tmp_path: Path) -> None:
    """Redis stops (SHUTDOWN, the AOF kept) while a job runs and stays away for more than
    two leases (2 s each here), so the job's lease has expired when it comes back. The
    worker plans on, writes its result once Redis is back, and no reaper (its own or
    another worker's) takes the job for lost: one attempt, succeeded."""
    port = free_port()
    url = f"redis://127.0.0.1:{port}/0"
    r = redis.Redis.from_url(url)
    env = {**os.environ, **ENV, "DTTGF_REDIS_URL": url}
    server = _redis(port, tmp_path)
    logs = [tmp_path / f"worker{k}.log" for k in range(2)]
    workers = []
    for log in logs:
        with open(log, "w") as f:
            workers.append(subprocess.Popen([sys.executable, "-m", "workers"], env=env,
                                            stdout=f, stderr=f, text=True))
    try:
        deadline = time.monotonic() + 600  # a cold numba cache compiles first
        while len(workers_alive(r)) < 2:
            assert all(w.poll() is None for w in workers)
            assert time.monotonic() < deadline
            time.sleep(0.2)
        with TestClient(create_app(make_settings(redis_url=url))) as c:
            sites = [{"x": float(i % 47), "y": float(i // 47)} for i in range(2000)]
            job_id = c.post("/v1/jobs", json={"sites": sites, "time_limit_s": 10}).json()["job_id"]
            wait_status(c, job_id, {"running"}, timeout=60)
            time.sleep(1)
            server.terminate()  # SIGTERM: a clean SHUTDOWN, the AOF flushed
            server.wait(timeout=30)
            time.sleep(5)
            server = _redis(port, tmp_path)
            view = wait_status(c, job_id, {"succeeded", "failed", "cancelled"}, timeout=120)
        text = "".join(log.read_text() for log in logs)
        assert view["status"] == "succeeded", (view, text[-3000:])
        assert view["attempts"] == 1, (view, text[-3000:])
        assert "lost its worker" not in text
        assert all(w.poll() is None for w in workers)
    finally:
        for w in workers:
            w.terminate()
        for w in workers:
            try:
                w.wait(timeout=30)
            except subprocess.TimeoutExpired:
                w.kill()
        server.terminate()
        server.wait(timeout=30)
