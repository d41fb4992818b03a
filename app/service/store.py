"""Redis access: the connection, key names and the job hash.

Every Redis key of the service is spelled here and only here. A job lives in
the hash ``dttgf:job:<id>`` (status, timestamps, progress, the request's
parameters, the queue it was sent to, the result and its ``length_m``) beside
``dttgf:job:<id>:sites`` (the site coordinates, binary) and, once its worker published
one, ``dttgf:job:<id>:best`` (the best tour so far: a hash of ``tour``, binary, its
``length``, ``stage`` and ``version``). Every job is in the sorted set ``dttgf:jobs``
(score: its ``created_at``), the index of ``GET /v1/jobs``. Running jobs are in
the set ``dttgf:running`` and hold a lease key renewed by their worker; queued (async)
jobs are in ``dttgf:queued`` (a sorted set, score: when their queued TTL ends) and
``dttgf:queued:jobs`` (a hash, ``"<n_sites> <time_limit_s>"`` each) with their totals in
``dttgf:queued:totals``, the admission control's view of the queue
(:mod:`app.service.admission`); every queued job, sync or async, is also in
``dttgf:waiting`` (a sorted set, score: when its current RQ entry was queued), which the
reapers check for jobs that a worker took off the RQ queue and died before starting
(:class:`workers.runtime.Reaper`). Finished jobs are in ``dttgf:finished`` (score: when
they finished) beside ``dttgf:finished:bytes`` (the memory their keys take), the budget
that evicts the oldest (:meth:`JobStore.finish`); live workers are members of the sorted
set ``dttgf:workers`` (score: when their last heartbeat expires, in Redis's clock), so
finding them is O(workers), never a SCAN of the keyspace. The stage
caches live under ``dttgf:tri:<digest>`` and ``dttgf:heat:<digest>``.

API keys (:mod:`app.service.access`): ``dttgf:keys`` maps the sha256 of each live key to
its record, ``dttgf:keys:names`` each name ever added to its record (revoked ones too).
A key's jobs carry its name (``owner``) and are indexed in ``dttgf:jobs:key:<name>``;
its queued or running jobs are in ``dttgf:key:<name>:active`` (score: when their hash
would expire) and its queued ones' sizes in ``dttgf:key:<name>:queued``, the admission
step's per-key view. Request rates live under ``dttgf:rate:`` (the ``limits``
library's keys), idempotency records at ``dttgf:idem:<owner>:<sha256 of the key>``.
"""

from __future__ import annotations

import asyncio
import json
import re
import time
from collections.abc import Awaitable, Mapping
from dataclasses import dataclass
from typing import Any, TypeVar
from urllib.parse import parse_qs, unquote

import redis
import redis.asyncio as aioredis
from redis.asyncio.sentinel import Sentinel as AsyncSentinel
from redis.sentinel import Sentinel
from redis.typing import EncodableT, FieldT, KeyT

from app.core.config import Settings
from app.service.errors import (
    JobLostError,
    JobNotFoundError,
    ServiceUnavailableError,
    store_error,
)

T = TypeVar("T")

RUNNING = "dttgf:running"
# The index of every job, newest last by score = created_at (GET /v1/jobs).
JOBS = "dttgf:jobs"
# Queued async jobs: member job id, score the time its queued TTL ends; and their sizes.
QUEUED = "dttgf:queued"
QUEUED_JOBS = "dttgf:queued:jobs"
# Their count and sums (count, n, tl, work), kept beside them by the same scripts.
QUEUED_TOTALS = "dttgf:queued:totals"
# Every queued job (sync or async), score: when its current RQ entry was queued.
WAITING = "dttgf:waiting"
# Finished jobs, score: finished_at; and the bytes their keys take in Redis.
FINISHED = "dttgf:finished"
FINISHED_BYTES = "dttgf:finished:bytes"

# A job id is what submit makes (uuid4().hex); anything else is unknown without asking Redis.
JOB_ID = re.compile(r"[0-9a-f]{32}")


def check_job_id(job_id: str) -> None:
    """JobNotFoundError for a string that cannot be a job id (before any Redis call)."""
    if not JOB_ID.fullmatch(job_id):
        shown = job_id if len(job_id) <= 64 else job_id[:61] + "..."
        raise JobNotFoundError(shown, f"no job with id {shown!r} (job ids are 32 "
                               "lowercase hex digits)")


def jobs_key(owner: str | None = None) -> str:
    """The sorted set that lists the jobs (``GET /v1/jobs``): every job is in the
    service's index (``owner`` None); a key's jobs are in its own as well."""
    return JOBS if owner is None else f"{JOBS}:key:{owner}"


# API keys: sha256 hex of a live key -> its record; key name -> its record (revoked too).
API_KEYS = "dttgf:keys"
API_KEY_NAMES = "dttgf:keys:names"
# The prefix of the `limits` library's rate-limit keys.
RATE_PREFIX = "dttgf:rate"


def owner_keys(owner: str) -> tuple[str, str]:
    """The key's queued or running jobs (a sorted set, score: when each job's hash would
    expire) and its queued jobs' sizes (a hash, ``"n tl"``), for admission control."""
    return f"dttgf:key:{owner}:active", f"dttgf:key:{owner}:queued"


def idempotency_key(owner: str | None, digest: str) -> str:
    """The record of an Idempotency-Key (``digest``: its sha256) of one API key (or of
    every caller, ``owner`` None, while no key exists)."""
    return f"dttgf:idem:{owner or '-'}:{digest}"


def job_owner(h: Mapping[str, Any]) -> str | None:
    """The API key name a job was submitted with (None: open mode)."""
    return h.get("owner") or None


def queued_keys() -> tuple[str, str, str]:
    """The sorted set and hash of the queued jobs that admission control counts
    (:mod:`app.service.admission`), and the hash of their totals; one set for the whole
    service."""
    return QUEUED, QUEUED_JOBS, QUEUED_TOTALS


def job_key(job_id: str) -> str:
    return f"dttgf:job:{job_id}"


def sites_key(job_id: str) -> str:
    return f"dttgf:job:{job_id}:sites"


def best_key(job_id: str) -> str:
    """The best tour so far that the job's worker published (a hash)."""
    return f"dttgf:job:{job_id}:best"


def cancel_key(job_id: str) -> str:
    return f"dttgf:job:{job_id}:cancel"


def lease_key(job_id: str) -> str:
    return f"dttgf:job:{job_id}:lease"


# Live workers: member the worker's name, score the Redis time (s) its last heartbeat
# expires at. Scores are the server's clock, so hosts with skewed clocks agree.
WORKERS = "dttgf:workers"

_BEAT = """
local t = redis.call('TIME')
redis.call('ZADD', KEYS[1], (t[1] + t[2] / 1e6) + tonumber(ARGV[2]), ARGV[1])
return 1
"""

# Drop the members whose heartbeat expired, then list the rest: O(log n + changes).
_ALIVE = """
local t = redis.call('TIME')
local now = t[1] + t[2] / 1e6
redis.call('ZREMRANGEBYSCORE', KEYS[1], '-inf', '(' .. now)
return redis.call('ZRANGE', KEYS[1], 0, -1)
"""


def beat(r: redis.Redis, name: str, ttl_s: float) -> None:
    """Announce worker ``name`` as alive for the next ``ttl_s`` seconds."""
    r.eval(_BEAT, 1, WORKERS, name, repr(float(ttl_s)))


def forget_worker(r: redis.Redis, name: str) -> None:
    """Take worker ``name`` out of the live workers at once (it is stopping)."""
    r.zrem(WORKERS, name)


def tri_key(digest: str) -> str:
    """The Delaunay graph of the points with :func:`dttgf_core.cache.graph_digest` ``digest``."""
    return f"dttgf:tri:{digest}"


def heat_key(digest: str) -> str:
    """The merged heatmap with :func:`dttgf_core.cache.heatmap_digest` ``digest``."""
    return f"dttgf:heat:{digest}"


SENTINEL_SCHEME = "redis+sentinel"
SENTINEL_PORT = 26379


@dataclass(frozen=True)
class SentinelURL:
    """``redis+sentinel://[[user]:password@]host[:port][,host[:port]...]/master[/db]
    [?sentinel_password=...&sentinel_username=...]``: the sentinels to ask (port 26379
    when left out; IPv6 hosts in brackets), the name they monitor the master by, the
    database, the credentials of the master (and its replicas) and, if the sentinels
    require their own, theirs."""

    sentinels: tuple[tuple[str, int], ...]
    master: str
    db: int = 0
    username: str | None = None
    password: str | None = None
    sentinel_username: str | None = None
    sentinel_password: str | None = None


def parse_sentinel_url(url: str) -> SentinelURL:
    """A ``redis+sentinel://`` URL; ValueError saying what is wrong with it."""

    def bad(why: str) -> ValueError:
        return ValueError(f"DTTGF_REDIS_URL: {why} (expected {SENTINEL_SCHEME}://"
                          "[[user]:password@]host[:port][,host[:port]...]/master[/db])")

    scheme, sep, rest = url.partition("://")
    if not sep or scheme != SENTINEL_SCHEME:
        raise bad(f"not a {SENTINEL_SCHEME}:// URL")
    rest, _, query = rest.partition("?")
    netloc, _, path = rest.partition("/")
    userinfo, at, hosts = netloc.rpartition("@")
    username = password = None
    if at:
        user, colon, pw = userinfo.partition(":")
        username = unquote(user) or None
        password = unquote(pw) if colon else None
    sentinels: list[tuple[str, int]] = []
    for item in hosts.split(","):
        if item.startswith("["):
            host, bracket, tail = item[1:].partition("]")
            if not bracket or (tail and not tail.startswith(":")):
                raise bad(f"malformed IPv6 sentinel {item!r}")
            port_text = tail[1:]
        else:
            host, _, port_text = item.partition(":")
        if not host:
            raise bad(f"a sentinel without a host in {hosts!r}")
        try:
            port = int(port_text) if port_text else SENTINEL_PORT
        except ValueError:
            raise bad(f"sentinel port {port_text!r} is not a number") from None
        if not 0 < port < 65536:
            raise bad(f"sentinel port {port} is out of range")
        sentinels.append((host, port))
    parts = [unquote(p) for p in path.split("/")] if path else []
    if not parts or not parts[0] or len(parts) > 2:
        raise bad("the path must be /master or /master/db")
    db = 0
    if len(parts) == 2 and parts[1]:
        if not parts[1].isdigit():
            raise bad(f"database {parts[1]!r} is not a number")
        db = int(parts[1])
    options = parse_qs(query, keep_blank_values=True)
    unknown = set(options) - {"sentinel_password", "sentinel_username"}
    if unknown:
        raise bad(f"unknown option(s) {', '.join(sorted(unknown))}")
    return SentinelURL(
        sentinels=tuple(sentinels), master=parts[0], db=db, username=username,
        password=password,
        sentinel_username=options.get("sentinel_username", [None])[-1] or None,
        sentinel_password=options.get("sentinel_password", [None])[-1] or None)


def connect(settings: Settings, *, blocking: bool = False) -> redis.Redis:
    """A client for ``settings.redis_url`` (bytes responses: RQ needs them): a
    ``redis://``, ``rediss://`` or ``unix://`` URL, or a ``redis+sentinel://`` one
    (:func:`parse_sentinel_url`), whose client asks the sentinels for the master's
    address on every new connection and so follows a failover by itself (a command on a
    connection to a dead or demoted master fails; the next one reconnects).

    ``blocking`` clients (the worker's queue connection) have no read timeout:
    RQ waits on the queue with a blocking pop longer than any sane timeout. The
    sentinels are always asked with ``redis_socket_timeout_s`` (docs/decisions.md §20).
    """
    url, opts = _client_options(settings, blocking)
    if url.startswith(SENTINEL_SCHEME + "://"):
        u = parse_sentinel_url(url)
        sentinel = Sentinel(u.sentinels, sentinel_kwargs=_sentinel_kwargs(settings, u))
        return sentinel.master_for(u.master, db=u.db, username=u.username,
                                   password=u.password, **opts)
    return redis.Redis.from_url(url, **opts)


def connect_async(settings: Settings) -> aioredis.Redis:
    """:func:`connect`'s twin for an event loop (``redis.asyncio``, the same package):
    the same URL forms, timeouts and Sentinel discovery, bytes responses. Its connections
    belong to the loop that first uses them, so each loop needs a client of its own
    (:meth:`app.service.jobs.PlannerService.aio`). Used by the REST submit path only
    (docs/decisions.md §26); everything else keeps the sync client.

    It has no socket timeout of its own: redis.asyncio arms a timer for every reply it
    reads (each of a pipeline's), which cost a fifth of a submit's CPU on the loop. Its
    callers bound each call instead, with the same ``redis_socket_timeout_s``
    (:func:`within`)."""
    url, opts = _client_options(settings, False)
    opts["socket_timeout"] = None
    if url.startswith(SENTINEL_SCHEME + "://"):
        u = parse_sentinel_url(url)
        sentinel = AsyncSentinel(u.sentinels, sentinel_kwargs=_sentinel_kwargs(settings, u))
        return sentinel.master_for(u.master, db=u.db, username=u.username,
                                   password=u.password, **opts)
    return aioredis.Redis.from_url(url, **opts)


def _client_options(settings: Settings, blocking: bool) -> tuple[str, dict[str, Any]]:
    if not settings.redis_url:
        raise ServiceUnavailableError("DTTGF_REDIS_URL is not set (dttgf serve starts one)")
    timeout = None if blocking else settings.redis_socket_timeout_s
    return settings.redis_url, {"socket_timeout": timeout,
                                "socket_connect_timeout": settings.redis_socket_timeout_s,
                                "health_check_interval": 30}


def _sentinel_kwargs(settings: Settings, u: SentinelURL) -> dict[str, Any]:
    return {"socket_timeout": settings.redis_socket_timeout_s,
            "socket_connect_timeout": settings.redis_socket_timeout_s,
            "username": u.sentinel_username, "password": u.sentinel_password}


async def within(seconds: float, aw: Awaitable[T]) -> T:
    """``aw`` (a call of an asyncio client of :func:`connect_async`), bounded as the sync
    client bounds a call with its socket timeout: redis.TimeoutError past ``seconds``
    (the cancelled call's connection is closed by redis-py, never reused mid-reply)."""
    try:
        async with asyncio.timeout(seconds):
            return await aw
    except TimeoutError:
        raise redis.TimeoutError(f"Redis did not answer within {seconds:g} s") from None


async def execute_async(ar: aioredis.Redis, p: redis.client.Pipeline) -> list[Any]:
    """Send the commands queued in ``p`` (a sync pipeline in MULTI, never executed) as one
    MULTI/EXEC of the asyncio client ``ar``, and return their replies.

    The writes of a submit are queued by one function into a sync pipeline whichever
    client sends them (RQ's ``enqueue_call`` takes only a sync pipeline, and writes its
    job into it), so the REST submit on the event loop and the sync submit of gRPC send
    the same transaction (docs/decisions.md §26). ``p`` must hold plain commands: a
    script queued in it would need the sync client's script loading."""
    if p.scripts:
        raise ValueError("execute_async sends plain commands; the pipeline holds a script")
    async with ar.pipeline(transaction=True) as ap:
        for args, options in p.command_stack:
            ap.execute_command(*args, **options)
        replies: list[Any] = await ap.execute()
    p.reset()
    return replies


# Commands whose only key is their first argument: a job's transaction made of these
# alone can be run inside the admission script, its keys declared (script_writes).
_FIRST_KEY_ONLY = frozenset({"SET", "HSET", "EXPIRE", "ZADD", "ZREMRANGEBYSCORE", "SADD",
                             "RPUSH", "LPUSH"})


def script_writes(p: redis.client.Pipeline) -> tuple[list[KeyT], list[EncodableT]] | None:
    """The commands queued in ``p`` (a sync pipeline, never executed) as the KEYS and the
    ARGV tail that the admission script runs once it admits the job
    (:data:`app.service.admission._ADMIT_WRITE`): their keys, one a command, in order;
    then the number of commands and, for each, its name, the number of its arguments after
    the key, and those, as the client would send them. None when a command is not one of
    :data:`_FIRST_KEY_ONLY` (or ``p`` holds a script): a script may touch only the keys
    it is given, so such a transaction is sent as it is (:func:`execute_async`, or
    ``p.execute()``). docs/decisions.md §29."""
    if p.scripts:
        return None
    keys: list[KeyT] = []
    args: list[EncodableT] = [len(p.command_stack)]
    for cmd, _options in p.command_stack:
        name = str(cmd[0]).upper()
        if name not in _FIRST_KEY_ONLY or len(cmd) < 2:
            return None
        keys.append(cmd[1])
        args += [name, len(cmd) - 2, *cmd[2:]]
    return keys, args


def as_bytes(value: bytes | str) -> bytes:
    """A Redis reply as bytes. Our clients never set ``decode_responses`` (RQ needs
    bytes), so replies are bytes; redis-py types them as ``bytes | str``."""
    return value if isinstance(value, bytes) else value.encode()


def as_text(value: bytes | str) -> str:
    return value.decode() if isinstance(value, bytes) else value


def decode_job(raw: Mapping[bytes | str, bytes | str]) -> dict[str, Any]:
    """A job hash as HGETALL returns it, its JSON fields parsed."""
    out: dict[str, Any] = {}
    for k, v in raw.items():
        key = as_text(k)
        text = as_text(v)
        out[key] = json.loads(text) if key in JSON_FIELDS else text
    return out


# The best tour: written only while the job's hash exists, and living as long as it.
_PUT_BEST = """
if redis.call('EXISTS', KEYS[1]) == 0 then return 0 end
redis.call('DEL', KEYS[2])
redis.call('HSET', KEYS[2], unpack(ARGV))
local ttl = redis.call('PTTL', KEYS[1])
if ttl > 0 then redis.call('PEXPIRE', KEYS[2], ttl) end
return 1
"""

# HSET only when the hash exists, in one step (a check then a write could race a flush).
_HSET_EXISTING = """
if redis.call('EXISTS', KEYS[1]) == 0 then return 0 end
redis.call('HSET', KEYS[1], unpack(ARGV))
return 1
"""


# Queued -> running in one step: a job cancelled after its worker read it stays cancelled.
_START = """
if redis.call('HGET', KEYS[1], 'status') ~= 'queued' then return 0 end
redis.call('HSET', KEYS[1], unpack(ARGV, 2))
redis.call('SADD', KEYS[2], ARGV[1])
return 1
"""


# The queued jobs' totals (count, sites, time limits, work) are kept in a hash beside the
# members and changed only in the same script step as the members they count, so a
# submit reads them in O(1) instead of summing every queued job (that sum cost 1.1 ms of
# Redis time a submit at 1,000 queued jobs, 23 ms at 20,000: docs/decisions.md §23). A
# count that disagrees with the sizes hash's HLEN (a member written or removed outside
# these scripts) makes the script sum the members again, once.
QUEUED_TOTALS_LUA = """
local function totals()
  local t = redis.call('HMGET', KEYS[3], 'count', 'n', 'tl', 'work')
  local c = tonumber(t[1])
  if c == nil or c ~= redis.call('HLEN', KEYS[2]) then
    local count, sum_n, sum_tl, work = 0, 0, 0, 0
    for _, v in ipairs(redis.call('HVALS', KEYS[2])) do
      local a, b = string.match(v, '(%S+) (%S+)')
      a = tonumber(a)
      b = tonumber(b)
      count = count + 1
      sum_n = sum_n + a
      sum_tl = sum_tl + b
      work = work + a * b
    end
    return {count, sum_n, sum_tl, work}
  end
  return {c, tonumber(t[2]), tonumber(t[3]), tonumber(t[4])}
end
local function save(t)
  if t[1] <= 0 then t = {0, 0, 0, 0} end
  redis.call('HSET', KEYS[3], 'count', t[1], 'n', string.format('%.17g', t[2]),
             'tl', string.format('%.17g', t[3]), 'work', string.format('%.17g', t[4]))
  return t
end
local function drop(t, id)
  local v = redis.call('HGET', KEYS[2], id)
  redis.call('ZREM', KEYS[1], id)
  if v then
    redis.call('HDEL', KEYS[2], id)
    local a, b = string.match(v, '(%S+) (%S+)')
    a = tonumber(a)
    b = tonumber(b)
    t[1] = t[1] - 1
    t[2] = t[2] - a
    t[3] = t[3] - b
    t[4] = t[4] - a * b
  end
end
"""

# KEYS: queued_keys(); ARGV: the job id. Takes it out of the queued jobs and their totals.
RELEASE_QUEUED_LUA = QUEUED_TOTALS_LUA + """
local t = totals()
drop(t, ARGV[1])
save(t)
return 1
"""


# A finished job joins the finished index (its bytes measured by MEMORY USAGE); then the
# oldest finished jobs are evicted, every key of theirs and their entry in the jobs index,
# while more than ARGV[4] jobs or ARGV[5] bytes are kept (the newest always stays). Members
# whose result TTL ended (their keys expired) leave first. Recomputed from the members each
# time, as admission is: no counter to drift.
# KEYS: finished zset, bytes hash, jobs index. ARGV: job id, now, result ttl, max jobs,
# max bytes, the job key prefix. Returns the number evicted.
_KEEP = """
local id, now, ttl = ARGV[1], tonumber(ARGV[2]), tonumber(ARGV[3])
local prefix = ARGV[6]
local old = redis.call('ZRANGEBYSCORE', KEYS[1], '-inf', now - ttl)
for _, o in ipairs(old) do redis.call('HDEL', KEYS[2], o) end
if #old > 0 then redis.call('ZREMRANGEBYSCORE', KEYS[1], '-inf', now - ttl) end
local key = prefix .. id
if redis.call('EXISTS', key) == 1 then
  local b = 0
  for _, k in ipairs({key, key .. ':sites', key .. ':best'}) do
    b = b + (tonumber(redis.call('MEMORY', 'USAGE', k)) or 0)
  end
  redis.call('ZADD', KEYS[1], now, id)
  redis.call('HSET', KEYS[2], id, b)
end
local total = 0
for _, v in ipairs(redis.call('HVALS', KEYS[2])) do total = total + tonumber(v) end
local count = redis.call('ZCARD', KEYS[1])
local evicted = 0
while count > 1 and (count > tonumber(ARGV[4]) or total > tonumber(ARGV[5])) do
  local oldest = redis.call('ZPOPMIN', KEYS[1])[1]
  total = total - (tonumber(redis.call('HGET', KEYS[2], oldest)) or 0)
  redis.call('HDEL', KEYS[2], oldest)
  local k = prefix .. oldest
  redis.call('DEL', k, k .. ':sites', k .. ':best', k .. ':cancel', k .. ':lease')
  redis.call('ZREM', KEYS[3], oldest)
  count = count - 1
  evicted = evicted + 1
end
return evicted
"""


def release_queued(p: redis.client.Pipeline, job_id: str, owner: str | None) -> None:
    """Take ``job_id`` out of the queued jobs (in pipeline ``p``): the admission control's,
    with their totals, its key's (``owner``) and the reapers' (:data:`WAITING`), when it
    starts, ends, or is cancelled. Idempotent."""
    p.register_script(RELEASE_QUEUED_LUA)(keys=list(queued_keys()), args=[job_id], client=p)
    _release_rest(p, job_id, owner)


def _release_rest(p: redis.client.Pipeline | aioredis.client.Pipeline, job_id: str,
                  owner: str | None) -> None:
    if owner is not None:
        p.hdel(owner_keys(owner)[1], job_id)
    p.zrem(WAITING, job_id)


def release_active(p: redis.client.Pipeline, job_id: str, owner: str | None) -> None:
    """Take ``job_id`` out of its key's queued or running jobs (when it ends)."""
    release_queued(p, job_id, owner)
    if owner is not None:
        p.zrem(owner_keys(owner)[0], job_id)


async def release_active_async(p: aioredis.client.Pipeline, job_id: str,
                               owner: str | None) -> None:
    """:func:`release_active` into a pipeline of the asyncio client. Its script call must
    be awaited to be queued at all (redis.asyncio's ``AsyncScript``): the release of a
    failed event-loop submit left the service's totals counting the job before
    (docs/decisions.md §29)."""
    await p.register_script(RELEASE_QUEUED_LUA)(keys=list(queued_keys()), args=[job_id],
                                                client=p)
    _release_rest(p, job_id, owner)
    if owner is not None:
        p.zrem(owner_keys(owner)[0], job_id)


def mark_waiting(p: redis.client.Pipeline, job_id: str, at: float) -> None:
    """Record (in pipeline ``p``) that ``job_id`` was put on an RQ queue at ``at``
    (``time.time()``): a reaper queues it again if a worker takes it off and never starts it."""
    p.zadd(WAITING, {job_id: at})


def _flat(fields: Mapping[FieldT, EncodableT]) -> list[EncodableT]:
    return [x for kv in fields.items() for x in kv]


def _encode(fields: Mapping[str, Any]) -> dict[FieldT, EncodableT]:
    return {k: json.dumps(v) if k in JSON_FIELDS else str(v) for k, v in fields.items()}


JSON_FIELDS = {"progress", "error", "result", "params", "ids", "geo"}


def _checked_job(job_id: str, raw: Mapping[bytes | str, bytes | str],
                 owner: str | None) -> dict[str, Any]:
    """The decoded hash of ``job_id`` (HGETALL's ``raw``), checked: not found when empty
    or another key's (``owner``), lost when its core fields are gone."""
    if not raw:
        raise JobNotFoundError(job_id)
    h = decode_job(raw)
    if owner is not None and job_owner(h) != owner:
        raise JobNotFoundError(job_id)
    if "status" not in h or "params" not in h:
        raise JobLostError(job_id)
    return h


class JobStore:
    """Typed access to job hashes. Redis errors surface as ServiceUnavailableError."""

    def __init__(self, r: redis.Redis, settings: Settings) -> None:
        self.r = r
        self.settings = settings
        self._hset_existing = r.register_script(_HSET_EXISTING)
        self._put_best = r.register_script(_PUT_BEST)
        self._start = r.register_script(_START)
        self._keep = r.register_script(_KEEP)

    def get(self, job_id: str, owner: str | None = None) -> dict[str, Any]:
        """The job's hash. ``owner``: the caller's API key name, which must be the job's
        (another key's job is not found, as if it did not exist); None: no check."""
        check_job_id(job_id)
        try:
            raw = self.r.hgetall(job_key(job_id))
        except redis.RedisError as exc:
            raise store_error(exc, self.settings.retry_after_s) from None
        return _checked_job(job_id, raw, owner)

    async def get_async(self, ar: aioredis.Redis, job_id: str,
                        owner: str | None = None) -> dict[str, Any]:
        """:meth:`get` through the asyncio client ``ar``."""
        check_job_id(job_id)
        try:
            raw = await within(self.settings.redis_socket_timeout_s,
                               ar.hgetall(job_key(job_id)))
        except redis.RedisError as exc:
            raise store_error(exc, self.settings.retry_after_s) from None
        return _checked_job(job_id, raw, owner)

    def update(self, job_id: str, **fields: Any) -> bool:
        """Set fields of an existing job. Returns False, writing nothing, when the job's
        hash is gone: a write must never bring back a job as a shell of a few fields."""
        return bool(self._hset_existing(keys=[job_key(job_id)], args=_flat(_encode(fields))))

    def update_in(self, p: redis.client.Pipeline, job_id: str, **fields: Any) -> None:
        """:meth:`update` inside pipeline ``p`` (the caller executes it)."""
        self._hset_existing(keys=[job_key(job_id)], args=_flat(_encode(fields)), client=p)

    def put_best(self, job_id: str, tour: bytes, length: float, stage: str,
                 version: int) -> bool:
        """Replace the job's best tour (``tour``: :func:`app.service.codec.pack` bytes,
        ``length`` in metres) with the same TTL as its hash. Returns False, writing
        nothing, when the hash is gone."""
        args: list[EncodableT] = ["tour", tour, "length", repr(float(length)),
                                  "stage", stage, "version", str(int(version))]
        return bool(self._put_best(keys=[job_key(job_id), best_key(job_id)], args=args))

    def best_version(self, job_id: str) -> int:
        """The version of the job's published best tour (0: none)."""
        raw = self.r.hget(best_key(job_id), "version")
        return int(as_text(raw)) if raw is not None else 0

    def start(self, job_id: str, worker: str, attempts: int, *, owner: str | None) -> bool:
        """Mark the job running on ``worker`` (its lease is the worker's to keep), only if
        it is still queued: False, writing nothing, when it was cancelled (or lost) since
        the worker read it. It leaves the admission control's queued jobs (``owner``: its
        API key, :func:`job_owner`; it stays among the key's running jobs)."""
        fields: dict[FieldT, EncodableT] = {"status": "running", "started_at": str(time.time()),
                                            "worker": worker, "attempts": str(attempts)}
        p = self.r.pipeline()
        self._start(keys=[job_key(job_id), RUNNING], args=[job_id, *_flat(fields)], client=p)
        release_queued(p, job_id, owner)
        started = p.execute()[0]
        return bool(started)

    def finish(self, job_id: str, status: str, *, owner: str | None,
               pipeline: redis.client.Pipeline | None = None, **fields: Any) -> None:
        """Move to a terminal state and start the result TTL on every key of the job.
        A job whose hash is gone stays gone (nothing is written but the clean-up). It
        leaves the admission control's counts, its key's (``owner``) included: every
        end of a job (done, failed, cancelled, given up by the reaper) comes here.
        With ``pipeline`` (in MULTI) the commands join it and the caller executes them.

        The sites live on only beside a result, whose exports need them (a cancelled
        running job keeps its best plan as its result, and its sites); a job that ends
        without one (cancelled while queued, failed) drops them at once. The job then
        joins the finished jobs, of which at most ``max_finished_jobs`` and
        ``max_finished_bytes`` are kept: the oldest are evicted (docs/decisions.md §24)."""
        s = self.settings
        ttl = s.result_ttl_s
        enc = _encode(fields)
        now = time.time()
        enc.update(status=status, finished_at=str(now))
        p = pipeline if pipeline is not None else self.r.pipeline()
        self._hset_existing(keys=[job_key(job_id)], args=_flat(enc), client=p)
        for key in (job_key(job_id), best_key(job_id)):
            p.expire(key, ttl)
        if fields.get("result") is not None:
            p.expire(sites_key(job_id), ttl)
        else:
            p.delete(sites_key(job_id))
        p.delete(cancel_key(job_id), lease_key(job_id))
        p.srem(RUNNING, job_id)
        release_active(p, job_id, owner)
        self._keep(keys=[FINISHED, FINISHED_BYTES, jobs_key()],
                   args=[job_id, repr(now), str(ttl), str(s.max_finished_jobs),
                         str(s.max_finished_bytes), job_key("")], client=p)
        if pipeline is None:
            p.execute()


def queue_workers_alive(p: redis.client.Pipeline | aioredis.client.Pipeline) -> None:
    """Queue in ``p`` the command whose reply :func:`workers_alive` reads (the names of the
    live workers, as bytes), for a caller that batches it with others."""
    p.eval(_ALIVE, 1, WORKERS)


def workers_alive(r: redis.Redis) -> list[str]:
    """The names of the workers whose heartbeat has not expired (those that have are
    removed on the way): O(workers), whatever the size of the keyspace."""
    return sorted(as_text(m) for m in r.eval(_ALIVE, 1, WORKERS))
