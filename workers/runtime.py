"""Worker process set-up and runtime: thread caps, kernel preloading, the job's
Redis client and worker name, heartbeats and the reaper."""

from __future__ import annotations

import contextlib
import logging
import os
import socket
import threading
import time
import uuid
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, cast

import redis

from app.core.config import Settings
from app.service.metrics import JOBS_ENDED, LEASES_REAPED
from app.service.store import (
    RUNNING,
    WAITING,
    JobStore,
    as_text,
    beat,
    decode_job,
    forget_worker,
    job_key,
    job_owner,
    lease_key,
)

if TYPE_CHECKING:
    from rq.job import Job

log = logging.getLogger("dttgf.worker")


def configure_threads(settings: Settings) -> dict[str, str]:
    """Cap numba and BLAS/torch threads so that N workers share the cores.

    Must run before numba is imported: numba reads these at import time.
    ``workqueue`` is numba's built-in layer; jobs run in the worker's main
    thread (RQ SimpleWorker, no fork), so its lack of fork safety never matters.
    """
    cores = os.cpu_count() or 1
    numba_threads = settings.numba_threads or max(1, cores // settings.workers_per_host)
    env = {
        "NUMBA_THREADING_LAYER": "workqueue",
        "NUMBA_NUM_THREADS": str(numba_threads),
        "OMP_NUM_THREADS": str(settings.torch_threads),
        "MKL_NUM_THREADS": str(settings.torch_threads),
        "OPENBLAS_NUM_THREADS": str(settings.torch_threads),
        # libgomp's default active wait keeps idle OpenMP threads spinning after
        # every parallel region, so two processes on two cores slow each other
        # down many times over (BENCHMARKS.md, the training section).
        "OMP_WAIT_POLICY": "PASSIVE",
    }
    for k, v in env.items():
        os.environ.setdefault(k, v)
    return {k: os.environ[k] for k in env}


def preload(torch_device: str = "auto") -> float:
    """Import the pipeline and call the numba kernels of every sub-solver, the
    warm-up and every decoder (with default params) once on a tiny instance, so
    that each is loaded (or compiled, on a cold cache) and the learned
    sub-solvers' models are in memory on ``torch_device`` before the first job.
    Returns seconds.

    Each sub-solver runs once with the cheapest decoder, the warm-up once, and
    each decoder once over ``softdist``, the fleet kernels once, through
    :func:`dttgf_core.pipeline.load_kernels`: work bounded by counts, not by time,
    so that every kernel is reached however long compiling takes.
    """
    from dttgf_core.decoders import DECODERS
    from dttgf_core.errors import ModelError
    from dttgf_core.pipeline import load_kernels
    from dttgf_core.subsolvers import SUBSOLVERS

    t = time.perf_counter()
    try:
        from dttgf_core.nn.device import set_default_device
    except ImportError:
        # A worker installed without the [learned] extra still serves every other
        # sub-solver; pomo/gcn jobs fail with the ModelError that names the extra.
        learned = False
        log.warning("PyTorch is not installed: the learned sub-solvers (pomo, gcn) are off")
    else:
        learned = True
        set_default_device(torch_device)
    for solver in SUBSOLVERS.names():
        try:
            load_kernels(n=120, solver=solver, decoder="greedy", warmup=False,
                         solver_params={"subgraph_size": 30})
        except ModelError:
            if learned:
                raise
    load_kernels(n=120, solver="insertion", decoder="greedy", warmup=True)
    for decoder in DECODERS.names():
        load_kernels(n=120, decoder=decoder, partition=True)
    # The default decoder once more, with fleets: split, inter-route and path kernels.
    load_kernels(n=120, routing=True)
    return time.perf_counter() - t


def worker_name() -> str:
    """``<host>-<pid>-<random>``: unique, and names the process to look for."""
    return f"{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:6]}"


def _current_job() -> Job:
    from rq import get_current_job

    job = get_current_job()
    if job is None:
        raise RuntimeError("workers.jobs.plan runs inside an RQ worker (dttgf worker)")
    return job


def current_connection() -> redis.Redis:
    """The Redis client of the RQ job being run: the one its worker dequeued it with.

    That client has no read timeout (RQ's blocking dequeue needs none); a read
    that hangs is ended by the job's RQ timeout, and a lease it fails to renew
    meanwhile lets the reaper retry the job elsewhere.
    """
    return _current_job().connection


def current_worker_name() -> str:
    """The name of the worker running the current RQ job (as in its heartbeat key)."""
    name = _current_job().worker_name
    if not name:
        raise RuntimeError("the current RQ job has no worker name")
    return str(name)


class _Loop(threading.Thread):
    def __init__(self, interval: float, name: str) -> None:
        super().__init__(name=name, daemon=True)
        self.interval = interval
        self.stop_event = threading.Event()

    def run(self) -> None:
        while not self.stop_event.is_set():
            try:
                self.tick()
            except redis.RedisError as exc:
                log.warning("%s: redis error: %s", self.name, exc)
            except Exception:
                log.exception("%s failed", self.name)
            self.stop_event.wait(self.interval)

    def tick(self) -> None:
        raise NotImplementedError

    def stop(self) -> None:
        self.stop_event.set()


class Heartbeat(_Loop):
    """Announces the worker (for /readyz) in the live-workers set, with a deadline that
    lapses ``ttl`` seconds after its last beat if the process dies."""

    def __init__(self, r: redis.Redis, name: str, ttl: float) -> None:
        super().__init__(ttl / 3, "heartbeat")
        self.r = r
        self.name_ = name
        self.ttl = ttl

    def tick(self) -> None:
        beat(self.r, self.name_, self.ttl)

    def stop(self) -> None:
        super().stop()
        with contextlib.suppress(redis.RedisError):
            forget_worker(self.r, self.name_)


class Lease(_Loop):
    """Renews a running job's lease; a job whose lease lapses is presumed lost."""

    def __init__(self, r: redis.Redis, job_id: str, owner: str, ttl: float) -> None:
        super().__init__(ttl / 3, "lease")
        self.r = r
        self.key = lease_key(job_id)
        self.owner = owner
        self.ttl = ttl
        self.tick()

    def tick(self) -> None:
        self.r.set(self.key, self.owner, px=int(self.ttl * 1000))


class Reaper(_Loop):
    """Finds jobs that a dead worker left behind and queues them again.

    * A running job whose lease lapsed (its worker died): retried once, then failed.
    * A queued job whose RQ entry a worker took off the queue and never started (it died
      between RQ's dequeue and the job's start, a window RQ leaves open when a worker
      listens to several queues): queued again, the same attempt (docs/decisions.md §24).

    Every worker runs one. Each claim is a WATCH on the job's hash and one MULTI with the
    requeue, so only one reaper acts on a lost job, and a reaper that dies mid-way leaves
    the job as it was (a claim that was an SREM of its own, then the requeue, could lose
    the job between the two). After the reaper's Redis comes back (and when it starts) it
    reaps nothing for a lease TTL: a Redis outage longer than a lease expires the leases
    of live workers too, which renew them within a third of that.
    """

    def __init__(self, r: redis.Redis, settings: Settings) -> None:
        super().__init__(max(0.5, settings.lease_ttl_s / 3), "reaper")
        self.r = r
        self.settings = settings
        self.store = JobStore(r, settings)
        # monotonic time of the first tick that reached Redis after one that did not
        self.up_since: float | None = None
        # queued job -> when this reaper first found it on no RQ queue
        self.off_queue: dict[str, float] = {}

    def tick(self) -> None:
        now = time.monotonic()
        try:
            self.r.ping()
            if self.up_since is None:
                self.up_since = now
            if now - self.up_since < self.settings.lease_ttl_s:
                return
            self.reap_running()
            self.redeliver_waiting(now)
        except redis.RedisError:
            self.up_since = None
            raise

    def reap_running(self) -> None:
        for raw in self.r.smembers(RUNNING):
            job_id = as_text(raw)
            if not self.r.exists(lease_key(job_id)):
                self._claim(job_id, self._reap)

    def _claim(self, job_id: str, act: Callable[[redis.client.Pipeline, str, dict[str, Any]],
                                                 list[Callable[[], None]] | None]) -> None:
        """WATCH the job's hash and lease, read it, and let ``act`` queue its writes in MULTI
        (None: nothing to do); a concurrent change of either (another reaper, the worker's
        own progress or renewal) aborts it, for the next tick to look again. What ``act``
        returns (metric counts) runs once its writes are done, so an aborted claim counts
        nothing."""
        with self.r.pipeline() as p:
            try:
                p.watch(job_key(job_id), lease_key(job_id))
                raw = p.hgetall(job_key(job_id))
                h = decode_job(raw) if raw else {}
                done = act(p, job_id, h)
                if done is None:
                    return
                p.execute()
            except redis.WatchError:
                return
        for count in done:
            count()

    def _reap(self, p: redis.client.Pipeline, job_id: str, h: dict[str, Any]
              ) -> list[Callable[[], None]] | None:
        if p.exists(lease_key(job_id)):
            return None
        p.multi()
        p.srem(RUNNING, job_id)
        if h.get("status") != "running":
            return []  # finished (or gone): only the stale running entry goes
        attempts = int(h.get("attempts", 0))
        if attempts < self.settings.max_attempts:
            # Imported here: the service layer pulls in numpy, which must not
            # load before configure_threads has set the BLAS thread caps.
            from app.service.jobs import retry

            log.warning("job %s lost its worker; retrying (attempt %d)", job_id, attempts + 1)
            retry(self.store, job_id, h, attempts, pipeline=p)
            return [LEASES_REAPED.labels(action="retried").inc]
        self.store.finish(job_id, "failed", owner=job_owner(h), pipeline=p, error={
            "type": "worker_lost",
            "message": f"the worker running the job died {attempts} times "
                       f"(last: {h.get('worker', '?')}); giving up"})
        return [LEASES_REAPED.labels(action="failed").inc,
                JOBS_ENDED.labels(status="failed").inc]

    def redeliver_waiting(self, now: float) -> None:
        """Queue again the queued jobs that have been on no RQ queue for a lease TTL (a
        live worker starts what it took within milliseconds)."""
        grace = self.settings.lease_ttl_s
        old = [as_text(x) for x in cast("list[bytes]", self.r.zrangebyscore(
            WAITING, "-inf", time.time() - grace))]
        if not old:
            self.off_queue.clear()
            return
        from rq import Queue

        on_queue: set[str] = set()
        for name in {self.settings.queue_name, self.settings.sync_queue_name,
                     *self._queues_of(old)}:
            key = Queue.redis_queue_namespace_prefix + name
            # RQ ids start with the dttgf job id (app.service.jobs.rq_job_id).
            on_queue.update(as_text(x)[:32] for x in self.r.lrange(key, 0, -1))
        still = set(old)
        self.off_queue = {j: t for j, t in self.off_queue.items() if j in still}
        for job_id in old:
            if job_id in on_queue:
                self.off_queue.pop(job_id, None)
                continue
            first = self.off_queue.setdefault(job_id, now)
            if now - first >= grace:
                self.off_queue.pop(job_id, None)
                self._claim(job_id, self._redeliver)

    def _queues_of(self, job_ids: list[str]) -> set[str]:
        p = self.r.pipeline(transaction=False)
        for j in job_ids:
            p.hget(job_key(j), "queue")
        return {as_text(q) for q in p.execute() if q}

    def _redeliver(self, p: redis.client.Pipeline, job_id: str, h: dict[str, Any]
                   ) -> list[Callable[[], None]] | None:
        p.multi()
        if h.get("status") != "queued":
            p.zrem(WAITING, job_id)  # started, finished or gone: nothing is waiting
            return []
        from app.service.jobs import redeliver

        rq_id = redeliver(self.store, job_id, h, pipeline=p)
        log.warning("job %s was taken off its queue by a worker that died before starting "
                    "it; queued again as %s", job_id, rq_id)
        return [LEASES_REAPED.labels(action="redelivered").inc]
