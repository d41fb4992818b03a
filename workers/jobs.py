"""The job function RQ runs: ``workers.jobs.plan(job_id)``."""

from __future__ import annotations

import logging
import math
import time
from typing import Any

import numpy as np
import redis

from app.core.config import Settings, get_settings
from app.core.logging import job_id as current_job_id
from app.service import codec
from app.service.cache import RedisStageCache
from app.service.metrics import JOBS_ENDED, STAGE_SECONDS
from app.service.plans import check_cover, input_warnings, job_fleet, name_site, route_results
from app.service.schemas import PlanResult
from app.service.store import (
    JobStore,
    as_bytes,
    cancel_key,
    job_owner,
    release_queued,
    sites_key,
)
from dttgf_core import geo
from dttgf_core.errors import DTTGFError, InvalidInputError
from workers.runtime import Lease, current_connection, current_worker_name

log = logging.getLogger("dttgf.worker")

# Progress fraction at the start of each stage; the decode stage then moves
# with elapsed time against the time limit.
# What a client reads when a job fails for a reason that is not a DTTGFError (a bug, an
# exhausted resource): the traceback is in the worker's log, never in the job.
INTERNAL_ERROR = "internal error while planning; the operator's log has the details, job {}"

_STAGE_START = {"delaunay": 0.0, "sampling": 0.03, "subsolve": 0.05, "merge": 0.25,
                "warmup": 0.27, "decode": 0.35, "route": 0.7}


def host_solver_params(settings: Any, solver: str, params: dict[str, Any]) -> dict[str, Any]:
    """The client's solver params plus the host's checkpoint choice for learned solvers."""
    ckpt = {"pomo": settings.pomo_checkpoint, "gcn": settings.gcn_checkpoint}.get(solver)
    return {**params, "checkpoint": ckpt} if ckpt else dict(params)


class JobCallbacks:
    """Pipeline callbacks that publish throttled progress and the best tour so far, and
    poll the cancel flag.

    They are :class:`dttgf_core.TourCallbacks`: ``wants_tour`` says yes at most once per
    ``tour_interval`` seconds (and once more when the decode stage ends, if the last
    improvement was not published), so the search maps and copies a tour no more often
    than that, whatever n. A published tour is rotated to start at ``home`` (as the result
    is), stored by :meth:`JobStore.put_best`, and then announced by a forced progress
    update with the next ``tour_version`` (docs/decisions.md §18).
    """

    def __init__(self, r: redis.Redis, store: JobStore, job_id: str, time_limit: float,
                 interval: float, cancel_poll: float, tour_interval: float = 1.0,
                 home: int = 0) -> None:
        self.r = r
        self.store = store
        self.job_id = job_id
        self.t0 = time.monotonic()
        self.time_limit = time_limit
        self.interval = interval
        self.cancel_poll = cancel_poll
        self.stage: str | None = None
        self.best: float | None = None
        self._last_pub = 0.0
        self._last_poll = 0.0
        self._cancelled = False
        self.lost = False
        self.tour_interval = tour_interval
        self.home = home
        # A retried job goes on from the versions its first attempt published.
        self.tour_version = store.best_version(job_id)
        self._last_tour = -math.inf
        self._unpublished = False  # an improvement with a tour came after the last publish
        self._final_due = False
        self._last_away_log = -math.inf

    def _publish(self, force: bool = False) -> None:
        now = time.monotonic()
        if not force and now - self._last_pub < self.interval:
            return
        self._last_pub = now
        elapsed = now - self.t0
        frac = _STAGE_START.get(self.stage or "", 0.0)
        if self.stage in ("warmup", "decode", "route"):
            frac = max(frac, min(0.99, elapsed / max(self.time_limit, 1e-9)))
        try:
            found = self.store.update(self.job_id, progress={
                "stage": self.stage, "fraction": round(frac, 4),
                "best_length_m": self.best, "elapsed_s": round(elapsed, 3),
                "tour_version": self.tour_version})
        except redis.RedisError as exc:
            # Redis is away (restarting, failing over): progress is best effort, the plan
            # goes on and its result waits for Redis (plan()).
            self._store_away(exc)
            return
        if not found:
            # Redis lost the job (flushed, restarted empty): nobody can read the result.
            self.lost = True

    def _store_away(self, exc: redis.RedisError) -> None:
        now = time.monotonic()
        if now - self._last_away_log > 5.0:
            self._last_away_log = now
            log.warning("job %s: Redis unreachable (%s); planning on", self.job_id, exc)

    def on_stage_start(self, stage: str) -> None:
        self.stage = stage
        self._publish(force=True)

    def on_stage_end(self, stage: str, seconds: float) -> None:
        STAGE_SECONDS.labels(stage=stage).observe(seconds)
        if stage == "decode":
            # The pipeline offers the decoded tour right after: take it unless the last
            # published tour is the best already.
            self._final_due = True
        self._publish()

    def on_improvement(self, stage: str, length: float, elapsed: float) -> None:
        # Planar sites are metres and geographic ones are projected to metres,
        # so the pipeline's input units are metres (geodesic only at the end).
        self.best = float(length)
        if stage in ("warmup", "decode"):
            self._unpublished = True
        self._publish()

    def wants_tour(self) -> bool:
        if self.lost:
            return False
        if self._final_due:
            return self._unpublished or self.tour_version == 0
        return time.monotonic() - self._last_tour >= self.tour_interval

    def on_tour(self, stage: str, tour: np.ndarray, length: float) -> None:
        self._final_due = False
        self._last_tour = time.monotonic()
        at = np.flatnonzero(tour == self.home)
        if at.size:
            tour = np.roll(tour, -int(at[0]))
        version = self.tour_version + 1
        try:
            found = self.store.put_best(self.job_id, codec.pack(tour=tour.astype(np.int32)),
                                        float(length), stage, version)
        except redis.RedisError as exc:
            self._store_away(exc)
            return
        if not found:
            self.lost = True
            return
        self.tour_version = version
        self._unpublished = False
        self._publish(force=True)

    def should_stop(self) -> bool:
        # Polled every few ms while searching: also keeps the fraction moving
        # between improvements.
        self._publish()
        now = time.monotonic()
        if not self._cancelled and now - self._last_poll >= self.cancel_poll:
            self._last_poll = now
            try:
                self._cancelled = bool(self.r.exists(cancel_key(self.job_id)))
            except redis.RedisError as exc:
                self._store_away(exc)
        return self._cancelled or self.lost


def plan(job_id: str) -> None:
    """Run one job. Never raises for bad data: failures are recorded on the job."""
    token = current_job_id.set(job_id)
    try:
        _plan(job_id)
    finally:
        current_job_id.reset(token)


def _plan(job_id: str) -> None:
    settings = get_settings()
    r = current_connection()
    store = JobStore(r, settings)
    try:
        h = store.get(job_id)
    except Exception:
        log.warning("job %s vanished before it ran", job_id)
        # Its key's counts are left to expire with the job (their score is when its hash
        # expired): the owner went with the hash.
        p = r.pipeline()
        release_queued(p, job_id, None)
        p.execute()
        return
    if h["status"] != "queued":
        log.info("job %s is %s; not running it", job_id, h["status"])
        return
    me = current_worker_name()
    owner = job_owner(h)
    lease = Lease(r, job_id, me, settings.lease_ttl_s)
    if not store.start(job_id, me, int(h.get("attempts", 0)) + 1, owner=owner):
        # Cancelled (or lost) between the read and the start: it stays as it is.
        log.info("job %s left the queue before it started; not running it", job_id)
        r.delete(lease.key)
        return
    lease.start()
    t_start = time.monotonic()
    try:
        try:
            result, tour_version = _run(r, settings, store, job_id, h)
        except DTTGFError as exc:
            # Meant for users (bad input found while planning, a missing model, ...).
            log.warning("job %s failed: %s", job_id, exc)
            outcome: dict[str, Any] = {"status": "failed", "error": {
                "type": type(exc).__name__, "message": str(exc)}}
        except Exception:
            log.exception("job %s failed", job_id)
            outcome = {"status": "failed", "error": {
                "type": "InternalError", "message": INTERNAL_ERROR.format(job_id)}}
        else:
            length_m = result.totals.length_m if result.totals is not None else result.length_m
            outcome = {"status": result.status, "result": result.model_dump(),
                       "length_m": length_m,
                       "progress": {"stage": "done", "fraction": 1.0,
                                    "best_length_m": result.length_m,
                                    "elapsed_s": round(time.monotonic() - t_start, 3),
                                    "tour_version": tour_version}}
        JOBS_ENDED.labels(status=outcome["status"]).inc()
        finish_when_reachable(store, job_id, outcome, owner=owner)
    finally:
        lease.stop()
        lease.join(timeout=1)


# Waits between tries of a job's final write while Redis is away: first, factor, cap (s).
FINISH_BACKOFF = (0.2, 2.0, 5.0)
# Redis errors that pass: away or restarting (LOADING its AOF), a Sentinel failover's
# demoted master, full (finished results are evicted or expire; queued jobs start).
TRANSIENT = (redis.ConnectionError, redis.TimeoutError, redis.exceptions.ReadOnlyError,
             redis.exceptions.OutOfMemoryError)


def finish_when_reachable(store: JobStore, job_id: str, outcome: dict[str, Any], *,
                          owner: str | None) -> None:
    """Write the job's end (``outcome``: status and fields of :meth:`JobStore.finish`),
    waiting out a Redis that is away: the lease thread keeps trying to renew meanwhile, and
    the reapers leave a job alone for a lease TTL after Redis comes back, so an outage
    costs the job no attempt (docs/decisions.md §24). RQ's job timeout bounds the wait.
    ``owner``: the job's API key (:func:`app.service.store.job_owner`), whose counts the
    end releases."""
    first, factor, cap = FINISH_BACKOFF
    wait = first
    fields = dict(outcome)
    status = fields.pop("status")
    while True:
        try:
            store.finish(job_id, status, owner=owner, **fields)
            return
        except TRANSIENT as exc:
            log.warning("job %s: cannot record its end yet (%s); retrying in %.1f s",
                        job_id, exc, wait)
            time.sleep(wait)
            wait = min(cap, wait * factor)


def _run(r: redis.Redis, settings: Settings, store: JobStore, job_id: str,
         h: dict[str, Any]) -> tuple[PlanResult, int]:
    """The job's result and the last best-tour version its callbacks published."""
    import dttgf_core

    params = h["params"]
    blob = r.get(sites_key(job_id))
    if blob is None:
        raise DTTGFError("the job's sites expired before it ran")
    arrays = codec.unpack(as_bytes(blob))
    raw = arrays["coords"]
    is_geo = h["kind"] == "geo"
    coords = geo.project(raw[:, 0], raw[:, 1]) if is_geo else raw
    n = coords.shape[0]
    ids = h.get("ids")
    home = int(params["home"])
    hold = arrays.get("hold_s")
    hold_s = None if hold is None else np.nan_to_num(np.asarray(hold, dtype=np.float64))

    cb = JobCallbacks(r, store, job_id, params["time_limit_s"], settings.progress_interval_s,
                      settings.cancel_poll_s, settings.best_tour_interval_s, home)
    try:
        res = dttgf_core.solve(coords, solver=params["solver"], decoder=params["decoder"],
                               warmup=params["warmup"], time_limit=params["time_limit_s"],
                               deterministic=bool(params.get("deterministic", False)),
                               seed=params["seed"], callbacks=cb,
                               solver_params=host_solver_params(settings, params["solver"],
                                                                params["solver_params"]),
                               decoder_params=params["decoder_params"],
                               cache=RedisStageCache(r, settings), home=home,
                               fleet=job_fleet(params, ids, n), hold_s=hold_s)
    except InvalidInputError as exc:
        # Found only while planning: the job fails naming the site by the client's id.
        raise name_site(exc, ids) from None

    tour = res.tour.astype(np.int64)
    start = int(np.flatnonzero(tour == home)[0])
    tour = np.roll(tour, -start)
    length_m = geo.geodesic_length(raw[:, 0], raw[:, 1], tour) if is_geo else res.length
    check_cover(res.plan, n)
    routes, totals = route_results(res.plan, raw, is_geo, ids)
    # A cancelled solve still returns its best tour: the job keeps it as its result.
    result = PlanResult(
        job_id=job_id, status="cancelled" if res.stats.cancelled else "succeeded",
        tour=[ids[i] for i in tour] if ids else tour.tolist(), tour_indices=tour.tolist(),
        length_m=float(length_m), n_sites=n, solver=res.solver, decoder=res.decoder,
        seed=res.seed, warmup=res.stats.warmup, deterministic=res.stats.deterministic,
        timings={k: round(v, 6) for k, v in res.timings.items()},
        cache={"triangulation": res.stats.graph_cached, "heatmap": res.stats.heatmap_cached},
        objective=params.get("objective", "min_total"), routes=routes, totals=totals,
        warnings=input_warnings(raw, is_geo, ids))
    return result, cb.tour_version
