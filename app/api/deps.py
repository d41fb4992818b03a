"""FastAPI dependencies: the app's settings, its shared service object, and the plan
request body read off the event loop."""

from __future__ import annotations

import asyncio
import email.message
import weakref
from collections.abc import Callable
from typing import Any, TypeVar

import anyio
import anyio.to_thread
from fastapi import Request
from fastapi.exceptions import RequestValidationError
from pydantic import ValidationError

from app.core.config import Settings
from app.service.access import Caller
from app.service.errors import BadRequestError, RateLimitedError
from app.service.jobs import PlannerService
from app.service.schemas import PlanRequest
from app.service.store import connect

# Threads that read plan bodies at once (CPU and memory bound: at most this many bodies
# are being counted and validated together), and that run readiness checks. Neither
# shares the limiter of FastAPI's thread pool, so neither waits behind its 40 threads.
BODY_READERS = 4
PROBES = 2
# Plan bodies up to this many bytes (about 100 sites) are parsed, validated and submitted
# on the event loop (docs/decisions.md §26): for them the wake-up of a thread and its wait
# for the GIL cost about as much as the work. Validation grows with the sites and holds
# the loop while it runs, so larger bodies go to the body readers' threads, which also
# keep a flood of big bodies off the loop.
INLINE_BODY_BYTES = 4 * 1024

T = TypeVar("T")


async def get_service(request: Request) -> PlannerService:
    """One PlannerService (one Redis connection pool) per app, created on first use.
    Async so that FastAPI resolves it on the event loop, not in a thread of its pool."""
    return service_of(request)


def service_of(request: Request) -> PlannerService:
    """:func:`get_service` for callers outside dependency injection (middleware)."""
    state = request.app.state
    svc = getattr(state, "service", None)
    if svc is None:
        settings: Settings = state.settings
        svc = state.service = PlannerService(connect(settings), settings)
    return svc


async def authorize(request: Request) -> Caller | None:
    """The API key of a /v1 request (None: no key exists, the service is open), its
    request counted against the key's rate: 401 or 429 otherwise. The key's RateLimit
    fields go in ``request.state`` for :class:`app.api.main.RateLimitHeaders`, which adds
    them to whatever response the request gets. A key this process knows to be over its
    rate is refused without Redis; otherwise the Redis round trips (one, two more for a
    key's rate) are made on the event loop by its asyncio client (docs/decisions.md §26)."""
    svc = service_of(request)
    header = request.headers.get("authorization")
    try:
        caller, rate = await svc.authorize_async(header)
    except RateLimitedError as exc:
        request.state.ratelimit = exc.rate_headers
        raise
    if rate is not None:
        request.state.ratelimit = rate.headers()
    return caller


def owner(caller: Caller | None) -> str | None:
    """The name a caller's jobs are kept under (None: open mode, every job)."""
    return caller.name if caller is not None else None


_LIMITERS: weakref.WeakKeyDictionary[Any, dict[str, anyio.CapacityLimiter]] = \
    weakref.WeakKeyDictionary()


def limiter(name: str, size: int) -> anyio.CapacityLimiter:
    """The capacity limiter ``name`` of the running event loop (one set per loop: a test
    client runs the app on a loop of its own)."""
    per_loop = _LIMITERS.setdefault(asyncio.get_running_loop(), {})
    lim = per_loop.get(name)
    if lim is None:
        lim = per_loop[name] = anyio.CapacityLimiter(size)
    return lim


def _is_json(content_type: str | None) -> bool:
    if not content_type:
        return False
    msg = email.message.Message()
    msg["content-type"] = content_type
    sub = msg.get_content_subtype()
    return msg.get_content_maintype() == "application" and (sub == "json" or
                                                            sub.endswith("+json"))


async def plan_bytes(request: Request) -> bytes:
    """The body of a plan request, read whole (at most the body limit: BodyLimit) and
    checked to be JSON; not parsed (:func:`run_plan` does that off the event loop)."""
    body = await request.body()
    if not body:
        raise RequestValidationError([{"type": "missing", "loc": ("body",),
                                       "msg": "Field required", "input": None}])
    if not _is_json(request.headers.get("content-type")):
        raise RequestValidationError([{
            "type": "model_attributes_type", "loc": ("body",),
            "msg": "expected a JSON object (Content-Type: application/json)", "input": None}])
    return body


async def run_plan(request: Request, body: bytes, fn: Callable[[PlanRequest], T], *,
                   sync: bool = False) -> T:
    """``fn`` of the PlanRequest in ``body``: its sites counted while the JSON is streamed
    (413 past ``max_sites``, before any model is built), then validated, then ``fn`` (a
    submit), all in one thread of the body readers' limiter: one hop off the event loop
    a request, not one to parse and another to submit."""
    svc = service_of(request)
    try:
        return await anyio.to_thread.run_sync(
            lambda: fn(svc.read_plan(body, sync=sync)),
            limiter=limiter("body", BODY_READERS))
    except ValidationError as exc:
        raise plan_error(exc, body) from None


def read_plan_inline(request: Request, body: bytes) -> PlanRequest:
    """The PlanRequest of a job's ``body`` (at most :data:`INLINE_BODY_BYTES`), parsed on
    the event loop, with :func:`run_plan`'s limits and errors."""
    try:
        return service_of(request).read_plan(body)
    except ValidationError as exc:
        raise plan_error(exc, body) from None


def plan_error(exc: ValidationError, body: bytes) -> Exception:
    """The answer to a plan body that did not validate: 400 for one that is not UTF-8,
    else a 422 naming the fields."""
    errors = exc.errors(include_url=False)
    if errors and errors[0].get("type") == "json_invalid":
        try:
            body.decode("utf-8")
        except UnicodeDecodeError:
            return BadRequestError("the body could not be read: send UTF-8 JSON "
                                   "(application/json)")
    return RequestValidationError(errors)


async def sync_plan_body(request: Request) -> PlanRequest:
    """The PlanRequest of a synchronous solve, read as :func:`run_plan` reads a job's, with
    the synchronous limit (``sync_max_sites``)."""
    return await run_plan(request, await plan_bytes(request), lambda req: req, sync=True)
