"""Where the API process's CPU goes under a submit load: a sampling profile of the served
app (``app.main:app`` in uvicorn, as ``dttgf serve`` runs it) while ``wrk`` posts 50-site
jobs at ``--clients`` connections.

    python -m benchmarks.api_profile [--redis redis://127.0.0.1:6379/13] [--clients 50]
        [--seconds 10] [--hz 997] [--path /v1/jobs] [--key-rate 50/second
        --key-jobs 20] [--out profile.json]

No profiler package is needed: a ``SIGPROF`` interval timer (process CPU time) interrupts
the event loop's thread every ``1/--hz`` CPU-seconds and records its Python stack, so the
samples fall where the CPU is spent, in proportion, with a few percent of overhead (unlike
``cProfile``, whose per-call cost inflates small functions). Time in C code (a socket
``send``, hiredis, pydantic-core) is charged to the Python frame that called it. The jobs
go to a queue no worker reads (``DTTGF_QUEUE_NAME``), so no worker shares the CPU; the
database is flushed before and after.

With ``--key-rate`` (and ``--key-jobs``), every request carries one API key with that
rate and that many queued-or-running jobs: the path of a flooding key (benchmarks/quota.py),
whose answers are 429s once its rate window or its jobs are full. The report counts the
answers by status.

Reported: samples by package of the innermost frame (``self``), by package anywhere on the
stack (``incl``), and the top functions both ways; ``--out`` also keeps the collapsed
stacks (flame-graph input).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path
from types import FrameType
from typing import Any

import redis

from benchmarks.serve_harness import free_port
from benchmarks.submit_bench import parse_wrk, sites, wait_for

# Package of a frame, by its file's path: the first marker found wins.
_GROUPS = (("/starlette/", "starlette"), ("/fastapi/", "fastapi"), ("/uvicorn/", "uvicorn"),
           ("/redis/", "redis"), ("/limits/", "limits"), ("/pydantic", "pydantic"),
           ("/rq/", "rq"), ("/prometheus_client/", "prometheus"), ("/anyio/", "anyio"),
           ("/pythonjsonlogger/", "logging"), ("/logging/", "logging"),
           ("/asyncio/", "asyncio"), ("/json/", "json"), ("/numpy/", "numpy"),
           ("/app/", "app"), ("/dttgf_core/", "dttgf_core"))


def group(filename: str) -> str:
    for marker, name in _GROUPS:
        if marker in filename:
            return name
    return "stdlib" if "/lib/python" in filename else "other"


class Sampler:
    """Stacks of the main thread at each ``SIGPROF`` (every ``1/hz`` s of process CPU)."""

    def __init__(self, hz: float) -> None:
        self.interval = 1.0 / hz
        self.stacks: Counter[tuple[str, ...]] = Counter()
        self.on = False

    def _sample(self, signum: int, frame: FrameType | None) -> None:
        if not self.on:
            return
        out = []
        while frame is not None:
            code = frame.f_code
            out.append(f"{code.co_filename}:{code.co_qualname}")
            frame = frame.f_back
        self.stacks[tuple(reversed(out))] += 1

    def start(self) -> None:
        signal.signal(signal.SIGPROF, self._sample)
        signal.setitimer(signal.ITIMER_PROF, self.interval, self.interval)

    def stop(self) -> None:
        signal.setitimer(signal.ITIMER_PROF, 0, 0)


def summary(stacks: Counter[tuple[str, ...]], top: int = 25) -> dict[str, Any]:
    total = sum(stacks.values()) or 1
    self_g: Counter[str] = Counter()
    incl_g: Counter[str] = Counter()
    self_f: Counter[str] = Counter()
    incl_f: Counter[str] = Counter()
    for stack, n in stacks.items():
        if not stack:
            continue
        leaf = stack[-1]
        self_g[group(leaf)] += n
        self_f[leaf] += n
        for g in {group(f) for f in stack}:
            incl_g[g] += n
        for f in set(stack):
            incl_f[f] += n

    def pct(c: Counter[str], k: int) -> list[tuple[str, float]]:
        return [(name, round(100 * v / total, 1)) for name, v in c.most_common(k)]

    def short(c: Counter[str]) -> Counter[str]:
        out: Counter[str] = Counter()
        for k, v in c.items():
            path, _, fn = k.rpartition(":")
            tail = "/".join(path.split("/")[-2:])
            out[f"{tail}:{fn}"] += v
        return out

    return {"samples": total, "self_by_package": pct(self_g, 30),
            "incl_by_package": pct(incl_g, 30), "self_top": pct(short(self_f), top),
            "incl_top": pct(short(incl_f), top)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--redis", default="redis://127.0.0.1:6379/13")
    ap.add_argument("--clients", type=int, default=50)
    ap.add_argument("--seconds", type=int, default=10)
    ap.add_argument("--hz", type=float, default=997.0)
    ap.add_argument("--sites", type=int, default=50)
    ap.add_argument("--path", default="/v1/jobs", help="/v1/jobs (POST) or /healthz (GET)")
    ap.add_argument("--key-rate", default=None,
                    help="send every request with one API key of this rate (e.g. 50/second)")
    ap.add_argument("--key-jobs", type=int, default=None,
                    help="the key's max_jobs (with --key-rate)")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args()
    os.environ.update({"DTTGF_REDIS_URL": a.redis, "DTTGF_MAX_QUEUED_JOBS": "10000000",
                       "DTTGF_MAX_QUEUED_WORK": "1e15",
                       "DTTGF_QUEUE_NAME": "dttgf-api-profile"})
    r = redis.Redis.from_url(a.redis)
    r.flushdb()
    headers = ""
    if a.key_rate is not None:
        from app.service.access import KeyLimits, KeyRegistry

        key = KeyRegistry(r).add("profile", KeyLimits(rate=a.key_rate, max_jobs=a.key_jobs))
        headers = f'wrk.headers["Authorization"] = "Bearer {key}"\n'
    import uvicorn

    port = free_port()
    base = f"http://127.0.0.1:{port}"
    # As dttgf serve runs it (app/serve.py): uvloop and httptools when installed.
    server = uvicorn.Server(uvicorn.Config("app.main:app", host="127.0.0.1", port=port,
                                           log_level="warning", access_log=False))
    sampler = Sampler(a.hz)
    report: dict[str, Any] = {}

    def load() -> None:
        try:
            wait_for(base + "/healthz", 60)
            with tempfile.TemporaryDirectory() as tmp:
                cmd = ["wrk", "-t1", f"-c{a.clients}", f"-d{a.seconds}s", "--latency",
                       "--timeout", "10s"]
                script = Path(tmp) / "req.lua"
                # Counts the answers by status (wrk reports only non-2xx/3xx in all);
                # each thread has its own Lua state, summed in done() through setup().
                lua = (headers + "local threads = {}\n"
                       "function setup(thread) table.insert(threads, thread) end\n"
                       "function init(args) codes = {} end\n"
                       "function response(status, headers, body)\n"
                       "  codes[status] = (codes[status] or 0) + 1\nend\n"
                       "function done(summary, latency, requests)\n"
                       "  local all = {}\n"
                       "  for _, t in ipairs(threads) do\n"
                       "    for k, v in pairs(t:get('codes')) do all[k] = (all[k] or 0) + v end\n"
                       "  end\n"
                       "  for k, v in pairs(all) do io.write(string.format("
                       "'code %d %d\\n', k, v)) end\nend\n")
                if a.path == "/v1/jobs":
                    body = json.dumps({"sites": sites(a.sites, 0), "time_limit_s": 1})
                    lua = ('wrk.method = "POST"\n'
                           'wrk.headers["Content-Type"] = "application/json"\n'
                           f"wrk.body = {json.dumps(body)}\n") + lua
                script.write_text(lua)
                cmd += ["-s", str(script)]
                warm = [*cmd[:2], "-c4", "-d2s", *cmd[4:]]
                subprocess.run([*warm, base + a.path], capture_output=True, check=True)
                t0 = time.process_time()
                sampler.on = True
                out = subprocess.run([*cmd, base + a.path], capture_output=True, text=True,
                                     check=True).stdout
                sampler.on = False
                cpu = time.process_time() - t0
                report["wrk"] = parse_wrk(out)
                report["codes"] = {int(c): int(n) for c, n in
                                   (ln.split()[1:] for ln in out.splitlines()
                                    if ln.startswith("code "))}
                report["cpu_ms_per_request"] = round(1e3 * cpu / max(1, report["wrk"][
                    "requests"]), 3)
        finally:
            server.should_exit = True

    threading.Thread(target=load, daemon=True).start()
    sampler.start()
    try:
        server.run()
    finally:
        sampler.stop()
        r.flushdb()
    report.update(summary(sampler.stacks))
    w = report.get("wrk", {})
    print(f"{a.path} at {a.clients} connections: {w.get('rps')}/s, p99 {w.get('p99_ms')} ms, "
          f"{report.get('cpu_ms_per_request')} ms CPU a request (sampler included), "
          f"{report['samples']} samples, answers {report.get('codes')}")
    for key in ("self_by_package", "incl_by_package", "self_top", "incl_top"):
        print(f"-- {key}")
        for name, p in report[key]:
            print(f"  {p:5.1f}%  {name}")
    if a.out is not None:
        report["stacks"] = [[";".join(s), n] for s, n in sampler.stacks.most_common()]
        a.out.write_text(json.dumps(report, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
