"""The admission control's cost per submit against the number of queued jobs (issue 19):
``Admission.admit`` on a real Redis with 0 to 20,000 jobs already queued.

    PYTHONPATH=<tree> python -m benchmarks.admission_bench [--redis redis://127.0.0.1:6379/12]

Run it with ``PYTHONPATH`` at another checkout to time that tree's script (the "before").
The database is flushed before and after.
"""

from __future__ import annotations

import argparse
import time

import redis

from app.core.config import Settings
from app.service.admission import Admission


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--redis", default="redis://127.0.0.1:6379/12")
    ap.add_argument("--calls", type=int, default=200)
    args = ap.parse_args()
    r = redis.Redis.from_url(args.redis)
    r.flushdb()
    adm = Admission(r, Settings(redis_url=args.redis, max_queued_jobs=10_000_000,
                                max_queued_work=1e15))
    try:
        for target in (0, 1000, 5000, 20000):
            # Queued through the script itself, so each tree keeps its own bookkeeping.
            while int(r.hlen("dttgf:queued:jobs")) < target:
                adm.admit(f"{target}-{int(r.hlen('dttgf:queued:jobs'))}-{time.time()}",
                          50, 1.0, force=True)
            t = time.perf_counter()
            for i in range(args.calls):
                adm.admit(f"x{target}-{i}", 50, 1.0)
            ms = 1e3 * (time.perf_counter() - t) / args.calls
            print(f"{target:>6} queued: {ms:.2f} ms per admit", flush=True)
    finally:
        r.flushdb()


if __name__ == "__main__":
    main()
