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
from typing import TYPE_CHECKING

import redis

from app.core.config import Settings
from app.service.metrics import JOBS_ENDED, LEASES_REAPED
from app.service.store import (
    RUNNING,
    JobStore,
    as_text,
    beat,
    forget_worker,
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
        load_kernels(n=120, decoder=decoder)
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
    """Finds running jobs whose worker died (lease lapsed): retries once, then fails.

    Every worker runs one; ``SREM`` on the running set is the claim, so only one
    reaper acts on a lost job even with workers on several hosts.
    """

    def __init__(self, r: redis.Redis, settings: Settings) -> None:
        super().__init__(max(0.5, settings.lease_ttl_s / 3), "reaper")
        self.r = r
        self.settings = settings
        self.store = JobStore(r, settings)

    def tick(self) -> None:
        for raw in self.r.smembers(RUNNING):
            job_id = as_text(raw)
            if self.r.exists(lease_key(job_id)):
                continue
            if not self.r.srem(RUNNING, job_id):
                continue  # another reaper (or the worker itself) took it
            try:
                h = self.store.get(job_id)
            except Exception:
                continue
            if h["status"] != "running":
                continue
            attempts = int(h.get("attempts", 0))
            if attempts < self.settings.max_attempts:
                # Imported here: the service layer pulls in numpy, which must not
                # load before configure_threads has set the BLAS thread caps.
                from app.service.jobs import retry

                log.warning("job %s lost its worker; retrying (attempt %d)", job_id,
                            attempts + 1)
                retry(self.store, job_id, h, attempts)
                LEASES_REAPED.labels(action="retried").inc()
            else:
                LEASES_REAPED.labels(action="failed").inc()
                JOBS_ENDED.labels(status="failed").inc()
                self.store.finish(job_id, "failed", owner=job_owner(h), error={
                    "type": "worker_lost",
                    "message": f"the worker running the job died {attempts} times "
                               f"(last: {h.get('worker', '?')}); giving up"})
