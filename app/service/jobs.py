"""The service layer: submit, inspect, cancel and fetch plans.

REST routes and the gRPC servicer call only these functions; workers run
``workers.jobs.plan`` (enqueued by dotted path, so this process never imports
numba or torch). :func:`enqueue` is the one way onto a queue, for a new job
and for the retry of a job whose worker died, so both follow the same
timeout and queued-TTL rules and a retry goes back to the queue (sync or
async) its job was sent to.
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import hashlib
import json
import math
import re
import time
import uuid
import weakref
from typing import TYPE_CHECKING, Any

import numpy as np
import redis
import redis.asyncio as aioredis
from redis.typing import EncodableT, FieldT
from rq import Queue

from app.core.config import Settings
from app.service import codec
from app.service.access import Access, AsyncAccess, Caller, RateStatus
from app.service.admission import Admission, AsyncScripts, SyncSlots, release_async
from app.service.body import parse_plan
from app.service.errors import (
    BestTourNotReadyError,
    IdempotencyInProgressError,
    IdempotencyMismatchError,
    JobLostError,
    JobNotFoundError,
    RateLimitedError,
    ResultNotReadyError,
    ServiceUnavailableError,
    store_error,
)
from app.service.limits import check_client_params, client_maxima, host_only_params
from app.service.listing import list_jobs
from app.service.metrics import timed_submit
from app.service.plans import (
    job_fleet,
    name_site,
    plan_for_export,
    site_arrays,
    site_table,
)
from app.service.schemas import (
    TERMINAL,
    BestTour,
    Catalog,
    ErrorInfo,
    JobList,
    JobSites,
    JobView,
    ParsedSites,
    PlanRequest,
    PlanResult,
    Progress,
    SolverInfo,
)
from app.service.sites import SiteFormat, check_media_type, parse_upload
from app.service.store import (
    RUNNING,
    JobStore,
    as_bytes,
    as_text,
    best_key,
    cancel_key,
    connect_async,
    execute_async,
    idempotency_key,
    job_key,
    job_owner,
    jobs_key,
    mark_waiting,
    queue_workers_alive,
    sites_key,
    within,
)
from dttgf_core.errors import InvalidInputError, TooLargeError
from dttgf_core.registry import Registry

if TYPE_CHECKING:
    from dttgf_core.export import Export
    from dttgf_core.routing import Fleet

PLAN_FUNC = "workers.jobs.plan"
_UNSAFE = re.compile(r"[^A-Za-z0-9._-]")


def rq_job_id(job_id: str, attempt: int, redelivery: int = 0) -> str:
    """The RQ job that runs attempt ``attempt`` (0 first) of the dttgf job ``job_id``;
    ``redelivery`` K > 0: the K-th time it was queued again because a worker took it off
    the queue and died before starting it (the attempt did not begin)."""
    base = job_id if attempt == 0 else f"{job_id}-retry{attempt}"
    return base if redelivery == 0 else f"{base}-r{redelivery}"

# A deterministic job's time limit is a work budget in nominal seconds, which a loaded
# or slower machine takes longer to do: it gets this many time limits before RQ kills it.
DETERMINISTIC_TIMEOUT_FACTOR = 3.0


def run_allowance(params: dict[str, Any]) -> float:
    """Seconds a job's run may take, before any margin: its time limit, or
    :data:`DETERMINISTIC_TIMEOUT_FACTOR` of it in deterministic mode."""
    tl = float(params["time_limit_s"])
    return tl * DETERMINISTIC_TIMEOUT_FACTOR if params.get("deterministic") else tl


def enqueue(r: redis.Redis, settings: Settings, job_id: str, queue_name: str,
            params: dict[str, Any], *, rq_id: str | None = None, at_front: bool = False,
            pipeline: redis.client.Pipeline | None = None, queue: Queue | None = None
            ) -> None:
    """Queue ``workers.jobs.plan(job_id)`` on ``queue_name`` as RQ job ``rq_id`` (default:
    the first attempt's), inside ``pipeline`` when given: the caller's transaction then
    writes the job and its queue entry together. ``queue``: the RQ queue of that name on
    ``r``, when the caller keeps one (a submit: RQ's queue object costs a serializer check
    to make).

    RQ kills the run after :func:`run_allowance` plus ``job_timeout_margin_s``
    and drops it if it waited ``pending_ttl_s`` in the queue (the job's keys
    expire then too). A retry goes to the front (``at_front``): its job has waited already.
    """
    timeout = math.ceil(run_allowance(params) + settings.job_timeout_margin_s)
    if queue is None or queue.name != queue_name:
        queue = Queue(queue_name, connection=r)
    queue.enqueue_call(
        PLAN_FUNC, args=(job_id,), job_id=rq_id or rq_job_id(job_id, 0), timeout=timeout,
        result_ttl=0, failure_ttl=settings.result_ttl_s, ttl=settings.pending_ttl_s,
        at_front=at_front, pipeline=pipeline)


def _requeue(store: JobStore, job_id: str, h: dict[str, Any], rq_id: str,
             fields: dict[str, Any], pipeline: redis.client.Pipeline | None) -> None:
    """Put a job back on the queue it was sent to (``h``: its hash), as RQ job ``rq_id``,
    status ``queued`` plus ``fields``, in one transaction: ``pipeline`` (in MULTI, the
    caller executes it) or one of its own."""
    # Jobs submitted before the queue was recorded can only have been async.
    queue_name = h.get("queue") or store.settings.queue_name
    p = pipeline
    if p is None:
        p = store.r.pipeline()
        p.multi()
    # Queued in the same transaction as the queue entry: a worker that takes it at once
    # sees it queued, and a failure between the two leaves neither.
    store.update_in(p, job_id, status="queued", rq_job=rq_id, **fields)
    # Admitted before: counted as queued again without the checks (and still its key's).
    owner = job_owner(h)
    is_async = queue_name == store.settings.queue_name
    if is_async or owner is not None:
        Admission.readmit(p, store.settings, job_id, int(h.get("n", 0)),
                          float(h["params"]["time_limit_s"]), queued=is_async, owner=owner)
    mark_waiting(p, job_id, time.time())
    enqueue(store.r, store.settings, job_id, queue_name, h["params"], rq_id=rq_id,
            at_front=True, pipeline=p)
    if pipeline is None:
        p.execute()


def retry(store: JobStore, job_id: str, h: dict[str, Any], attempts: int, *,
          pipeline: redis.client.Pipeline | None = None) -> None:
    """Queue a job whose worker died (``h``: its hash, after ``attempts`` attempts) again."""
    _requeue(store, job_id, h, rq_job_id(job_id, attempts),
             {"progress": {}, "lost_worker": h.get("worker", "?")}, pipeline)


def redeliver(store: JobStore, job_id: str, h: dict[str, Any], *,
              pipeline: redis.client.Pipeline | None = None) -> str:
    """Queue again a queued job whose RQ entry a worker took and never started (it died in
    between): the same attempt, under a new RQ id, which is returned."""
    k = int(h.get("redeliveries", 0)) + 1
    rq_id = rq_job_id(job_id, int(h.get("attempts", 0)), k)
    _requeue(store, job_id, h, rq_id, {"redeliveries": k}, pipeline)
    return rq_id



def _queued_view(job_id: str, req: PlanRequest, created_at: float) -> JobView:
    """The view of a job just queued, as written (not read back from Redis)."""
    return JobView(job_id=job_id, status="queued", progress=Progress(), error=None,
                   n_sites=len(req.sites), attempts=0, created_at=created_at)

class PlannerService:
    """One instance per process; holds the Redis client and the queues."""

    def __init__(self, r: redis.Redis, settings: Settings) -> None:
        self.r = r
        self.settings = settings
        self.store = JobStore(r, settings)
        self.queue = Queue(settings.queue_name, connection=r)
        self.sync_queue = Queue(settings.sync_queue_name, connection=r)
        self.admission = Admission(r, settings)
        self.access = Access(r, settings)
        self.sync_slots = SyncSlots(settings.sync_max_concurrent, settings.retry_after_max_s)
        # The asyncio clients of the REST submit path, one set per event loop (a client's
        # connections belong to the loop that opened them; a test client runs its own).
        self._aio: weakref.WeakKeyDictionary[asyncio.AbstractEventLoop, AioClients] = \
            weakref.WeakKeyDictionary()

    def aio(self) -> AioClients:
        """The asyncio clients of the running event loop (made on first use): its Redis
        client, the admission scripts registered on it, its rate limiter."""
        loop = asyncio.get_running_loop()
        found = self._aio.get(loop)
        if found is None:
            ar = connect_async(self.settings)
            found = self._aio[loop] = AioClients(r=ar, scripts=AsyncScripts.on(ar),
                                                 access=AsyncAccess.on(ar))
        return found

    def _store_error(self, exc: BaseException) -> ServiceUnavailableError:
        return store_error(exc, self.settings.retry_after_s)

    # ------------------------------------------------------------ request bodies
    def read_plan(self, body: bytes, *, sync: bool = False) -> PlanRequest:
        """A PlanRequest from its JSON ``body``, counting the sites while streaming so that
        too many are a TooLargeError (413, field ``sites``) before any model is built
        (:mod:`app.service.body`); pydantic's ValidationError for an invalid body. CPU
        bound: the API calls it off its event loop."""
        limit = self.settings.sync_max_sites if sync else self.settings.max_sites
        return parse_plan(body, limit, "a synchronous solve" if sync else "a job")

    # ------------------------------------------------------------ validation
    def validate(self, req: PlanRequest, *, sync: bool = False,
                 caller: Caller | None = None) -> dict[str, Any]:
        """Checks that need settings or registries (and the caller's sites per job);
        returns the job parameters."""
        from dttgf_core.decoders import DECODERS
        from dttgf_core.subsolvers import SUBSOLVERS

        n = len(req.sites)
        limit = self.settings.sync_max_sites if sync else self.settings.max_sites
        if n > limit:
            where = "synchronous solve" if sync else "a job"
            raise TooLargeError(f"sites: {n} sites exceed the limit of {limit} for {where}",
                                field="sites")
        if caller is not None and n > caller.max_sites:
            # A 413 like the service's own limit, not a 429: waiting never makes it fit.
            raise TooLargeError(f"sites: {n} sites exceed the {caller.max_sites} a job of "
                                f"API key {caller.name!r} may have (its max_sites)",
                                field="sites")
        # Host-only parameters, types and the clients' bounds (app/service/limits.py).
        check_client_params("solver", SUBSOLVERS, req.solver, req.solver_params)
        check_client_params("decoder", DECODERS, req.decoder, req.decoder_params)
        tl = req.time_limit_s
        if tl is None:
            tl = self.settings.default_time_limit_s
        if tl > self.settings.max_time_limit_s:
            raise InvalidInputError("time_limit_s", f"{tl} exceeds the maximum of "
                                    f"{self.settings.max_time_limit_s} s")
        try:
            home = req.home_index()
        except ValueError as exc:
            raise InvalidInputError("home", str(exc)) from None
        out: dict[str, Any] = {
            "solver": req.solver, "decoder": req.decoder, "warmup": req.warmup,
            "time_limit_s": tl, "deterministic": req.deterministic, "seed": req.seed,
            "home": home, "solver_params": req.solver_params or {},
            "decoder_params": req.decoder_params or {}, "objective": req.objective}
        if req.vehicles is not None:
            out["vehicles"] = [v.spec() for v in req.vehicles]
            ids = req.site_ids()
            fleet = job_fleet(out, ids, n)  # names vehicles[k].start etc.
            if fleet is not None:
                self.check_feasible(req, fleet, ids)
        return out

    @staticmethod
    def check_feasible(req: PlanRequest, fleet: Fleet, ids: list[Any] | None) -> None:
        """The infeasibilities found without planning (a site out of every start's range,
        more sites than the fleet can take, ...), on the coordinates the worker plans on
        (metres; lat/lon projected), before the job is queued. Raises InvalidInputError
        naming the site by its row and id. The library's check, which runs without numba."""
        from dttgf_core.routing import check_feasible

        try:
            check_feasible(job_coords(req), fleet)
        except InvalidInputError as exc:
            raise name_site(exc, ids) from None

    # ------------------------------------------------------------ jobs
    def authorize(self, authorization: str | None) -> tuple[Caller | None, RateStatus | None]:
        """Who makes a request (None: no key exists) and where its key stands in its rate
        window (:class:`app.service.access.Access`): UnauthorizedError (401) or
        RateLimitedError (429) when it may not."""
        return self.access.authorize(authorization)

    async def authorize_async(self, authorization: str | None
                              ) -> tuple[Caller | None, RateStatus | None]:
        """:meth:`authorize` on the event loop (REST), through :meth:`aio`."""
        return await self.access.authorize_async(authorization, self.aio().access)

    def refused(self, authorization: str | None) -> RateLimitedError | None:
        """The 429 for a key this process saw over its rate while its window is still
        full (no Redis call: :meth:`app.service.access.Access.refused`)."""
        return self.access.refused(authorization)

    def submit(self, req: PlanRequest, *, sync: bool = False,
               caller: Caller | None = None) -> JobView:
        """Validate and queue a job (``sync``: on the synchronous queue, smaller limits).
        The view is the one just written, not read back: one round trip less a submit."""
        with timed_submit():
            params = self.validate(req, sync=sync, caller=caller)
            job_id, _, created_at = self._submit(req, sync=sync, params=params, caller=caller)
        return _queued_view(job_id, req, created_at)

    def submit_job(self, req: PlanRequest, *, caller: Caller | None = None,
                   idempotency_key: str | None = None) -> Submitted:
        """Validate and queue a job for ``caller``. With an ``idempotency_key`` (per API
        key), a retry of the same request returns the first job (``replayed``); the same
        key with another request is an IdempotencyMismatchError (422), and a retry while
        the first is still being submitted an IdempotencyInProgressError (409)."""
        owner = caller.name if caller else None
        with timed_submit():
            params, idem = self._prepare(req, caller, idempotency_key)
            job_id, found, created_at = self._submit(req, sync=False, params=params,
                                                     caller=caller, idempotency=idem)
        if found is None:
            return Submitted(_queued_view(job_id, req, created_at), replayed=False)
        first = _replayed_job(found, idem)
        try:
            return Submitted(self.view(first, owner=owner), replayed=True)
        except JobNotFoundError:
            raise _in_progress() from None

    async def submit_job_async(self, req: PlanRequest, *, caller: Caller | None = None,
                               idempotency_key: str | None = None) -> Submitted:
        """:meth:`submit_job` on the event loop, for REST: the same validation, admission
        script and writes (queued by :meth:`_job_writes`, sent with the admission by the
        loop's asyncio client, §29), the same answers and errors; no thread is woken
        (docs/decisions.md §26).
        Validation runs on the loop, so callers pass small requests only."""
        owner = caller.name if caller else None
        aio = self.aio()
        with timed_submit():
            params, idem_rec = self._prepare(req, caller, idempotency_key)
            job_id = uuid.uuid4().hex
            idem = (idem_rec[0], f"{idem_rec[1]} {job_id}") if idem_rec else None
            # The writes are queued first and sent with the admission, in one script
            # (docs/decisions.md §29). (RQ asks the sync client for the server's version
            # once a process.)
            p, created_at = self._writes_of(req, job_id, params, sync=False, owner=owner)
            found = await self.admission.admit_async(
                aio.scripts, job_id, len(req.sites), float(params["time_limit_s"]),
                caller=caller, idempotency=idem, writes=p)
            if found is None and p.command_stack:
                # Not sendable in the script (store.script_writes): its own transaction.
                try:
                    await within(self.settings.redis_socket_timeout_s,
                                 execute_async(aio.r, p))
                except redis.RedisError as exc:
                    await release_async(aio.r, job_id, owner, idem[0] if idem else None,
                                        self.settings.redis_socket_timeout_s)
                    raise self._store_error(exc) from None
        if found is None:
            return Submitted(_queued_view(job_id, req, created_at), replayed=False)
        first = _replayed_job(found, idem_rec)
        try:
            h = await self.store.get_async(aio.r, first, owner)
        except JobNotFoundError:
            raise _in_progress() from None
        return Submitted(view_of(first, h), replayed=True)

    def _prepare(self, req: PlanRequest, caller: Caller | None, idempotency_key: str | None
                 ) -> tuple[dict[str, Any], tuple[str, str] | None]:
        """A job's parameters (:meth:`validate`) and its idempotency record (its Redis
        key, the request's fingerprint; None without an ``idempotency_key``): the checks
        of a submit that need no Redis."""
        params = self.validate(req, caller=caller)
        idem = None
        if idempotency_key is not None:
            idem = idempotency_record(caller.name if caller else None, idempotency_key, req)
        return params, idem

    def solve_now(self, req: PlanRequest, *, caller: Caller | None = None) -> PlanResult:
        """Plan synchronously: submit to the sync queue and wait for the result.

        The wait allows the job's :func:`run_allowance` plus ``sync_wait_margin_s`` (a
        worker busy with another job, kernel loading); past it the job is
        cancelled and ServiceUnavailableError raised.
        """
        params = self.validate(req, sync=True, caller=caller)
        wait_s = run_allowance(params) + self.settings.sync_wait_margin_s
        owner = caller.name if caller else None
        # A slot of this process's sync_max_concurrent, or a 503 at once (SyncBusyError).
        with self.sync_slots.hold(wait_s):
            job_id, _, _ = self._submit(req, sync=True, params=params, caller=caller)
            return self.wait(job_id, wait_s, owner=owner)

    def _submit(self, req: PlanRequest, *, sync: bool, params: dict[str, Any],
                caller: Caller | None = None, idempotency: tuple[str, str] | None = None
                ) -> tuple[str, str | None, float]:
        """Admit and queue a validated request. Returns (job id, None, its created_at), or,
        when the ``idempotency`` record (its Redis key, its value) exists already, (the id
        that was not used, the record's value, 0.0) with nothing written."""
        job_id = uuid.uuid4().hex
        owner = caller.name if caller else None
        idem = (idempotency[0], f"{idempotency[1]} {job_id}") if idempotency else None
        p, now = self._writes_of(req, job_id, params, sync=sync, owner=owner)
        if not sync or caller is not None:
            # The queue cap and the key's quotas (app/service/admission.py): 503 or 429
            # with Retry-After; a synchronous job counts for its key only. The writes go
            # in the admission's script when they can (docs/decisions.md §29).
            found = self.admission.admit(job_id, len(req.sites), float(params["time_limit_s"]),
                                         queued=not sync, caller=caller, idempotency=idem,
                                         writes=p)
            if found is not None:
                return job_id, found, 0.0
        if not p.command_stack:
            return job_id, None, now
        try:
            p.execute()
        except redis.RedisError as exc:
            if not sync or caller is not None:
                self.admission.release(job_id, owner, idem[0] if idem else None)
            raise self._store_error(exc) from None
        return job_id, None, now

    def _writes_of(self, req: PlanRequest, job_id: str, params: dict[str, Any], *,
                   sync: bool, owner: str | None) -> tuple[redis.client.Pipeline, float]:
        """:meth:`_job_writes`, a 503 when Redis fails meanwhile (RQ asks the server's
        version once a process): nothing was admitted or written yet."""
        try:
            return self._job_writes(req, job_id, params, sync=sync, owner=owner)
        except redis.RedisError as exc:
            raise self._store_error(exc) from None

    def _job_writes(self, req: PlanRequest, job_id: str, params: dict[str, Any], *,
                    sync: bool, owner: str | None) -> tuple[redis.client.Pipeline, float]:
        """A pipeline of the sync client, in MULTI and not executed, holding every write of
        a new admitted job (its sites, its hash, the jobs indexes, the reapers' mark, its
        RQ job and queue entry), and its created_at. One transaction: a submit that fails
        leaves no job without its queue entry. Both submits hand it to the admission,
        which runs its commands in the admission script once the job is admitted
        (docs/decisions.md §29); one the script cannot run is executed after it
        (:meth:`_submit`; the event loop's submit: :func:`execute_async`)."""
        coords = stored_coords(req)
        extras = site_arrays([s.alt_m for s in req.sites], [s.hold_s for s in req.sites])
        ids = req.site_ids()
        now = time.time()
        ttl = self.settings.pending_ttl_s
        queue = self.sync_queue if sync else self.queue
        indexes = [jobs_key()] if owner is None else [jobs_key(), jobs_key(owner)]
        fields: dict[FieldT, EncodableT] = {
            "status": "queued", "created_at": str(now), "n": str(len(req.sites)),
            "kind": req.kind, "attempts": "0", "queue": queue.name,
            "rq_job": rq_job_id(job_id, 0),
            "params": _json(params), "ids": _json(ids), "progress": _json({})}
        if owner is not None:
            fields["owner"] = owner
        p = self.r.pipeline()
        # MULTI now: RQ's enqueue into a given pipeline opens the transaction itself
        # unless the caller has, which it may not do after commands are queued.
        p.multi()
        p.set(sites_key(job_id), codec.pack(coords=coords, **extras), ex=ttl)
        p.hset(job_key(job_id), mapping=fields)
        p.expire(job_key(job_id), ttl)
        # The jobs indexes (GET /v1/jobs: the service's and the key's), in the same
        # transaction as the hash; members older than any job can live are trimmed
        # here, expired ones while listing.
        for index in indexes:
            p.zadd(index, {job_id: now})
            p.zremrangebyscore(index, "-inf", f"({now - self.max_job_age_s()!r}")
        mark_waiting(p, job_id, now)
        # In the same MULTI: a submit that fails leaves no job without its queue entry
        # (found by the soak: Redis stopping between the two left one queued forever).
        enqueue(self.r, self.settings, job_id, queue.name, params, pipeline=p, queue=queue)
        return p, now

    def max_job_age_s(self) -> float:
        """The longest a job's hash lives after its submit: queued and running under
        ``pending_ttl_s``, then ``result_ttl_s`` from its end."""
        return float(self.settings.pending_ttl_s + self.settings.result_ttl_s)

    def list_jobs(self, limit: int = 20, cursor: str | None = None, *,
                  owner: str | None = None) -> JobList:
        """Recent jobs, newest first, ``limit`` (1..100) a page; ``cursor``: the
        ``next_cursor`` of the previous page (opaque; malformed: InvalidInputError naming
        ``cursor``). ``owner``: only that API key's jobs (None: every job, open mode)."""
        try:
            return list_jobs(self.r, jobs_key(owner), limit, cursor)
        except redis.RedisError as exc:
            raise self._store_error(exc) from None

    def best(self, job_id: str, *, owner: str | None = None) -> BestTour:
        """The best tour so far: the result's once the job has one, else the one its
        worker published last (BestTourNotReadyError, 409, before the first).

        Here and below, ``owner`` is the caller's API key name: another key's job is not
        found (404); None (no key exists): any job."""
        h = self.store.get(job_id, owner)
        try:
            raw = self.r.hgetall(best_key(job_id))
        except redis.RedisError as exc:
            raise self._store_error(exc) from None
        best = {as_text(k): v for k, v in raw.items()}
        version = int(as_text(best["version"])) if "version" in best else 0
        res = h.get("result")
        if h["status"] in TERMINAL and res is not None:
            return BestTour(job_id=job_id, status=h["status"], version=version or 1,
                            stage="done", length_m=res["length_m"],
                            tour_indices=res["tour_indices"])
        if "tour" not in best:
            raise BestTourNotReadyError(job_id, h["status"])
        tour = codec.unpack(as_bytes(best["tour"]))["tour"]
        return BestTour(job_id=job_id, status=h["status"], version=version,
                        stage=as_text(best["stage"]) or None,
                        length_m=float(as_text(best["length"])),
                        tour_indices=tour.tolist())

    def parse_sites(self, body: bytes, fmt: SiteFormat = "auto",
                    content_type: str | None = None) -> ParsedSites:
        """A site file read as a job would read it (:mod:`app.service.sites`)."""
        check_media_type(content_type)
        return parse_upload(body, fmt, max_sites=self.settings.max_sites)

    def view(self, job_id: str, *, owner: str | None = None) -> JobView:
        return view_of(job_id, self.store.get(job_id, owner))

    def job_sites(self, job_id: str, *, owner: str | None = None) -> JobSites:
        """The sites a job plans, as it stores them (for a client that did not submit it,
        e.g. the console drawing a running job opened from the list)."""
        h = self.store.get(job_id, owner)
        try:
            blob = self.r.get(sites_key(job_id))
        except redis.RedisError as exc:
            raise ServiceUnavailableError(f"redis: {exc}") from None
        if blob is None:
            raise JobLostError(job_id)
        coords = codec.unpack(as_bytes(blob))["coords"]
        return JobSites(job_id=job_id, kind=h["kind"], n_sites=int(coords.shape[0]),
                        ids=h.get("ids"), coordinates=coords.tolist())

    def cancel(self, job_id: str, *, owner: str | None = None) -> JobView:
        """A queued job never runs; a running one stops within about a second."""
        h = self.store.get(job_id, owner)
        status = h["status"]
        try:
            if status == "queued":
                # Mark first: a worker that dequeues it meanwhile sees "cancelled".
                self.store.finish(job_id, "cancelled", owner=job_owner(h),
                                  error={"type": "cancelled", "message": "cancelled while queued"})
                from rq.job import Job

                with contextlib.suppress(Exception):
                    Job.fetch(h.get("rq_job") or job_id, connection=self.r).cancel()
            elif status == "running":
                self.r.set(cancel_key(job_id), b"1", ex=self.settings.pending_ttl_s)
        except redis.RedisError as exc:
            raise self._store_error(exc) from None
        return self.view(job_id, owner=owner)

    def result(self, job_id: str, *, route: int | None = None,
               owner: str | None = None) -> PlanResult:
        """The JSON result (``route`` is refused: it selects a route of a file)."""
        if route is not None:
            raise InvalidInputError("route", "selects the route of an exported file; "
                                    "give format too")
        return self._result(job_id, self.store.get(job_id, owner))

    @staticmethod
    def _result(job_id: str, h: dict[str, Any]) -> PlanResult:
        res = h.get("result")
        if h["status"] not in TERMINAL or res is None:
            err = h.get("error")
            raise ResultNotReadyError(job_id, h["status"], err["message"] if err else None)
        return PlanResult(**res)

    def result_file(self, job_id: str, fmt: str, route: int | None = None, *,
                    owner: str | None = None) -> Export:
        """The result as a file (:data:`dttgf_core.export.FORMATS`), from the
        exporters (:func:`dttgf_core.export.export`): one route (``route``: its index in
        the result's routes) or all; a mission format with several routes is a zip."""
        from dttgf_core.export import export

        h = self.store.get(job_id, owner)
        res = self._result(job_id, h)
        try:
            blob = self.r.get(sites_key(job_id))
        except redis.RedisError as exc:
            raise self._store_error(exc) from None
        if blob is None:
            raise JobLostError(job_id)
        arrays = codec.unpack(as_bytes(blob))
        ids = h.get("ids")
        fleet = job_fleet(h["params"], ids, int(arrays["coords"].shape[0]))
        plan = plan_for_export(res.routes, fleet, tour=res.tour_indices,
                               tour_length=res.length_m)
        out = export(fmt, plan, site_table(arrays, h["kind"], ids), route=route,
                     name=f"dttgf-{job_id}")
        # Vehicle ids are the client's text: the name must be safe in a header.
        return dataclasses.replace(out, filename=_UNSAFE.sub("_", out.filename) or "plan")

    def wait(self, job_id: str, timeout_s: float, *, owner: str | None = None) -> PlanResult:
        """Block until the job is terminal (synchronous solve)."""
        deadline = time.monotonic() + timeout_s
        delay = 0.01
        while True:
            view = self.view(job_id, owner=owner)
            if view.status in TERMINAL:
                return self.result(job_id, owner=owner)
            if time.monotonic() > deadline:
                self.cancel(job_id, owner=owner)
                raise ServiceUnavailableError(
                    f"no worker finished job {job_id} within {timeout_s:.0f} s "
                    f"(status {view.status}); it was cancelled",
                    retry_after_s=self.settings.retry_after_s)
            time.sleep(delay)
            delay = min(0.1, delay * 1.5)

    # ------------------------------------------------------------ service info
    def ready(self) -> dict[str, Any]:
        # One round trip, not four: under a flood of large bodies the parsing threads hold
        # the GIL for long stretches (pydantic-core validates a whole site list without
        # releasing it), and each return from a Redis call waits for it again (BENCHMARKS.md,
        # "Issue 18: /readyz behind a flood of large jobs").
        try:
            p = self.r.pipeline(transaction=False)
            queue_workers_alive(p)
            p.scard(RUNNING)
            p.llen(self.queue.key)
            p.llen(self.sync_queue.key)
            workers, running, queued_async, queued_sync = p.execute()
            queued = int(queued_async) + int(queued_sync)
        except redis.RedisError as exc:
            raise self._store_error(exc) from None
        if not workers:
            raise ServiceUnavailableError("no worker is alive",
                                          retry_after_s=self.settings.retry_after_s)
        # A count, never the names: they carry hostnames and PIDs (§22).
        return {"redis": "ok", "workers": len(workers), "queued": queued, "running": running}


@dataclasses.dataclass(frozen=True)
class Submitted:
    """A submit's answer: the job, and whether it is the first job of a retried request
    (its Idempotency-Key seen before)."""

    view: JobView
    replayed: bool


@dataclasses.dataclass(frozen=True)
class AioClients:
    """The asyncio side of a :class:`PlannerService` on one event loop."""

    r: aioredis.Redis
    scripts: AsyncScripts  # the admission scripts (app/service/admission.py) on ``r``
    access: AsyncAccess


def view_of(job_id: str, h: dict[str, Any]) -> JobView:
    """The view of a job from its decoded hash (:meth:`JobStore.get`)."""
    err = h.get("error")
    return JobView(
        job_id=job_id, status=h["status"], progress=Progress(**(h.get("progress") or {})),
        error=ErrorInfo(**err) if err else None, n_sites=int(h.get("n", 0)),
        attempts=int(h.get("attempts", 0)),
        created_at=_float(h.get("created_at")), started_at=_float(h.get("started_at")),
        finished_at=_float(h.get("finished_at")))


def _replayed_job(found: str, idem: tuple[str, str] | None) -> str:
    """The job id of an idempotency record's value ``found`` (\"<fingerprint> <job id>\"),
    or IdempotencyMismatchError when it was written for another request."""
    fingerprint, _, first = found.partition(" ")
    if idem is None or fingerprint != idem[1]:
        raise IdempotencyMismatchError(
            IDEMPOTENCY_FIELD, "was used with a different request; send a new key for "
            "a new job")
    return first


def _in_progress() -> IdempotencyInProgressError:
    # The record is written with the admission, the job's hash a moment later.
    return IdempotencyInProgressError(
        "the first request with this Idempotency-Key is still being submitted; "
        "retry in a second to get its job")


# How the service names the idempotency key in errors (REST header, gRPC field).
IDEMPOTENCY_FIELD = "Idempotency-Key"
MAX_IDEMPOTENCY_KEY = 255


def idempotency_record(owner: str | None, key: str, req: PlanRequest) -> tuple[str, str]:
    """(the Redis key of an Idempotency-Key's record, the request's fingerprint).

    The fingerprint is the sha256 of the validated request's canonical JSON, not of the
    bytes sent: a retry over gRPC of a REST request, or with its fields in another order,
    is the same request. A key is 1 to 255 visible ASCII characters (the draft's
    sf-string; its quotes are optional here)."""
    if len(key) >= 2 and key[0] == key[-1] == '"':
        key = key[1:-1]
    if not 0 < len(key) <= MAX_IDEMPOTENCY_KEY or not key.isascii() or not key.isprintable():
        raise InvalidInputError(IDEMPOTENCY_FIELD, f"1 to {MAX_IDEMPOTENCY_KEY} visible ASCII "
                                "characters (a UUID is a good one)")
    digest = hashlib.sha256(key.encode()).hexdigest()
    fingerprint = hashlib.sha256(req.model_dump_json().encode()).hexdigest()
    return idempotency_key(owner, digest), fingerprint


def catalog() -> Catalog:
    """Every registered solver and decoder with its parameters and defaults."""
    from dttgf_core.decoders import DECODERS
    from dttgf_core.params import describe_params
    from dttgf_core.subsolvers import SUBSOLVERS

    def infos(reg: Registry[Any], default_kind: str) -> list[SolverInfo]:
        out = []
        for name in reg.names():
            cls = reg.params_class(name)
            params = describe_params(cls) if cls else {}
            # Host-only parameters are refused from clients, so not listed to them.
            hidden = host_only_params(cls)
            out.append(SolverInfo(name=name, kind=reg.kind(name) or default_kind,
                                  params={k: v for k, v in params.items() if k not in hidden},
                                  maxima=client_maxima(cls), stops=reg.stops(name)))
        return out

    return Catalog(solvers=infos(SUBSOLVERS, "unknown"), decoders=infos(DECODERS, "decoder"))


def stored_coords(req: PlanRequest) -> np.ndarray:
    """float64 (n, 2): (lat, lon) degrees or (x, y) metres, as the job stores them."""
    if req.kind == "geo":
        return np.array([(s.lat, s.lon) for s in req.sites], dtype=np.float64)
    return np.array([(s.x, s.y) for s in req.sites], dtype=np.float64)


def job_coords(req: PlanRequest) -> np.ndarray:
    """float64 (n, 2) metres, as the worker plans on them (lat/lon projected)."""
    raw = stored_coords(req)
    if req.kind != "geo":
        return raw
    from dttgf_core import geo

    return geo.project(raw[:, 0], raw[:, 1])


def _json(v: Any) -> str:
    return json.dumps(v)


def _float(v: str | None) -> float | None:
    return float(v) if v not in (None, "", "None") else None
