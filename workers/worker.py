"""``python -m workers`` / ``dttgf worker``: an RQ worker with the pipeline preloaded."""

from __future__ import annotations

import logging
import sys

from app.core.config import get_settings
from app.service.store import connect
from workers.runtime import Heartbeat, Reaper, configure_threads, preload, worker_name

log = logging.getLogger("dttgf.worker")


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
    log.info("worker %s: threads %s", name, env)
    log.info("worker %s: kernels ready in %.1fs", name, preload(settings.torch_device))

    from rq import Queue, SimpleWorker

    hb = Heartbeat(r, name, max(3.0, settings.lease_ttl_s))
    reaper = Reaper(r, settings)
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
