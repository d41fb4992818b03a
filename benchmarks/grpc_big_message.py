"""Peak memory of a real `python -m app.grpc` server sent one oversized PlanRequest.

    python -m benchmarks.grpc_big_message [--mb 52] [--redis redis://127.0.0.1:6379/12]
        [--max-message-bytes N]

Starts the server (its environment as given, plus ``DTTGF_GRPC_MAX_MESSAGE_BYTES`` when
``--max-message-bytes`` is set), sends one SubmitJob of planar sites ~``--mb`` MB long,
and prints the server's resident set before and its peak (VmHWM) after, the status code
and the seconds the call took. No worker: the job, if accepted, stays queued
(on ``dttgf-bench-parked``; its keys expire with ``pending_ttl_s``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import grpc

from app.grpc.gen.dttgf.v1 import route_planner_pb2 as pb
from app.grpc.gen.dttgf.v1 import route_planner_pb2_grpc as pb_grpc
from benchmarks.service_bench import free_port


def _status_mb(pid: int, field: str) -> float:
    with open(f"/proc/{pid}/status") as fh:
        for line in fh:
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    raise KeyError(field)


def big_request(mb: float) -> pb.PlanRequest:
    # One planar site with an id is ~30 bytes on the wire.
    n = int(mb * 1e6 / 30)
    msg = pb.PlanRequest(sites=[pb.Site(id=f"s{i}", x=float(i % 1000), y=float(i // 1000))
                                for i in range(n)])
    return msg


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--mb", type=float, default=52.0)
    ap.add_argument("--redis", default="redis://127.0.0.1:6379/12")
    ap.add_argument("--max-message-bytes", type=int, default=None)
    args = ap.parse_args()
    port = free_port()
    env = {**os.environ, "DTTGF_REDIS_URL": args.redis, "DTTGF_GRPC_PORT": str(port),
           "DTTGF_QUEUE_NAME": "dttgf-bench-parked"}
    if args.max_message_bytes is not None:
        env["DTTGF_GRPC_MAX_MESSAGE_BYTES"] = str(args.max_message_bytes)
    p = subprocess.Popen([sys.executable, "-m", "app.grpc"], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        ch = grpc.insecure_channel(f"127.0.0.1:{port}", options=[
            ("grpc.max_send_message_length", -1), ("grpc.max_receive_message_length", -1)])
        grpc.channel_ready_future(ch).result(timeout=30)
        stub = pb_grpc.RoutePlannerStub(ch)
        stub.ListSolvers(pb.ListSolversRequest(), timeout=30)  # imports done, steady state
        msg = big_request(args.mb)
        size = msg.ByteSize()
        before = _status_mb(p.pid, "VmRSS")
        t = time.perf_counter()
        try:
            stub.SubmitJob(msg, timeout=300)
            code = "OK"
            detail = ""
        except grpc.RpcError as exc:
            code = exc.code().name
            detail = (exc.details() or "")[:160]
        took = time.perf_counter() - t
        peak = _status_mb(p.pid, "VmHWM")
        print(f"message {size / 1e6:.1f} MB ({len(msg.sites)} sites): {code} in {took:.2f} s "
              f"({detail}); server RSS before {before:.0f} MB, peak {peak:.0f} MB")
        ch.close()
    finally:
        p.terminate()
        p.wait(timeout=10)


if __name__ == "__main__":
    main()
