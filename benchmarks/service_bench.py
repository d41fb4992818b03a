"""Service benchmarks on loopback: real uvicorn API process, real Redis, real workers.

    python benchmarks/service_bench.py [--redis redis://127.0.0.1:6379/11]

1. Submit latency (POST /v1/jobs, n = 200) at 50 concurrent clients, to a queue no
   worker serves, so only the API + Redis path is timed.
2. End-to-end latency of an n = 200 job on a warm worker (submit -> result), for
   `greedy` (no search budget) and `ls` with time_limit_s = 0.5.
3. Cache-hit speed-up on an n = 10,000 repeat (same sites twice).
4. Throughput of n = 200 jobs (`greedy`) with 1 and 2 workers.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import socket
import subprocess
import sys
import time

import httpx
import numpy as np
import redis

from app.service.store import workers_alive


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def sites(n: int, seed: int) -> list[dict]:
    pts = np.random.default_rng(seed).random((n, 2)) * 10_000
    return [{"x": float(x), "y": float(y)} for x, y in pts]


def wait_done(c: httpx.Client, job_id: str) -> dict:
    while True:
        v = c.get(f"/v1/jobs/{job_id}").json()
        if v["status"] in ("succeeded", "failed", "cancelled"):
            return v
        time.sleep(0.005)


def stop_all(procs: list[subprocess.Popen]) -> None:
    """Terminate, then kill what is still up after 3 s (idle RQ workers block in a pop)."""
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(timeout=3)
        except subprocess.TimeoutExpired:
            p.kill()


def start_api(env: dict, port: int) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-m", "uvicorn", "app.main:app", "--port", str(port),
                          "--log-level", "warning"], env=env)
    for _ in range(200):
        try:
            if httpx.get(f"http://127.0.0.1:{port}/healthz").status_code == 200:
                return p
        except httpx.HTTPError:
            time.sleep(0.05)
    raise RuntimeError("API did not start")


def start_worker(env: dict, r: redis.Redis) -> subprocess.Popen:
    before = len(workers_alive(r))
    p = subprocess.Popen([sys.executable, "-m", "workers"], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    while len(workers_alive(r)) <= before:
        time.sleep(0.1)
    return p


async def submit_load(base: str, clients: int, per_client: int, body: dict) -> list[float]:
    lat: list[float] = []

    async def one(c: httpx.AsyncClient) -> None:
        for _ in range(per_client):
            t = time.perf_counter()
            r = await c.post("/v1/jobs", json=body)
            lat.append(time.perf_counter() - t)
            assert r.status_code == 202, r.text

    async with httpx.AsyncClient(base_url=base, timeout=30,
                                 limits=httpx.Limits(max_connections=clients)) as c:
        await asyncio.gather(*(one(c) for _ in range(clients)))
    return lat


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--redis", default="redis://127.0.0.1:6379/11")
    args = ap.parse_args()
    r = redis.Redis.from_url(args.redis)
    r.flushdb()
    env = {**os.environ, "DTTGF_REDIS_URL": args.redis, "DTTGF_WORKERS_PER_HOST": "2"}
    procs: list[subprocess.Popen] = []
    try:
        # 1. Submit latency, parked queue.
        port = free_port()
        api = start_api({**env, "DTTGF_QUEUE_NAME": "bench-parked"}, port)
        procs.append(api)
        body = {"sites": sites(200, 0), "time_limit_s": 1}
        asyncio.run(submit_load(f"http://127.0.0.1:{port}", 5, 4, body))  # warm-up
        t = time.perf_counter()
        lat = np.array(asyncio.run(submit_load(f"http://127.0.0.1:{port}", 50, 20, body)))
        wall = time.perf_counter() - t
        print(f"submit n=200, 50 clients x 20: p50={1e3 * np.percentile(lat, 50):.1f} ms "
              f"p99={1e3 * np.percentile(lat, 99):.1f} ms  {len(lat) / wall:.0f} req/s")
        api.terminate()
        api.wait()
        procs.remove(api)
        r.flushdb()

        port = free_port()
        procs.append(start_api(env, port))
        base = f"http://127.0.0.1:{port}"
        procs.append(start_worker(env, r))
        with httpx.Client(base_url=base, timeout=60) as c:
            # 2. End-to-end latency on a warm worker.
            for decoder, tl in (("greedy", 1.0), ("ls", 0.5)):
                ts = []
                for i in range(12):
                    t = time.perf_counter()
                    job = c.post("/v1/jobs", json={"sites": sites(200, 100 + i), "decoder": decoder,
                                                   "time_limit_s": tl}).json()
                    wait_done(c, job["job_id"])
                    c.get(f"/v1/jobs/{job['job_id']}/result").raise_for_status()
                    ts.append(time.perf_counter() - t)
                ts = ts[2:]
                print(f"end-to-end n=200 decoder={decoder} time_limit_s={tl}: "
                      f"median={1e3 * np.median(ts):.0f} ms  max={1e3 * max(ts):.0f} ms")
            # 3. Cache-hit speed-up at n = 10,000.
            big = {"sites": sites(10_000, 7), "decoder": "greedy", "time_limit_s": 30}
            rows = []
            for _ in range(2):
                t = time.perf_counter()
                job = c.post("/v1/jobs", json=big).json()
                wait_done(c, job["job_id"])
                res = c.get(f"/v1/jobs/{job['job_id']}/result").json()
                rows.append((time.perf_counter() - t, res))
            (t0, a), (t1, b) = rows
            pre_a = sum(v for k, v in a["timings"].items() if k != "decode")
            pre_b = sum(v for k, v in b["timings"].items() if k != "decode")
            print(f"cache n=10000 greedy: cold {t0:.2f} s (stages before decode {pre_a:.3f} s, "
                  f"cache {a['cache']}) -> warm {t1:.2f} s (before decode {pre_b:.3f} s, "
                  f"cache {b['cache']}); end-to-end speed-up x{t0 / t1:.2f}, "
                  f"pre-decode x{pre_a / max(pre_b, 1e-9):.1f}")
            # 4. Throughput with 1 and 2 workers.
            for workers in (1, 2):
                if workers == 2:
                    procs.append(start_worker(env, r))
                jobs = 40
                t = time.perf_counter()
                ids = [c.post("/v1/jobs", json={"sites": sites(200, 1000 + i),
                                                "decoder": "ls", "time_limit_s": 0.25}
                              ).json()["job_id"] for i in range(jobs)]
                for j in ids:
                    wait_done(c, j)
                wall = time.perf_counter() - t
                print(f"throughput n=200 ls 0.25 s, {workers} worker(s): {jobs / wall:.2f} jobs/s "
                      f"({jobs} jobs in {wall:.1f} s)")
    finally:
        stop_all(procs)
        r.flushdb()


if __name__ == "__main__":
    main()
