"""``python -m workers`` / ``dttgf worker``: an RQ worker with the pipeline preloaded.

While Redis is unreachable (down, restarting, failing over) the worker waits and
reconnects with exponential backoff in the same process, so its loaded kernels stay
warm and nothing crash-loops; it exits only when asked to (SIGTERM/SIGINT, ``--burst``).
"""

from __future__ import annotations

import logging
import sys
import threading
import time
from types import FrameType

import redis
from rq import Queue, SimpleWorker
from rq.exceptions import StopRequested

from app.core.config import get_settings
from app.core.logging import configure_logging
from app.service.store import connect
from workers.runtime import Heartbeat, Reaper, configure_threads, preload, worker_name

log = logging.getLogger("dttgf.worker")

# Reconnect waits: first, growth factor, cap (seconds).
BACKOFF = (0.5, 2.0, 30.0)
# Set by SIGTERM/SIGINT (RQ's handlers call request_stop): the one reason to exit.
_STOP = threading.Event()


class _Worker(SimpleWorker):
    def request_stop(self, signum: int, frame: FrameType | None) -> None:
        _STOP.set()
        super().request_stop(signum, frame)


def wait_for_redis(r: redis.Redis, name: str, sleep: float = BACKOFF[0]) -> int:
    """Block until ``r`` answers PING, waiting longer after each failure; returns the
    failed attempts (0: it answered at once)."""
    first, factor, cap = BACKOFF
    failures = 0
    while True:
        try:
            r.ping()
            if failures:
                log.info("worker %s: Redis is back after %d failed attempts", name, failures)
            return failures
        except redis.RedisError as exc:
            failures += 1
            log.warning("worker %s: Redis unreachable (%s); retrying in %.1f s", name, exc,
                        sleep)
            time.sleep(sleep)
            sleep = min(cap, max(first, sleep * factor))


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="dttgf worker", description=__doc__)
    ap.add_argument("--burst", action="store_true", help="exit when the queues are empty")
    ap.add_argument("--name", default=None)
    args = ap.parse_args(argv)
    settings = get_settings()
    configure_logging(settings.log_format, settings.log_level)
    env = configure_threads(settings)
    r = connect(settings)
    name = args.name or worker_name()
    log.info("worker %s: threads %s", name, env)
    log.info("worker %s: kernels ready in %.1fs", name, preload(settings.torch_device))

    wait_for_redis(r, name)
    hb = Heartbeat(r, name, max(3.0, settings.lease_ttl_s))
    reaper = Reaper(r, settings)
    hb.tick()
    hb.start()
    reaper.start()
    rq_conn = connect(settings, blocking=True)
    queues = [Queue(settings.sync_queue_name, connection=rq_conn),
              Queue(settings.queue_name, connection=rq_conn)]
    last_start = 0.0
    pause = BACKOFF[0]
    try:
        for incarnation in range(sys.maxsize):
            if incarnation:
                # A loop that keeps failing at once waits longer each time.
                pause = BACKOFF[0] if time.monotonic() - last_start > 60 else \
                    min(BACKOFF[2], pause * BACKOFF[1])
                time.sleep(pause)
                wait_for_redis(r, name)
            last_start = time.monotonic()
            # A new RQ name after a reconnect: Redis may come back (from its AOF) still
            # holding the previous registration, which RQ refuses to register again.
            rq_name = name if incarnation == 0 else f"{name}-r{incarnation}"
            try:
                _Worker(queues, connection=rq_conn, name=rq_name).work(
                    burst=args.burst, logging_level="WARNING")
            except redis.RedisError as exc:
                log.warning("worker %s: lost Redis (%s)", rq_name, exc)
            # RQ's loop returns on a stop request and also when Redis failed under it
            # (it logs "unhandled exception, quitting"): only a stop request ends this.
            if args.burst or _STOP.is_set():
                break
            log.warning("worker %s: the RQ loop ended without a stop request; "
                        "reconnecting", rq_name)
    except StopRequested:
        pass  # SIGTERM between two RQ loops: nothing is running
    finally:
        reaper.stop()
        hb.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
