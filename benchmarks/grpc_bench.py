"""gRPC benchmarks on loopback: a real `python -m app.grpc` server, real Redis, one worker.

    python benchmarks/grpc_bench.py [--redis redis://127.0.0.1:6379/12]

1. Unary `Plan` latency for n = 200 (`greedy`, and `ls` with 0.5 s).
2. `WatchJob`: updates per second and the delay from a job's end to the stream's end.
3. `SubmitJob` throughput with 50 concurrent client threads (streams on one channel),
   to a queue no worker serves.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor

import grpc
import numpy as np
import redis

from app.grpc.gen.dttgf.v1 import route_planner_pb2 as pb
from app.grpc.gen.dttgf.v1 import route_planner_pb2_grpc as pb_grpc
from app.service.store import job_key
from benchmarks.service_bench import free_port, start_worker, stop_all


def request(n: int, seed: int, **kw: object) -> pb.PlanRequest:
    pts = np.random.default_rng(seed).random((n, 2)) * 1000
    msg = pb.PlanRequest(sites=[pb.Site(x=float(x), y=float(y)) for x, y in pts])
    for name, value in kw.items():  # scalar fields; protobuf type-checks each assignment
        setattr(msg, name, value)
    return msg


def start_grpc(env: dict, port: int) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-m", "app.grpc"],
                         env={**env, "DTTGF_GRPC_PORT": str(port)},
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ch = grpc.insecure_channel(f"127.0.0.1:{port}")
    grpc.channel_ready_future(ch).result(timeout=30)
    ch.close()
    return p


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--redis", default="redis://127.0.0.1:6379/12")
    args = ap.parse_args()
    r = redis.Redis.from_url(args.redis)
    r.flushdb()
    env = {**os.environ, "DTTGF_REDIS_URL": args.redis}
    procs = []
    try:
        port = free_port()
        procs.append(start_grpc(env, port))
        procs.append(start_worker(env, r))
        ch = grpc.insecure_channel(f"127.0.0.1:{port}")
        stub = pb_grpc.RoutePlannerStub(ch)
        for decoder, tl in (("greedy", 1.0), ("ls", 0.5)):
            ts = []
            for i in range(12):
                t = time.perf_counter()
                stub.Plan(request(200, i, decoder=decoder, time_limit_s=tl), timeout=60)
                ts.append(time.perf_counter() - t)
            ts = ts[2:]
            print(f"Plan n=200 decoder={decoder} time_limit_s={tl}: median "
                  f"{1e3 * np.median(ts):.0f} ms, max {1e3 * max(ts):.0f} ms")
        # WatchJob on a 5 s job.
        job = stub.SubmitJob(request(3000, 99, decoder="ls", time_limit_s=5))
        times = []
        t0 = time.perf_counter()
        for _ in stub.WatchJob(pb.JobRef(job_id=job.job_id), timeout=60):
            times.append(time.perf_counter())
        end = stub.GetJob(pb.JobRef(job_id=job.job_id))
        finished = float(r.hget(job_key(job.job_id), "finished_at") or "nan")
        lag = time.time() - (time.perf_counter() - times[-1]) - finished
        print(f"WatchJob 5 s job: {len(times)} updates in {times[-1] - t0:.2f} s "
              f"({len(times) / (times[-1] - t0):.1f}/s); final update {1e3 * lag:.0f} ms after "
              f"the worker finished; status {pb.JobStatus.Name(end.status)}")
        # SubmitJob throughput, 50 concurrent callers, parked queue.
        port2 = free_port()
        procs.append(start_grpc({**env, "DTTGF_QUEUE_NAME": "bench-grpc-parked"}, port2))
        ch2 = grpc.insecure_channel(f"127.0.0.1:{port2}")
        stub2 = pb_grpc.RoutePlannerStub(ch2)
        msg = request(200, 5, time_limit_s=1)
        stub2.SubmitJob(msg)
        per = 20
        lat: list[float] = []

        def client(_: int) -> None:
            for _ in range(per):
                t = time.perf_counter()
                stub2.SubmitJob(msg, timeout=30)
                lat.append(time.perf_counter() - t)

        t = time.perf_counter()
        with ThreadPoolExecutor(50) as ex:
            list(ex.map(client, range(50)))
        wall = time.perf_counter() - t
        a = np.array(lat)
        print(f"SubmitJob n=200, 50 concurrent x {per}: {len(a) / wall:.0f} req/s, "
              f"p50 {1e3 * np.percentile(a, 50):.1f} ms, p99 {1e3 * np.percentile(a, 99):.1f} ms")
    finally:
        stop_all(procs)
        r.flushdb()


if __name__ == "__main__":
    main()
