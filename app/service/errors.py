"""Service errors, and the one mapping of every dttgf error to HTTP and gRPC codes.

All service errors derive from :class:`dttgf_core.errors.DTTGFError`, so the
library's hierarchy is the service's too; REST and gRPC translate with
:func:`http_status` and :func:`grpc_code_name` and nowhere else.
"""

from __future__ import annotations

import logging
import math

from dttgf_core.errors import DTTGFError, InvalidInputError, TooLargeError

log = logging.getLogger("dttgf.service")


class BadRequestError(DTTGFError):
    """The request could not be parsed at all (malformed JSON, wrong content type)."""


class JobNotFoundError(DTTGFError):
    def __init__(self, job_id: str, detail: str | None = None) -> None:
        self.job_id = job_id
        super().__init__(detail or f"no job with id {job_id!r}")


class JobLostError(JobNotFoundError):
    """What is left of a job's state is incomplete (Redis lost its data while the job
    lived): reported as not found, with the reason, never as a server error."""

    def __init__(self, job_id: str) -> None:
        super().__init__(job_id, f"job {job_id!r} was lost: Redis no longer holds its state "
                                 "(restarted or flushed without persistence); submit it again")


class ResultNotReadyError(DTTGFError):
    def __init__(self, job_id: str, status: str, reason: str | None = None) -> None:
        self.job_id = job_id
        self.status = status
        msg = f"job {job_id} is {status}; its result is not available"
        super().__init__(f"{msg}: {reason}" if reason else msg)


class BestTourNotReadyError(ResultNotReadyError):
    """No best tour was published yet (GET /v1/jobs/{id}/best): 409 like a result
    that is not ready."""

    def __init__(self, job_id: str, status: str) -> None:
        self.job_id = job_id
        self.status = status
        DTTGFError.__init__(
            self, f"job {job_id} is {status}; no best tour has been published yet "
            "(its worker publishes one once the search has a tour: fetch it again when "
            "progress.tour_version > 0)")


class UnauthorizedError(DTTGFError):
    """No API key, or one that is unknown or revoked, while keys are in use (401 with
    ``WWW-Authenticate: Bearer``; gRPC UNAUTHENTICATED). The message never repeats the
    key."""


class RateLimitedError(DTTGFError):
    """An API key is over one of its limits (429 / RESOURCE_EXHAUSTED): here its request
    rate. ``retry_after_s`` says when to retry (``Retry-After``; gRPC RetryInfo);
    ``rate_headers`` are the key's RateLimit fields, when the refusal is its rate's."""

    def __init__(self, message: str, *, retry_after_s: float,
                 rate_headers: dict[str, str] | None = None) -> None:
        self.retry_after_s = retry_after_s
        self.rate_headers = rate_headers or {}
        super().__init__(message)


class QuotaExceededError(RateLimitedError):
    """An API key holds as many queued or running jobs, or as much queued work, as its
    limits allow; ``retry_after_s`` estimates when one of its jobs makes room."""


class IdempotencyInProgressError(DTTGFError):
    """The first request with this Idempotency-Key is still being processed (409, as the
    IETF draft says; gRPC ABORTED): retry shortly and get its job."""

    def __init__(self, message: str, *, retry_after_s: float = 1.0) -> None:
        self.retry_after_s = retry_after_s
        super().__init__(message)


class IdempotencyMismatchError(InvalidInputError):
    """The Idempotency-Key was used with a different request (422, as the IETF draft
    says; gRPC INVALID_ARGUMENT)."""


class UnsupportedMediaTypeError(BadRequestError):
    """The body's Content-Type is not one the endpoint reads."""


class ServiceUnavailableError(DTTGFError):
    """The service cannot take the request now (503 / UNAVAILABLE): Redis is unreachable
    or full, no worker answered in time, the queue or the synchronous solves are full.

    ``retry_after_s`` is when to try again: the REST handler sends it as ``Retry-After``
    (whole seconds, at least 1) and the gRPC mapping as the trailing metadata
    ``retry-after`` (:func:`retry_after`)."""

    def __init__(self, message: str, *, retry_after_s: float | None = None) -> None:
        self.retry_after_s = retry_after_s
        super().__init__(message)


class StoreUnavailableError(ServiceUnavailableError):
    """Redis (the job store) cannot be reached or refused the command. The client is
    told only that; the Redis error itself goes to the log (:func:`store_error`)."""


class StoreFullError(StoreUnavailableError):
    """Redis reached its ``maxmemory`` (policy noeviction) and refuses writes."""


class QueueFullError(ServiceUnavailableError):
    """The job queue holds as many jobs, or as much work, as the settings allow
    (``max_queued_jobs``, ``max_queued_work``); ``retry_after_s`` estimates when a
    place frees up."""


class SyncBusyError(ServiceUnavailableError):
    """As many synchronous solves as ``sync_max_concurrent`` run in this process."""


# What a client is told when Redis fails (the details are logged, never shown).
STORE_UNREACHABLE = "the job store is unreachable; retry later"
STORE_FULL = ("the job store is full (Redis reached its maxmemory); retry later, when "
              "finished jobs have expired, or ask the operator to raise Redis's maxmemory")


def store_error(exc: BaseException, retry_after_s: float | None = None) -> StoreUnavailableError:
    """The client-facing error for a Redis failure ``exc``, which is logged here with its
    details (host, port, Redis's own message): raise the result ``from None``."""
    import redis

    if isinstance(exc, redis.exceptions.OutOfMemoryError):
        log.error("redis refused a write: %s", exc)
        return StoreFullError(STORE_FULL, retry_after_s=retry_after_s)
    log.error("redis error: %s: %s", type(exc).__name__, exc)
    return StoreUnavailableError(STORE_UNREACHABLE, retry_after_s=retry_after_s)


_HTTP: list[tuple[type[BaseException], int]] = [
    (TooLargeError, 413),
    (InvalidInputError, 422),
    (UnsupportedMediaTypeError, 415),
    (BadRequestError, 400),
    (UnauthorizedError, 401),
    (JobNotFoundError, 404),
    (ResultNotReadyError, 409),
    (IdempotencyInProgressError, 409),
    (RateLimitedError, 429),
    (ServiceUnavailableError, 503),
]
_GRPC: list[tuple[type[BaseException], str]] = [
    (TooLargeError, "RESOURCE_EXHAUSTED"),
    (InvalidInputError, "INVALID_ARGUMENT"),
    (BadRequestError, "INVALID_ARGUMENT"),
    (UnauthorizedError, "UNAUTHENTICATED"),
    (JobNotFoundError, "NOT_FOUND"),
    (ResultNotReadyError, "FAILED_PRECONDITION"),
    (IdempotencyInProgressError, "ABORTED"),
    (RateLimitedError, "RESOURCE_EXHAUSTED"),
    (ServiceUnavailableError, "UNAVAILABLE"),
]

TITLES = {400: "Bad request", 401: "Unauthorized", 403: "Forbidden", 404: "Not found",
          405: "Method not allowed", 409: "Conflict", 413: "Too large",
          415: "Unsupported media type", 422: "Invalid input", 429: "Too many requests",
          500: "Internal error", 503: "Service unavailable"}


def http_status(exc: BaseException) -> int:
    for cls, code in _HTTP:
        if isinstance(exc, cls):
            return code
    return 500


def grpc_code_name(exc: BaseException) -> str:
    for cls, code in _GRPC:
        if isinstance(exc, cls):
            return code
    return "INTERNAL"


def retry_after(exc: BaseException) -> int | None:
    """Whole seconds a client should wait before retrying (None: no advice), for the
    ``Retry-After`` header and the gRPC ``retry-after`` trailing metadata."""
    s = getattr(exc, "retry_after_s", None)
    if s is None or not math.isfinite(s):
        return None
    return max(1, math.ceil(s))


def error_field(exc: BaseException) -> str | None:
    return getattr(exc, "field", None)


def field_path(loc: tuple | list) -> str:
    """A pydantic error location as a field path: ("body", "sites", 3, "lat") -> sites[3].lat,
    ("query", "limit") -> limit (query parameters are named as the service names them)."""
    out = ""
    for k, p in enumerate(loc):
        if k == 0 and p in ("body", "query"):
            continue
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out or "body"
