"""``python -m workers`` / ``dttgf worker``: an RQ worker with the pipeline preloaded."""

from __future__ import annotations

import json
import logging
import math
import sys

import redis

from app.core.config import Settings, get_settings
from app.service.store import connect
from workers.runtime import Heartbeat, Reaper, configure_threads, preload, worker_name

log = logging.getLogger("dttgf.worker")

_STATE: dict[str, object] = {}


def current_connection() -> redis.Redis:
    r = _STATE.get("redis")
    if r is None:  # a job run outside our worker (e.g. an RQ CLI worker)
        r = connect(get_settings())
        _STATE["redis"] = r
    return r  # type: ignore[return-value]


def current_name() -> str:
    return str(_STATE.get("name") or worker_name())


def requeue(r: redis.Redis, settings: Settings):  # type: ignore[no-untyped-def]
    from rq import Queue

    q = Queue(settings.queue_name, connection=r)

    def _requeue(job_id: str, attempt: int) -> None:
        params = json.loads(r.hget(f"dttgf:job:{job_id}", "params") or b"{}")
        timeout = math.ceil(float(params.get("time_limit_s", 60)) + settings.job_timeout_margin_s)
        q.enqueue_call("workers.jobs.plan", args=(job_id,), job_id=f"{job_id}-retry{attempt}",
                       timeout=timeout, result_ttl=0, failure_ttl=settings.result_ttl_s,
                       at_front=True)

    return _requeue


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="dttgf worker", description=__doc__)
    ap.add_argument("--burst", action="store_true", help="exit when the queues are empty")
    ap.add_argument("--name", default=None)
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(message)s")
    settings = get_settings()
    env = configure_threads(settings)
    r = connect(settings)
    name = args.name or worker_name()
    _STATE.update(redis=r, name=name)
    log.info("worker %s: threads %s", name, env)
    log.info("worker %s: kernels ready in %.1fs", name, preload(settings.torch_device))

    from rq import Queue, SimpleWorker

    hb = Heartbeat(r, name, max(3.0, settings.lease_ttl_s))
    reaper = Reaper(r, settings, requeue(r, settings))
    hb.tick()
    hb.start()
    reaper.start()
    rq_conn = connect(settings, blocking=True)
    queues = [Queue(settings.sync_queue_name, connection=rq_conn),
              Queue(settings.queue_name, connection=rq_conn)]
    worker = SimpleWorker(queues, connection=rq_conn, name=name)
    try:
        worker.work(burst=args.burst, logging_level="WARNING")
    finally:
        reaper.stop()
        hb.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
