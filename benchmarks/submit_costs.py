"""Where a submit's CPU goes (issue 19), in one process, without HTTP: the machine's cost of
a Redis round trip and of a thread hand-off, then each step of the service layer's submit
(parse, validate, the job's writes queued, the whole sync submit, the event loop's submit
at 1 and 50 at once, the loop's authorization).

    PYTHONPATH=<tree> python -m benchmarks.submit_costs [--redis redis://127.0.0.1:6379/12]
        [--n 2000] [--sites 50] [--out costs.json]

CPU is the process's own (user + system, ``getrusage``), per call; wall time beside it. The
database is flushed before and after (use a database of your own). What it cannot show is
the HTTP stack's share: ``benchmarks/submit_bench.py --floor`` measures that.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import queue
import resource
import threading
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import numpy as np
import uvloop

from app.core.config import Settings
from app.service.jobs import PlannerService
from app.service.store import connect
from benchmarks.soak import git_commit, machine


def cpu_s() -> float:
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return ru.ru_utime + ru.ru_stime


def per_call(fn: Callable[[], object], n: int) -> dict[str, float]:
    """CPU and wall microseconds a call of ``fn``, over ``n`` calls after one warm-up."""
    fn()
    c0, w0 = cpu_s(), time.perf_counter()
    for _ in range(n):
        fn()
    return {"cpu_us": round(1e6 * (cpu_s() - c0) / n, 1),
            "wall_us": round(1e6 * (time.perf_counter() - w0) / n, 1)}


def concurrent(make: Callable[[], Awaitable[object]], n: int, at_once: int) -> dict[str, float]:
    """CPU and wall microseconds a call of ``make()``, ``at_once`` tasks on one uvloop."""
    per_task = max(1, n // at_once)

    async def main() -> dict[str, float]:
        async def task() -> None:
            for _ in range(per_task):
                await make()

        await make()
        c0, w0 = cpu_s(), time.perf_counter()
        await asyncio.gather(*(task() for _ in range(at_once)))
        done = per_task * at_once
        return {"cpu_us": round(1e6 * (cpu_s() - c0) / done, 1),
                "wall_us": round(1e6 * (time.perf_counter() - w0) / done, 1)}

    return uvloop.run(main())


def thread_handoff(n: int) -> dict[str, float]:
    """A round trip to a waiting thread and back (what a sync dependency or endpoint costs
    an event loop, before any work)."""
    there: queue.Queue[int] = queue.Queue()
    back: queue.Queue[int] = queue.Queue()

    def echo() -> None:
        while (x := there.get()) >= 0:
            back.put(x)

    t = threading.Thread(target=echo, daemon=True)
    t.start()

    def one() -> None:
        there.put(1)
        back.get()

    out = per_call(one, n)
    there.put(-1)
    return out


def run(args: argparse.Namespace) -> dict[str, Any]:
    settings = Settings(redis_url=args.redis, max_queued_jobs=10**9, max_queued_work=1e18,
                        queue_name="dttgf-submit-costs",
                        sync_queue_name="dttgf-submit-costs-sync")
    r = connect(settings)
    r.flushdb()
    svc = PlannerService(r, settings)
    pts = np.random.default_rng(0).random((args.sites, 2)) * 10_000
    body = json.dumps({"sites": [{"x": round(float(x), 3), "y": round(float(y), 3)}
                                 for x, y in pts], "time_limit_s": 1}).encode()
    req = svc.read_plan(body)
    params = svc.validate(req)
    n = args.n
    rows: dict[str, dict[str, float]] = {}
    try:
        rows["redis PING (sync client)"] = per_call(r.ping, n)
        rows["thread hand-off and back"] = thread_handoff(n)
        rows["read_plan (parse, count, validate the body)"] = per_call(
            lambda: svc.read_plan(body), n)
        rows["validate (settings, registries)"] = per_call(lambda: svc.validate(req), n)
        rows["_job_writes (the MULTI queued, RQ's job built)"] = per_call(
            lambda: svc._job_writes(req, "0" * 32, params, sync=False,
                                    owner=None)[0].reset(), n)
        rows["submit_job (sync client, one at a time)"] = per_call(
            lambda: svc.submit_job(req), max(1, n // 4))
        rows["submit_job_async, one at a time"] = concurrent(
            lambda: svc.submit_job_async(req), max(1, n // 4), 1)
        rows["submit_job_async, 50 at once"] = concurrent(
            lambda: svc.submit_job_async(req), n, 50)
        rows["authorize_async (open mode), 50 at once"] = concurrent(
            lambda: svc.authorize_async(None), n, 50)
    finally:
        r.flushdb()
    for name, row in rows.items():
        print(f"{name:<50} CPU {row['cpu_us']:8.1f} us   wall {row['wall_us']:8.1f} us",
              flush=True)
    return {"commit": git_commit(), "machine": machine(), "sites": args.sites, "n": n,
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "loadavg": Path("/proc/loadavg").read_text().split()[:3], "rows": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--redis", default="redis://127.0.0.1:6379/12")
    ap.add_argument("--n", type=int, default=2000)
    ap.add_argument("--sites", type=int, default=50)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    rep = run(args)
    print(f"{rep['commit']}, {rep['machine']}, {rep['date']}, load {' '.join(rep['loadavg'])}")
    if args.out:
        Path(args.out).write_text(json.dumps(rep, indent=1))


if __name__ == "__main__":
    main()
