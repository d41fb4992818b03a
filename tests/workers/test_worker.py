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
