"""Admission control: the cap on queued jobs and queued work (docs/decisions.md §19).

A submit is admitted only while the queue holds fewer than ``max_queued_jobs`` jobs and
its work (the sum over queued jobs of n_sites × time_limit_s, in site-seconds) plus the
new job's stays within ``max_queued_work``; past either it is refused with
:class:`~app.service.errors.QueueFullError` (503 + Retry-After) and nothing is written.
An empty queue takes any job, so no valid job is refused for ever.

**Why it cannot drift.** The queued jobs are a hash (job id -> ``"n tl"``) beside a
sorted set (job id -> when its queued TTL ends), and their totals (count, sites, time
limits, work) a third hash, all under :func:`app.service.store.queued_keys`. Every change
of membership is one Lua step that changes the totals with it: admitting (which first
drops the members whose TTL ended: RQ dropped those jobs, ``ttl=pending_ttl_s``) and
releasing (``RELEASE_QUEUED_LUA``: a job starts, :meth:`JobStore.start`, or ends for any
reason, :meth:`JobStore.finish`, in the same transaction as that change of status). So a
decrement cannot be missed, and a submit reads the totals in O(1) instead of summing the
members (docs/decisions.md §23). A count that disagrees with the sizes hash's ``HLEN``
(a member changed outside these scripts) makes the script sum the members again, once.
A worker's retry of a lost job puts it back (``force``: it was admitted before).

Synchronous solves are not counted here: each API process bounds its own
(``sync_max_concurrent``, :class:`SyncSlots`).

**Per-key quotas** (§22) are counted in the same script, from members too: a key's
queued or running jobs (a sorted set, score: when the job's hash would expire) and its
queued jobs' sizes (:func:`~app.service.store.owner_keys`). Over ``max_jobs`` or
``max_work`` the submit is a 429 (:class:`~app.service.errors.QuotaExceededError`). A
job leaves its key's queued sizes when it starts and its key's set when it ends
(:meth:`JobStore.finish`, every end). The same script claims a submit's
Idempotency-Key record, so the claim and the admission are one atomic step.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import threading
import time
from collections.abc import Iterator
from typing import Any, cast

import redis
import redis.asyncio as aioredis
from redis.commands.core import AsyncScript
from redis.typing import EncodableT, KeyT

from app.core.config import Settings
from app.service.access import Caller
from app.service.errors import QueueFullError, QuotaExceededError, SyncBusyError, store_error
from app.service.metrics import limit_hit
from app.service.store import (
    QUEUED_TOTALS_LUA,
    as_text,
    owner_keys,
    queue_workers_alive,
    queued_keys,
    release_active,
    release_active_async,
    script_writes,
    within,
    workers_alive,
)

# KEYS: the queued set (score: deadline), the sizes hash, the totals hash (queued_keys());
# the key's queued-or-running set (score: deadline) and its queued sizes hash; the
# idempotency record.
# ARGV: 1 now, 2 job id, 3 n, 4 time limit, 5 deadline, 6 max jobs, 7 max work,
# 8 force ("1": no check), 9 queued ("1": counts in the service's queue, an async job),
# 10 owner ("1": counts for the key), 11 key max jobs, 12 key max work,
# 13 idempotency record ("": none), 14 its TTL in seconds.
# Returns {admitted (0/1; 2: the idempotency record exists, nothing done), reason, count,
# work, sum_n, sum_tl, key jobs, key queued count, key work, key sum_n, key sum_tl, record}.
# The service's totals are kept (O(1), QUEUED_TOTALS_LUA); a key's are summed from its
# own members, which its max_jobs bounds.
_ADMITTED = "return out(1, 'ok')\n"
_ADMIT = QUEUED_TOTALS_LUA + """
if ARGV[13] ~= '' then
  local old = redis.call('GET', KEYS[6])
  if old then return {2, 'replay', '0', '0', '0', '0', '0', '0', '0', '0', '0', old} end
end
local now = tonumber(ARGV[1])
local function sweep(zset, sizes)
  local expired = redis.call('ZRANGEBYSCORE', zset, '-inf', now)
  for _, id in ipairs(expired) do redis.call('HDEL', sizes, id) end
  if #expired > 0 then redis.call('ZREMRANGEBYSCORE', zset, '-inf', now) end
end
local function sums(sizes)
  local count, work, sum_n, sum_tl = 0, 0, 0, 0
  for _, v in ipairs(redis.call('HVALS', sizes)) do
    local a, b = string.match(v, '(%S+) (%S+)')
    a = tonumber(a)
    b = tonumber(b)
    count = count + 1
    work = work + a * b
    sum_n = sum_n + a
    sum_tl = sum_tl + b
  end
  return {count, work, sum_n, sum_tl}
end
local queued = ARGV[9] == '1'
local owned = ARGV[10] == '1'
local n = tonumber(ARGV[3])
local tl = tonumber(ARGV[4])
local t = nil
local g = {0, 0, 0, 0}
local k = {0, 0, 0, 0}
local kjobs = 0
if queued then
  t = totals()
  for _, id in ipairs(redis.call('ZRANGEBYSCORE', KEYS[1], '-inf', now)) do drop(t, id) end
  t = save(t)
  g = {t[1], t[4], t[2], t[3]}
end
if owned then
  sweep(KEYS[4], KEYS[5])
  kjobs = redis.call('ZCARD', KEYS[4])
  k = sums(KEYS[5])
end
local function f(x) return string.format('%.17g', x) end
local function out(ok, why)
  return {ok, why, tostring(g[1]), f(g[2]), f(g[3]), f(g[4]),
          tostring(kjobs), tostring(k[1]), f(k[2]), f(k[3]), f(k[4]), ''}
end
if ARGV[8] ~= '1' then
  -- The key's own limits first: over them, the key is told (429), not the service full.
  if owned then
    if kjobs + 1 > tonumber(ARGV[11]) then return out(0, 'key_jobs') end
    if queued and k[1] > 0 and k[2] + n * tl > tonumber(ARGV[12]) then
      return out(0, 'key_work')
    end
  end
  if queued then
    if g[1] + 1 > tonumber(ARGV[6]) then return out(0, 'jobs') end
    if g[1] > 0 and g[2] + n * tl > tonumber(ARGV[7]) then return out(0, 'work') end
  end
end
local size = ARGV[3] .. ' ' .. ARGV[4]
if queued then
  -- A retried job admitted again (force) replaces its own entry in the totals.
  if redis.call('HEXISTS', KEYS[2], ARGV[2]) == 1 then drop(t, ARGV[2]) end
  redis.call('ZADD', KEYS[1], ARGV[5], ARGV[2])
  redis.call('HSET', KEYS[2], ARGV[2], size)
  save({t[1] + 1, t[2] + n, t[3] + tl, t[4] + n * tl})
end
if owned then
  -- NX: a retried job keeps the deadline of its first admission.
  redis.call('ZADD', KEYS[4], 'NX', ARGV[5], ARGV[2])
  if queued then redis.call('HSET', KEYS[5], ARGV[2], size) end
end
if ARGV[13] ~= '' then redis.call('SET', KEYS[6], ARGV[13], 'EX', ARGV[14]) end
""" + _ADMITTED

# The admission and a new job's writes in one script (docs/decisions.md §29): _ADMIT, and
# once admitted the commands of the job's transaction (app/service/store.py:
# script_writes), each on a key of its own declared in KEYS[7..]. ARGV[15]: how many
# commands; then for each: its name, the number of its arguments after the key, those.
_ADMIT_WRITE = _ADMIT.removesuffix(_ADMITTED) + """
local a = 16
for c = 1, tonumber(ARGV[15]) do
  local m = tonumber(ARGV[a + 1])
  local cmd = {ARGV[a], KEYS[6 + c]}
  for j = 1, m do cmd[j + 2] = ARGV[a + 1 + j] end
  redis.call(unpack(cmd))
  a = a + 2 + m
end
""" + _ADMITTED

# How long the live-worker count used by Retry-After estimates is reused (a Redis call
# per refused submit would add to a flood of refusals).
WORKERS_CACHE_S = 5.0


def idempotency_ttl(s: Settings) -> int:
    """How long an idempotency record lives: ``idempotency_ttl_s``, but never longer than
    the shortest life of a job's hash (its queued TTL, or its result's), so a record never
    names a job that expired (a retry would then wait on it for ever)."""
    return min(s.idempotency_ttl_s, s.pending_ttl_s, s.result_ttl_s)


def _admit_call(s: Settings, job_id: str, n_sites: int, time_limit_s: float, *,
                force: bool, queued: bool, caller: Caller | None, owner: str | None,
                idempotency: tuple[str, str] | None) -> tuple[list[str], list[str]]:
    """The KEYS and ARGV of one call of the admission script (:data:`_ADMIT`)."""
    now = time.time()
    owner = caller.name if caller is not None else owner
    active, sizes = owner_keys(owner) if owner is not None else ("", "")
    idem_key, idem_value = idempotency or ("", "")
    keys = [*queued_keys(), active or "-", sizes or "-", idem_key or "-"]
    args = [repr(now), job_id, str(int(n_sites)), repr(float(time_limit_s)),
            repr(now + s.pending_ttl_s), str(s.max_queued_jobs),
            repr(float(s.queued_work_limit())), "1" if force else "0",
            "1" if queued else "0", "1" if owner is not None else "0",
            str(caller.max_jobs if caller else 0),
            repr(float(caller.max_work if caller else 0)),
            idem_value, str(idempotency_ttl(s))]
    return keys, args


def _with_writes(keys: list[str], args: list[str], writes: redis.client.Pipeline | None
                 ) -> tuple[list[KeyT], list[EncodableT], bool]:
    """The KEYS and ARGV of an admission call with the commands of ``writes`` appended for
    :data:`_ADMIT_WRITE`, and whether they were (``writes`` is then emptied: the script
    sends them); else :data:`_ADMIT`'s own."""
    tail = script_writes(writes) if writes is not None else None
    if tail is None or writes is None:
        return list(keys), list(args), False
    writes.reset()
    return [*keys, *tail[0]], [*args, *tail[1]], True


class Admission:
    """The queue cap of one service process (see the module doc)."""

    def __init__(self, r: redis.Redis, settings: Settings) -> None:
        self.r = r
        self.settings = settings
        self._admit = r.register_script(_ADMIT)
        self._admit_write = r.register_script(_ADMIT_WRITE)
        self._workers: tuple[float, int] = (-math.inf, 0)

    def admit(self, job_id: str, n_sites: int, time_limit_s: float, *,
              force: bool = False, queued: bool = True, caller: Caller | None = None,
              owner: str | None = None, idempotency: tuple[str, str] | None = None,
              writes: redis.client.Pipeline | None = None) -> str | None:
        """Count ``job_id``, or raise (nothing written): QuotaExceededError (429) when its
        key (``caller``) holds ``max_jobs`` queued or running jobs or ``max_work`` of
        queued work, QueueFullError (503) when the service's queue is full. ``queued``:
        an async job, counted in the service's queue (a synchronous one counts for its
        key only). ``force``: count it without the checks (a retried job, of ``owner``).
        ``idempotency``: (the record's Redis key, its value), written with the job's
        admission; when the record exists already nothing is done and its value is
        returned (else None).

        ``writes``: the new job's transaction (a pipeline in MULTI, not executed). When its
        commands allow it (:func:`~app.service.store.script_writes`) they run in the same
        script once the job is admitted, one round trip for both, and ``writes`` is
        emptied; else it is left for the caller to execute (docs/decisions.md §29). A
        failure of that script releases the job (:meth:`release`) before the 503."""
        s = self.settings
        keys, args = _admit_call(s, job_id, n_sites, time_limit_s, force=force, queued=queued,
                                 caller=caller, owner=owner, idempotency=idempotency)
        call_keys, call_args, sent = _with_writes(keys, args, writes)
        script = self._admit_write if sent else self._admit
        try:
            res = script(keys=call_keys, args=call_args)
        except redis.RedisError as exc:
            if sent:
                self.release(job_id, caller.name if caller is not None else owner,
                             idempotency[0] if idempotency else None)
            raise store_error(exc, s.retry_after_s) from None
        return self._answer(res, n_sites, time_limit_s, caller)

    async def admit_async(self, scripts: AsyncScripts, job_id: str, n_sites: int,
                          time_limit_s: float, *, caller: Caller | None = None,
                          idempotency: tuple[str, str] | None = None,
                          writes: redis.client.Pipeline | None = None) -> str | None:
        """:meth:`admit` of a new async job on an event loop: the same scripts, called
        through ``scripts`` (registered on the loop's asyncio client), the same answers
        (docs/decisions.md §26), and ``writes`` sent with the admission as :meth:`admit`
        sends them (§29)."""
        s = self.settings
        keys, args = _admit_call(s, job_id, n_sites, time_limit_s, force=False, queued=True,
                                 caller=caller, owner=None, idempotency=idempotency)
        call_keys, call_args, sent = _with_writes(keys, args, writes)
        script = scripts.admit_write if sent else scripts.admit
        ar = cast(aioredis.Redis, script.registered_client)
        try:
            res = await within(s.redis_socket_timeout_s,
                               script(keys=call_keys, args=call_args))
            if int(res[0]) == 0:
                # A refusal's Retry-After counts the live workers: fresh, without blocking.
                await self.live_workers_async(ar)
        except redis.RedisError as exc:
            if sent:
                await release_async(ar, job_id, caller.name if caller is not None else None,
                                    idempotency[0] if idempotency else None,
                                    s.redis_socket_timeout_s)
            raise store_error(exc, s.retry_after_s) from None
        return self._answer(res, n_sites, time_limit_s, caller)

    def _answer(self, res: list[Any], n_sites: int, time_limit_s: float,
                caller: Caller | None) -> str | None:
        """What a reply of :data:`_ADMIT` means: None (admitted), the idempotency record's
        value (it existed), or the refusal raised (see :meth:`admit`)."""
        s = self.settings
        ok, why = int(res[0]), as_text(res[1])
        if ok == 1:
            return None
        if ok == 2:
            return as_text(res[11])
        c, w, sn, st = int(res[2]), float(res[3]), float(res[4]), float(res[5])
        kj, kc, kw, ksn, kst = (int(res[6]), int(res[7]), float(res[8]), float(res[9]),
                                float(res[10]))
        job_work = n_sites * time_limit_s
        limit_hit({"key_jobs": "key_jobs", "key_work": "key_work",
                   "jobs": "queued_jobs"}.get(why, "queued_work"))
        if why == "key_jobs" and caller is not None:
            # A place frees when one of its jobs ends: about a queued one's time limit
            # (this job's, when none of its jobs is queued), over the live workers.
            mean_tl = kst / kc if kc else time_limit_s
            wait = min(s.retry_after_max_s, max(1.0, mean_tl / max(1, self.live_workers())))
            raise QuotaExceededError(
                f"API key {caller.name!r} has {kj} jobs queued or running, the most it may "
                f"(max_jobs {caller.max_jobs}); retry in about {math.ceil(wait)} s",
                retry_after_s=wait)
        if why == "key_work" and caller is not None:
            excess = kw + job_work - caller.max_work
            wait = self._pace(excess, kc, ksn)
            raise QuotaExceededError(
                f"API key {caller.name!r} has {kw:.3g} site-seconds of queued work (sites * "
                f"time_limit_s); with this job's {job_work:.3g} that exceeds its "
                f"{caller.max_work:.3g} (max_work); retry in about {math.ceil(wait)} s, "
                "or send a smaller job", retry_after_s=wait)
        wait = self.estimate_wait(why, c, w, sn, st, job_work)
        if why == "jobs":
            msg = (f"the job queue is full: {c} jobs are queued, the most this server "
                   f"queues (DTTGF_MAX_QUEUED_JOBS); retry in about {math.ceil(wait)} s")
        else:
            msg = (f"the job queue is full: its {w:.3g} site-seconds of queued work (sites * "
                   f"time_limit_s) and this job's {job_work:.3g} exceed the "
                   f"{s.queued_work_limit():.3g} this server queues (DTTGF_MAX_QUEUED_WORK); "
                   f"retry in about {math.ceil(wait)} s, or send a smaller job")
        raise QueueFullError(msg, retry_after_s=wait)

    @staticmethod
    def readmit(p: redis.client.Pipeline, settings: Settings, job_id: str, n_sites: int,
                time_limit_s: float, *, queued: bool, owner: str | None) -> None:
        """Count ``job_id`` again without the checks, inside pipeline ``p``: a job that was
        admitted once and is queued again (its worker died), in the service's queue
        (``queued``: an async job) and still its key's (``owner``)."""
        keys, args = _admit_call(settings, job_id, n_sites, time_limit_s, force=True,
                                 queued=queued, caller=None, owner=owner, idempotency=None)
        p.register_script(_ADMIT)(keys=keys, args=args, client=p)

    def release(self, job_id: str, owner: str | None = None,
                idempotency_key: str | None = None) -> None:
        """Stop counting ``job_id`` (its submit failed after it was admitted), and drop the
        idempotency record written with it, so that a retry submits again."""
        with contextlib.suppress(redis.RedisError):
            p = self.r.pipeline()
            release_active(p, job_id, owner)
            if idempotency_key:
                p.delete(idempotency_key)
            p.execute()

    def live_workers(self) -> int:
        at, n = self._workers
        now = time.monotonic()
        if now - at > WORKERS_CACHE_S:
            try:
                n = len(workers_alive(self.r))
            except redis.RedisError:
                n = 0
            self._workers = (now, n)
        return n

    async def live_workers_async(self, ar: aioredis.Redis) -> int:
        """:meth:`live_workers` through the asyncio client ``ar`` (the same cache)."""
        at, n = self._workers
        now = time.monotonic()
        if now - at > WORKERS_CACHE_S:
            try:
                p = ar.pipeline(transaction=False)
                queue_workers_alive(p)
                n = len((await within(self.settings.redis_socket_timeout_s, p.execute()))[0])
            except redis.RedisError:
                n = 0
            self._workers = (now, n)
        return n

    def estimate_wait(self, why: str, count: int, work: float, sum_n: float, sum_tl: float,
                      job_work: float) -> float:
        """Seconds until the job would be admitted, roughly: queued jobs start as the live
        workers finish, each after about its time limit. A full count frees a place when
        one queued job starts (the mean queued time limit over the workers); too much work
        waits until the excess has started, at the workers' pace of site-seconds (their
        count times the mean queued job's sites, each second). Clamped to 1 s ..
        ``retry_after_max_s``; no live worker: the maximum."""
        s = self.settings
        workers = self.live_workers()
        if workers == 0 or count == 0:
            return s.retry_after_max_s
        if why == "jobs":
            need = count + 1 - s.max_queued_jobs
            wait = need * (sum_tl / count) / workers
            return min(s.retry_after_max_s, max(1.0, wait))
        return self._pace(work + job_work - s.queued_work_limit(), count, sum_n)

    def _pace(self, excess: float, count: int, sum_n: float) -> float:
        """Seconds until ``excess`` site-seconds of queued work have started, at the live
        workers' pace (their count times the mean queued job's sites, each second)."""
        s = self.settings
        workers = self.live_workers()
        if workers == 0 or count == 0 or sum_n <= 0:
            return s.retry_after_max_s
        return min(s.retry_after_max_s, max(1.0, excess / (workers * (sum_n / count))))


@dataclasses.dataclass(frozen=True)
class AsyncScripts:
    """The admission scripts registered on one asyncio client: :data:`_ADMIT`, and
    :data:`_ADMIT_WRITE` (admission and a new job's writes, docs/decisions.md §29)."""

    admit: AsyncScript
    admit_write: AsyncScript

    @classmethod
    def on(cls, ar: aioredis.Redis) -> AsyncScripts:
        return cls(admit=ar.register_script(_ADMIT),
                   admit_write=ar.register_script(_ADMIT_WRITE))


async def release_async(ar: aioredis.Redis, job_id: str, owner: str | None,
                        idempotency_key: str | None, timeout_s: float) -> None:
    """:meth:`Admission.release` through the asyncio client ``ar``."""
    with contextlib.suppress(redis.RedisError):
        p = ar.pipeline()
        await release_active_async(p, job_id, owner)
        if idempotency_key:
            p.delete(idempotency_key)
        await within(timeout_s, p.execute())


class SyncSlots:
    """At most ``size`` synchronous solves waiting at once in this process; the next is
    refused at once (SyncBusyError, Retry-After: when the first held solve's wait ends)."""

    def __init__(self, size: int, retry_after_max_s: float) -> None:
        self.size = size
        self.retry_after_max_s = retry_after_max_s
        self._lock = threading.Lock()
        self._ends: dict[int, float] = {}
        self._next = 0

    @contextlib.contextmanager
    def hold(self, wait_s: float) -> Iterator[None]:
        """One slot for a solve that waits at most ``wait_s`` seconds."""
        now = time.monotonic()
        with self._lock:
            if len(self._ends) >= self.size:
                limit_hit("sync_solves")
                soonest = min(self._ends.values()) - now
                raise SyncBusyError(
                    f"{self.size} synchronous solves are running on this server, the most it "
                    "runs at once (DTTGF_SYNC_MAX_CONCURRENT); retry shortly, or submit a "
                    "job (POST /v1/jobs)",
                    retry_after_s=min(self.retry_after_max_s, max(1.0, soonest)))
            key = self._next
            self._next += 1
            self._ends[key] = now + wait_s
        try:
            yield
        finally:
            with self._lock:
                del self._ends[key]

    def held(self) -> int:
        with self._lock:
            return len(self._ends)
