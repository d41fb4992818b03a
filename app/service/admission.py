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

Per-key quotas (issue 19) can count a key's queued jobs in keys of their own
(:func:`~app.service.store.queued_keys`) in the same script.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Iterator

import redis

from app.core.config import Settings
from app.service.errors import QueueFullError, SyncBusyError, store_error
from app.service.metrics import limit_hit
from app.service.store import QUEUED_TOTALS_LUA, RELEASE_QUEUED_LUA, queued_keys, workers_alive

# KEYS: the queued set (score: deadline), the sizes hash, the totals hash.
# ARGV: now, job id, n, time limit, deadline, max jobs, max work, force ("1": no check).
# Returns {admitted (0/1), reason, count, work, sum_n, sum_tl} (numbers as strings).
_ADMIT = QUEUED_TOTALS_LUA + """
local now = tonumber(ARGV[1])
local t = totals()
for _, id in ipairs(redis.call('ZRANGEBYSCORE', KEYS[1], '-inf', now)) do drop(t, id) end
t = save(t)
local n = tonumber(ARGV[3])
local tl = tonumber(ARGV[4])
local function out(ok, why)
  return {ok, why, tostring(t[1]), string.format('%.17g', t[4]), string.format('%.17g', t[2]),
          string.format('%.17g', t[3])}
end
if ARGV[8] ~= '1' then
  if t[1] + 1 > tonumber(ARGV[6]) then return out(0, 'jobs') end
  if t[1] > 0 and t[4] + n * tl > tonumber(ARGV[7]) then return out(0, 'work') end
end
if redis.call('HEXISTS', KEYS[2], ARGV[2]) == 1 then drop(t, ARGV[2]) end
redis.call('ZADD', KEYS[1], ARGV[5], ARGV[2])
redis.call('HSET', KEYS[2], ARGV[2], ARGV[3] .. ' ' .. ARGV[4])
save({t[1] + 1, t[2] + n, t[3] + tl, t[4] + n * tl})
return out(1, 'ok')
"""

# How long the live-worker count used by Retry-After estimates is reused (a Redis call
# per refused submit would add to a flood of refusals).
WORKERS_CACHE_S = 5.0


class Admission:
    """The queue cap of one service process (see the module doc)."""

    def __init__(self, r: redis.Redis, settings: Settings) -> None:
        self.r = r
        self.settings = settings
        self._admit = r.register_script(_ADMIT)
        self._release = r.register_script(RELEASE_QUEUED_LUA)
        self._workers: tuple[float, int] = (-math.inf, 0)

    def admit(self, job_id: str, n_sites: int, time_limit_s: float, *,
              force: bool = False) -> None:
        """Count ``job_id`` as queued, or raise QueueFullError (nothing written) when the
        queue is full. ``force``: count it without the check (a retried job)."""
        s = self.settings
        now = time.time()
        try:
            ok, why, count, work, sum_n, sum_tl = self._admit(
                keys=list(queued_keys()),
                args=[repr(now), job_id, str(int(n_sites)), repr(float(time_limit_s)),
                      repr(now + s.pending_ttl_s), str(s.max_queued_jobs),
                      repr(float(s.queued_work_limit())), "1" if force else "0"])
        except redis.RedisError as exc:
            raise store_error(exc, s.retry_after_s) from None
        if int(ok):
            return
        reason = why.decode() if isinstance(why, bytes) else str(why)
        limit_hit("queued_jobs" if reason == "jobs" else "queued_work")
        c, w, sn, st = int(count), float(work), float(sum_n), float(sum_tl)
        wait = self.estimate_wait(reason, c, w, sn, st, n_sites * time_limit_s)
        if reason == "jobs":
            msg = (f"the job queue is full: {c} jobs are queued, the most this server "
                   f"queues (DTTGF_MAX_QUEUED_JOBS); retry in about {math.ceil(wait)} s")
        else:
            msg = (f"the job queue is full: its {w:.3g} site-seconds of queued work (sites * "
                   f"time_limit_s) and this job's {n_sites * time_limit_s:.3g} exceed the "
                   f"{s.queued_work_limit():.3g} this server queues (DTTGF_MAX_QUEUED_WORK); "
                   f"retry in about {math.ceil(wait)} s, or send a smaller job")
        raise QueueFullError(msg, retry_after_s=wait)

    def release(self, job_id: str) -> None:
        """Stop counting ``job_id`` (its submit failed after it was admitted)."""
        with contextlib.suppress(redis.RedisError):
            self._release(keys=list(queued_keys()), args=[job_id])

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
        else:
            excess = work + job_work - s.queued_work_limit()
            wait = excess / (workers * (sum_n / count))
        return min(s.retry_after_max_s, max(1.0, wait))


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
