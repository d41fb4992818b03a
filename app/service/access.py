"""API keys and per-key request rates: who a request is made by (docs/decisions.md §22).

A key is ``dttgf_`` and 43 URL-safe characters (32 random bytes from :mod:`secrets`). Redis
holds only its sha256 (:data:`~app.service.store.API_KEYS`: digest -> record), so a copy
of the data set does not hand out working keys. A fast hash is enough because the key
has 256 bits of entropy: no guess list covers that, so the slow, salted hashes made for
passwords (bcrypt, argon2) would only add milliseconds to every request. Every name
ever added stays in :data:`~app.service.store.API_KEY_NAMES` (revoked ones too): while
it holds any, every request needs a live key, so revoking the last key does not open
the service again.

:class:`Access` answers, for each request, who the caller is (None: no key exists, the
service is open) and counts the request against the key's rate with the ``limits``
library (a moving window in Redis, shared by every API and gRPC process). The limits of a
key are its own where it was added with them, else the Settings' ``key_*`` defaults,
read at each request (so changing a default changes every key that has none).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import secrets
import threading
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import redis
import redis.asyncio as aioredis
from limits import RateLimitItem, parse
from limits.aio.storage import RedisStorage as AsyncRedisStorage
from limits.aio.strategies import MovingWindowRateLimiter as AsyncMovingWindowRateLimiter
from limits.storage import RedisStorage
from limits.strategies import MovingWindowRateLimiter

from app.core.config import Settings
from app.service.errors import RateLimitedError, UnauthorizedError, store_error
from app.service.store import API_KEY_NAMES, API_KEYS, RATE_PREFIX, as_text, within
from dttgf_core.errors import InvalidInputError

KEY_PREFIX = "dttgf_"
# Names are used in Redis key names and shown in listings: short and plain.
NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")


def key_digest(key: str) -> str:
    """The sha256 (hex) of an API key: what Redis stores and looks keys up by."""
    return hashlib.sha256(key.encode()).hexdigest()


def bearer_token(authorization: str | None) -> str | None:
    """The token of an ``Authorization: Bearer <token>`` value (RFC 6750; the scheme is
    case-insensitive); None when there is no such value."""
    if not authorization:
        return None
    scheme, _, token = authorization.strip().partition(" ")
    if scheme.lower() != "bearer" or not token.strip():
        return None
    return token.strip()


@dataclass(frozen=True)
class KeyLimits:
    """A key's own limits; None: the Settings' default at each request."""

    rate: str | None = None
    max_jobs: int | None = None
    max_sites: int | None = None
    max_work: float | None = None

    def check(self) -> None:
        """InvalidInputError naming the limit that is malformed."""
        if self.rate is not None:
            try:
                parse(self.rate)
            except ValueError:
                raise InvalidInputError("rate", f"not a rate such as '100/second' or "
                                        f"'600 per minute': {self.rate!r}") from None
        for name in ("max_jobs", "max_sites", "max_work"):
            v = getattr(self, name)
            if v is not None and not v > 0:
                raise InvalidInputError(name, f"must be > 0, got {v}")


@dataclass(frozen=True)
class KeyRecord:
    """What Redis keeps of a key (never the key itself)."""

    name: str
    created_at: float
    limits: KeyLimits = field(default_factory=KeyLimits)
    revoked_at: float | None = None
    digest: str = ""

    def to_json(self) -> str:
        return json.dumps(asdict(self))

    @classmethod
    def from_json(cls, text: bytes | str) -> KeyRecord:
        d: dict[str, Any] = json.loads(as_text(text))
        return cls(name=d["name"], created_at=float(d["created_at"]),
                   limits=KeyLimits(**d.get("limits") or {}),
                   revoked_at=d.get("revoked_at"), digest=d.get("digest", ""))


@dataclass(frozen=True)
class Caller:
    """The API key a request is made with, and its limits in force."""

    name: str
    rate: RateLimitItem
    max_jobs: int
    max_sites: int
    max_work: float


def caller_for(record: KeyRecord, settings: Settings) -> Caller:
    lim = record.limits
    return Caller(
        name=record.name, rate=parse(lim.rate or settings.key_rate),
        max_jobs=lim.max_jobs if lim.max_jobs is not None else settings.key_max_jobs,
        max_sites=lim.max_sites if lim.max_sites is not None else settings.key_sites_limit(),
        max_work=lim.max_work if lim.max_work is not None else settings.key_work_limit())


@dataclass(frozen=True)
class RateStatus:
    """Where a key stands in its rate window after a request."""

    limit: int
    remaining: int
    reset_s: int  # seconds until the window has room again
    window_s: int

    def headers(self) -> dict[str, str]:
        """The IETF draft's separate fields (draft-ietf-httpapi-ratelimit-headers-06):
        what most clients and proxies read today."""
        return {"RateLimit-Limit": str(self.limit),
                "RateLimit-Remaining": str(self.remaining),
                "RateLimit-Reset": str(self.reset_s),
                "RateLimit-Policy": f"{self.limit};w={self.window_s}"}


class KeyRegistry:
    """Adding, listing and revoking keys (``dttgf keys``)."""

    def __init__(self, r: redis.Redis) -> None:
        self.r = r

    def add(self, name: str, limits: KeyLimits | None = None) -> str:
        """A new key named ``name``; returns the key, which is shown this once only.
        InvalidInputError for a malformed name or limit, or a name with a live key."""
        if not NAME.fullmatch(name):
            raise InvalidInputError("name", f"{name!r}: 1 to 64 letters, digits, '.', '_' "
                                    "or '-', starting with a letter or digit")
        limits = limits or KeyLimits()
        limits.check()
        key = KEY_PREFIX + secrets.token_urlsafe(32)
        record = KeyRecord(name=name, created_at=time.time(), limits=limits,
                           digest=key_digest(key))
        with self.r.pipeline() as p:
            # WATCH: two adds of one name at once must not leave two live keys.
            p.watch(API_KEY_NAMES)
            old = p.hget(API_KEY_NAMES, name)
            if old is not None and KeyRecord.from_json(old).revoked_at is None:
                raise InvalidInputError("name", f"a key named {name!r} exists; revoke it "
                                        "first (dttgf keys revoke)")
            p.multi()
            p.hset(API_KEYS, record.digest, record.to_json())
            p.hset(API_KEY_NAMES, name, record.to_json())
            p.execute()
        return key

    def list(self) -> list[KeyRecord]:
        """Every key ever added (revoked ones too), by name."""
        raw = self.r.hgetall(API_KEY_NAMES)
        return sorted((KeyRecord.from_json(v) for v in raw.values()), key=lambda k: k.name)

    def revoke(self, name: str) -> KeyRecord:
        """Revoke the live key ``name`` (its jobs stay; a new key of that name sees
        them). InvalidInputError when there is none."""
        raw = self.r.hget(API_KEY_NAMES, name)
        rec = KeyRecord.from_json(raw) if raw is not None else None
        if rec is None or rec.revoked_at is not None:
            raise InvalidInputError("name", f"no live key named {name!r}")
        done = KeyRecord(name=rec.name, created_at=rec.created_at, limits=rec.limits,
                         revoked_at=time.time(), digest=rec.digest)
        p = self.r.pipeline()
        p.hdel(API_KEYS, rec.digest)
        p.hset(API_KEY_NAMES, name, done.to_json())
        p.execute()
        return done


class Access:
    """Authentication and request rates of one service process."""

    def __init__(self, r: redis.Redis, settings: Settings) -> None:
        self.r = r
        self.settings = settings
        # The service's own connection pool: no second set of connections, and a
        # Sentinel pool follows a failover for the limiter too.
        storage = RedisStorage("redis://", connection_pool=r.connection_pool,
                               key_prefix=RATE_PREFIX)
        self.limiter = MovingWindowRateLimiter(storage)
        # digest -> (until when, the refusal): keys whose window is full (see refused).
        self._full: dict[str, tuple[float, RateStatus, str]] = {}
        self._lock = threading.Lock()

    def refused(self, authorization: str | None) -> RateLimitedError | None:
        """The 429 for a key whose rate window this process saw full, until the window has
        room, without asking Redis; None otherwise. Exact, not an estimate: a moving
        window only gains entries until its oldest expires, so it stays full until the
        reset time its stats gave (other processes can only fill it further). A flooding
        key then costs no Redis round trip per request. A key revoked meanwhile is told
        429 instead of 401 until then (at most one window): refused either way."""
        if not self._full:
            return None
        token = bearer_token(authorization)
        if token is None:
            return None
        digest = key_digest(token)
        now = time.time()
        with self._lock:
            found = self._full.get(digest)
            if found is not None and found[0] <= now:
                del self._full[digest]
                found = None
        if found is None:
            return None
        until, status, name = found
        wait = max(1, math.ceil(until - now))
        fields = RateStatus(limit=status.limit, remaining=0, reset_s=wait,
                            window_s=status.window_s)
        return _over_rate(name, fields)

    def _remember_full(self, digest: str, until: float, status: RateStatus,
                       name: str) -> None:
        with self._lock:
            if len(self._full) >= FULL_KEYS_KEPT:
                now = time.time()
                for d in [d for d, v in self._full.items() if v[0] <= now]:
                    del self._full[d]
                if len(self._full) >= FULL_KEYS_KEPT:
                    return  # as many keys flooding at once: ask Redis for the rest
            self._full[digest] = (until, status, name)

    def caller(self, authorization: str | None) -> Caller | None:
        """Who sends ``authorization`` (an Authorization header or gRPC metadata value):
        None while no key was ever added (the service is open); else the key's caller,
        or UnauthorizedError when the key is missing, unknown or revoked. One round trip."""
        token = bearer_token(authorization)
        try:
            p = self.r.pipeline(transaction=False)
            _key_lookup(p, token)
            found = p.execute()
        except redis.RedisError as exc:
            raise store_error(exc, self.settings.retry_after_s) from None
        return self._caller_of(found, token)

    def _caller_of(self, found: list[Any], token: str | None) -> Caller | None:
        """The caller from the replies of :func:`_key_lookup` (see :meth:`caller`)."""
        record = found[1] if token is not None else None
        if record is not None:
            return caller_for(KeyRecord.from_json(record), self.settings)
        if token is not None:
            # A key sent to an open service is refused too: its sender expects it to count.
            raise UnauthorizedError("the API key is unknown or revoked")
        if found[0]:
            raise UnauthorizedError("this service needs an API key: send "
                                    "'Authorization: Bearer <key>' (gRPC: the "
                                    "'authorization' metadata)")
        return None

    def hit(self, caller: Caller, digest: str | None = None) -> RateStatus:
        """Count one request of ``caller``; RateLimitedError (with its RateLimit fields)
        when its window is full, which :meth:`refused` then answers for the key
        (``digest``) until the window has room."""
        item = caller.rate
        try:
            ok = self.limiter.hit(item, caller.name)
            reset_at, remaining = self.limiter.get_window_stats(item, caller.name)
        except redis.RedisError as exc:
            raise store_error(exc, self.settings.retry_after_s) from None
        return self._counted(caller, digest, ok, reset_at, remaining)

    def _counted(self, caller: Caller, digest: str | None, ok: bool, reset_at: float,
                 remaining: int) -> RateStatus:
        """Where ``caller`` stands after a hit (``ok``: it fitted) whose window resets at
        ``reset_at`` with ``remaining`` requests left; RateLimitedError when it did not
        fit, remembered for :meth:`refused`."""
        item = caller.rate
        reset_s = max(0, math.ceil(reset_at - time.time()))
        status = RateStatus(limit=item.amount, remaining=max(0, remaining), reset_s=reset_s,
                            window_s=item.get_expiry())
        if not ok:
            if digest is not None:
                self._remember_full(digest, reset_at, status, caller.name)
            raise _over_rate(caller.name, status)
        return status

    def authorize(self, authorization: str | None) -> tuple[Caller | None, RateStatus | None]:
        """:meth:`refused`, else :meth:`caller`, then :meth:`hit` for a keyed caller."""
        over = self.refused(authorization)
        if over is not None:
            raise over
        caller = self.caller(authorization)
        if caller is None:
            return None, None
        token = bearer_token(authorization)
        return caller, self.hit(caller, key_digest(token) if token else None)

    async def authorize_async(self, authorization: str | None, aio: AsyncAccess
                              ) -> tuple[Caller | None, RateStatus | None]:
        """:meth:`authorize` on an event loop, through ``aio`` (the loop's asyncio client
        and limiter): the same lookup, the same window in Redis (the ``limits`` library's
        asyncio strategy runs the same scripts on the same keys), the same answers; no
        thread is woken for it (docs/decisions.md §26)."""
        over = self.refused(authorization)
        if over is not None:
            raise over
        token = bearer_token(authorization)
        wait = self.settings.redis_socket_timeout_s
        try:
            if token is None:
                # Only whether any key exists: one command costs the asyncio client less
                # than a pipeline of one (docs/decisions.md §29).
                found = [await within(wait, aio.r.exists(API_KEY_NAMES))]
            else:
                p = aio.r.pipeline(transaction=False)
                _key_lookup(p, token)
                found = await within(wait, p.execute())
            caller = self._caller_of(found, token)
            if caller is None:
                return None, None
            ok = await within(wait, aio.limiter.hit(caller.rate, caller.name))
            reset_at, remaining = await within(
                wait, aio.limiter.get_window_stats(caller.rate, caller.name))
        except redis.RedisError as exc:
            raise store_error(exc, self.settings.retry_after_s) from None
        return caller, self._counted(caller, key_digest(token) if token else None, ok,
                                     reset_at, remaining)


@dataclass(frozen=True)
class AsyncAccess:
    """The asyncio side of :class:`Access` on one event loop: the loop's client and a
    ``limits`` moving-window limiter on its connection pool (keys under the same prefix
    as the sync limiter's, so both count in one window)."""

    r: aioredis.Redis
    limiter: AsyncMovingWindowRateLimiter

    @classmethod
    def on(cls, r: aioredis.Redis) -> AsyncAccess:
        # (limits types its options as scalars; it hands them to redis.asyncio.Redis.)
        storage = AsyncRedisStorage("async+redis://", implementation="redispy",
                                    connection_pool=r.connection_pool,  # type: ignore[arg-type]
                                    key_prefix=RATE_PREFIX)
        return cls(r=r, limiter=AsyncMovingWindowRateLimiter(storage))


def _key_lookup(p: redis.client.Pipeline | aioredis.client.Pipeline, token: str | None
                ) -> None:
    """Queue in ``p`` what :meth:`Access.caller` reads: whether any key was ever added,
    and the record of ``token``'s digest (when there is a token)."""
    p.exists(API_KEY_NAMES)
    if token is not None:
        p.hget(API_KEYS, key_digest(token))


# Keys remembered as over their rate, per process (each entry lives one window at most).
FULL_KEYS_KEPT = 10_000


def _over_rate(name: str, status: RateStatus) -> RateLimitedError:
    wait = max(1, status.reset_s)
    return RateLimitedError(
        f"API key {name!r} is over its rate of {status.limit} requests per "
        f"{status.window_s} s; retry in {wait} s", retry_after_s=wait,
        rate_headers=status.headers())
