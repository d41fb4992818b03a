"""Admission control: the cap on queued jobs and queued work (docs/decisions.md §19).

A submit is admitted only while the queue holds fewer than ``max_queued_jobs`` jobs and
its work (the sum over queued jobs of n_sites × time_limit_s, in site-seconds) plus the
new job's stays within ``max_queued_work``; past either it is refused with
:class:`~app.service.errors.QueueFullError` (503 + Retry-After) and nothing is written.
An empty queue takes any job, so no valid job is refused for ever.

**Why it cannot drift.** There are no counters. The queued jobs are a hash (job id ->
``"n tl"``) beside a sorted set (job id -> when its queued TTL ends), both under
:func:`app.service.store.queued_keys`, and the check is one Lua script that first drops
the members whose TTL ended (RQ dropped those jobs: ``ttl=pending_ttl_s``), then counts
the hash and sums its sizes, then adds the job: atomic under concurrent submits, and
recomputed from the members every time, so a missed decrement cannot accumulate. A job
leaves the hash when it starts (:meth:`JobStore.start`) or ends for any reason
(:meth:`JobStore.finish`: done, failed, cancelled), in the same transaction as that
change of status; a worker's retry of a lost job puts it back (``force``: it was admitted
before). The sum is over at most ``max_queued_jobs`` members, the cap itself.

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
from app.service.store import queued_keys, workers_alive

# KEYS: the queued set (score: deadline), the sizes hash.
# ARGV: now, job id, n, time limit, deadline, max jobs, max work, force ("1": no check).
# Returns {admitted (0/1), reason, count, work, sum_n, sum_tl} (numbers as strings).
_ADMIT = """
local now = tonumber(ARGV[1])
local expired = redis.call('ZRANGEBYSCORE', KEYS[1], '-inf', now)
for _, id in ipairs(expired) do redis.call('HDEL', KEYS[2], id) end
if #expired > 0 then redis.call('ZREMRANGEBYSCORE', KEYS[1], '-inf', now) end
local n = tonumber(ARGV[3])
local tl = tonumber(ARGV[4])
local count, work, sum_n, sum_tl = 0, 0, 0, 0
for _, v in ipairs(redis.call('HVALS', KEYS[2])) do
  local a, b = string.match(v, '(%S+) (%S+)')
  a = tonumber(a)
  b = tonumber(b)
  count = count + 1
  work = work + a * b
  sum_n = sum_n + a
  sum_tl = sum_tl + b
end
local function out(ok, why)
  return {ok, why, tostring(count), tostring(work), tostring(sum_n), tostring(sum_tl)}
end
if ARGV[8] ~= '1' then
  if count + 1 > tonumber(ARGV[6]) then return out(0, 'jobs') end
  if count > 0 and work + n * tl > tonumber(ARGV[7]) then return out(0, 'work') end
end
redis.call('ZADD', KEYS[1], ARGV[5], ARGV[2])
redis.call('HSET', KEYS[2], ARGV[2], ARGV[3] .. ' ' .. ARGV[4])
return out(1, 'ok')
"""

# How long the live-worker count used by Retry-After estimates is reused (a SCAN of the
# keyspace per refused submit would make a flood of refusals costly).
WORKERS_CACHE_S = 5.0


class Admission:
    """The queue cap of one service process (see the module doc)."""

    def __init__(self, r: redis.Redis, settings: Settings) -> None:
        self.r = r
        self.settings = settings
        self._admit = r.register_script(_ADMIT)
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

    @staticmethod
    def readmit(p: redis.client.Pipeline, settings: Settings, job_id: str, n_sites: int,
                time_limit_s: float) -> None:
        """Count ``job_id`` as queued again without the check, inside pipeline ``p``: a job
        that was admitted once and is queued again (its worker died)."""
        zset, sizes = queued_keys()
        p.zadd(zset, {job_id: time.time() + settings.pending_ttl_s})
        p.hset(sizes, job_id, f"{int(n_sites)} {float(time_limit_s)!r}")

    def release(self, job_id: str) -> None:
        """Stop counting ``job_id`` (its submit failed after it was admitted)."""
        zset, sizes = queued_keys()
        with contextlib.suppress(redis.RedisError):
            p = self.r.pipeline()
            p.zrem(zset, job_id)
            p.hdel(sizes, job_id)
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
