"""Submit throughput (issue 19): ``POST /v1/jobs`` of 50-site jobs against a real
``dttgf serve`` (one worker, kept busy by a long job), at 1, 10 and 50 concurrent
connections.

    python -m benchmarks.submit_bench [--redis redis://127.0.0.1:6379/12] [--clients 1,10,50]
        [--seconds 10] [--api-workers N] [--code DIR] [--floor] [--out result.json]

The load comes from ``wrk`` (Debian package ``wrk``: ``apt-get install wrk``), one thread
and ``C`` keep-alive connections, so the load generator costs a few percent of a core
instead of the Python client's share of the two cores the API shares with it. ``--code``
runs the service from another checkout (e.g. ``git archive <commit> | tar -x -C DIR``),
to measure before and after in one session; ``--api-workers`` is passed to ``dttgf serve``
only when given (older commits do not have it).

The queue caps are raised (``DTTGF_MAX_QUEUED_JOBS``, ``DTTGF_MAX_QUEUED_WORK``) so that
every submit is admitted: the figure is the accepted-job path, not the 503 one. The
database is flushed before and after; the machine's load average is printed beside each
run (the load generator and any other user of the machine share its cores).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import redis

from benchmarks.serve_harness import ROOT, free_port, proc_children
from benchmarks.soak import git_commit, machine


def sites(n: int, seed: int) -> list[dict[str, float]]:
    pts = np.random.default_rng(seed).random((n, 2)) * 10_000
    return [{"x": round(float(x), 3), "y": round(float(y), 3)} for x, y in pts]


def wait_for(url: str, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            if httpx.get(url, timeout=2).status_code == 200:
                return
        except httpx.HTTPError:
            pass
        time.sleep(0.5)
    raise RuntimeError(f"{url} did not answer 200 in {timeout:.0f} s")


_UNITS = {"us": 1e-3, "ms": 1.0, "s": 1e3, "m": 60e3}


def _ms(text: str) -> float:
    m = re.fullmatch(r"([\d.]+)(us|ms|s|m)", text)
    if not m:
        raise ValueError(f"unreadable wrk latency {text!r}")
    return float(m.group(1)) * _UNITS[m.group(2)]


def parse_wrk(out: str) -> dict[str, Any]:
    """Requests/s, latency percentiles (ms) and the non-2xx count from ``wrk --latency``."""
    rps = float(re.search(r"Requests/sec:\s+([\d.]+)", out).group(1))  # type: ignore[union-attr]
    total = int(re.search(r"(\d+) requests in", out).group(1))  # type: ignore[union-attr]
    pct = {p: _ms(v) for p, v in re.findall(r"^\s+(50|75|90|99)%\s+(\S+)", out, re.M)}
    bad = re.search(r"Non-2xx or 3xx responses: (\d+)", out)
    errors = re.search(r"Socket errors: (.*)", out)
    return {"rps": rps, "requests": total, "p50_ms": pct.get("50"), "p90_ms": pct.get("90"),
            "p99_ms": pct.get("99"), "non_2xx": int(bad.group(1)) if bad else 0,
            "socket_errors": errors.group(1) if errors else ""}


def api_cpu_s(serve_pid: int) -> float:
    """CPU seconds (user + system) used so far by serve's API processes: uvicorn and, with
    ``--api-workers``, the children it forks."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for master in proc_children(serve_pid, "uvicorn"):
        for pid in [master, *proc_children(master, "")]:
            try:
                fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            total += (int(fields[11]) + int(fields[12])) / tick
    return total


def loadavg() -> str:
    """The 1, 5 and 15 minute load averages."""
    return " ".join(Path("/proc/loadavg").read_text().split()[:3])


def run(args: argparse.Namespace) -> dict[str, Any]:
    code = Path(args.code).resolve() if args.code else ROOT
    r = redis.Redis.from_url(args.redis)
    r.flushdb()
    port, grpc_port = free_port(), free_port()
    env = {**os.environ, "PYTHONPATH": str(code), "DTTGF_REDIS_URL": args.redis,
           "DTTGF_MAX_QUEUED_JOBS": "10000000", "DTTGF_MAX_QUEUED_WORK": "1e15",
           # One numba thread: the busy worker takes one core, as it would beside others.
           "DTTGF_NUMBA_THREADS": "1"}
    cmd = [sys.executable, "-m", "app.cli", "serve", "--host", "127.0.0.1", "--port",
           str(port), "--grpc-port", str(grpc_port), "--workers", "1"]
    if args.api_workers:
        cmd += ["--api-workers", str(args.api_workers)]
    base = f"http://127.0.0.1:{port}"
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="dttgf-submit-bench-") as tmp:
        serve = subprocess.Popen(cmd, cwd=code, env=env, stdout=subprocess.DEVNULL,
                                 stderr=open(Path(tmp) / "serve.log", "w"))  # noqa: SIM115
        try:
            wait_for(base + "/readyz", 600)
            # The worker busy for the whole run: one long job it keeps searching.
            busy = httpx.post(base + "/v1/jobs", json={
                "sites": sites(2000, 1), "decoder": "ls", "time_limit_s": 3600}).json()
            deadline = time.monotonic() + 60
            while httpx.get(f"{base}/v1/jobs/{busy['job_id']}").json()["status"] != "running":
                if time.monotonic() > deadline:
                    raise RuntimeError("the busy job did not start")
                time.sleep(0.2)
            script = Path(tmp) / "post.lua"
            body = json.dumps({"sites": sites(args.sites, 0), "time_limit_s": 1})
            script.write_text('wrk.method = "POST"\n'
                              'wrk.headers["Content-Type"] = "application/json"\n'
                              f"wrk.body = {json.dumps(body)}\n")
            # Warm-up (the API's first requests import the registries and build schemas).
            subprocess.run(["wrk", "-t1", "-c4", "-d2s", "-s", str(script), base + "/v1/jobs"],
                           capture_output=True, check=True)
            for c in args.clients:
                before = loadavg()
                cpu0 = api_cpu_s(serve.pid)
                out = subprocess.run(
                    ["wrk", "-t1", f"-c{c}", f"-d{args.seconds}s", "--latency",
                     "--timeout", "10s", "-s", str(script), base + "/v1/jobs"],
                    capture_output=True, text=True, check=True).stdout
                row = {"clients": c, **parse_wrk(out), "loadavg_before": before,
                       "loadavg_after": loadavg(), "queued": r.zcard("dttgf:queued")}
                # CPU per submit: the API's own cost, which other load on the machine
                # changes far less than it changes the throughput.
                row["api_cpu_ms_per_submit"] = round(
                    1e3 * (api_cpu_s(serve.pid) - cpu0) / max(1, row["requests"]), 3)
                rows.append(row)
                print(f"{c:>3} connections: {row['rps']:7.1f} submits/s  p50 "
                      f"{row['p50_ms']:.1f} ms  p90 {row['p90_ms']:.1f} ms  p99 "
                      f"{row['p99_ms']:.1f} ms  non-2xx {row['non_2xx']}  API CPU "
                      f"{row['api_cpu_ms_per_submit']:.2f} ms/submit  "
                      f"load {before} -> {row['loadavg_after']}", flush=True)
            if args.floor:
                # The HTTP stack's own cost a request (uvicorn, FastAPI, the middleware,
                # the access line), with the worker still busy: GET /healthz, no Redis.
                cpu0 = api_cpu_s(serve.pid)
                out = subprocess.run(
                    ["wrk", "-t1", "-c50", f"-d{args.seconds}s", "--latency", base + "/healthz"],
                    capture_output=True, text=True, check=True).stdout
                floor = {**parse_wrk(out), "path": "/healthz", "clients": 50}
                floor["api_cpu_ms_per_request"] = round(
                    1e3 * (api_cpu_s(serve.pid) - cpu0) / max(1, floor["requests"]), 3)
                rows.append(floor)
                print(f"GET /healthz, 50 connections: {floor['rps']:7.1f} requests/s  p99 "
                      f"{floor['p99_ms']:.1f} ms  API CPU {floor['api_cpu_ms_per_request']:.2f} "
                      "ms/request", flush=True)
            httpx.delete(f"{base}/v1/jobs/{busy['job_id']}")
        finally:
            serve.terminate()
            try:
                serve.wait(timeout=30)
            except subprocess.TimeoutExpired:
                serve.kill()
            r.flushdb()
    return {"label": args.label or git_commit(), "code": str(code),
            "api_workers": args.api_workers or 1, "sites": args.sites,
            "seconds": args.seconds, "machine": machine(),
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "rows": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--redis", default="redis://127.0.0.1:6379/12")
    ap.add_argument("--clients", type=lambda s: [int(x) for x in s.split(",")],
                    default=[1, 10, 50])
    ap.add_argument("--seconds", type=int, default=10)
    ap.add_argument("--sites", type=int, default=50)
    ap.add_argument("--api-workers", type=int, default=None)
    ap.add_argument("--floor", action="store_true",
                    help="also GET /healthz at 50 connections: the HTTP stack's CPU a request")
    ap.add_argument("--code", default=None, help="run the service from this checkout")
    ap.add_argument("--label", default=None, help="what --code is (default: this commit)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    rep = run(args)
    print(f"{rep['label']}, {rep['api_workers']} API process(es), {rep['machine']}, "
          f"{rep['date']}")
    if args.out:
        Path(args.out).write_text(json.dumps(rep, indent=1))


if __name__ == "__main__":
    main()
