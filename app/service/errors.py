"""Service errors, and the one mapping of every dttgf error to HTTP and gRPC codes.

All service errors derive from :class:`dttgf_core.errors.DTTGFError`, so the
library's hierarchy is the service's too; REST and gRPC translate with
:func:`http_status` and :func:`grpc_code_name` and nowhere else.
"""

from __future__ import annotations

from dttgf_core.errors import DTTGFError, InvalidInputError, TooLargeError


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


class UnsupportedMediaTypeError(BadRequestError):
    """The body's Content-Type is not one the endpoint reads."""


class ServiceUnavailableError(DTTGFError):
    """Redis is unreachable, or no worker answered in time."""


_HTTP: list[tuple[type[BaseException], int]] = [
    (TooLargeError, 413),
    (InvalidInputError, 422),
    (UnsupportedMediaTypeError, 415),
    (BadRequestError, 400),
    (JobNotFoundError, 404),
    (ResultNotReadyError, 409),
    (ServiceUnavailableError, 503),
]
_GRPC: list[tuple[type[BaseException], str]] = [
    (TooLargeError, "RESOURCE_EXHAUSTED"),
    (InvalidInputError, "INVALID_ARGUMENT"),
    (BadRequestError, "INVALID_ARGUMENT"),
    (JobNotFoundError, "NOT_FOUND"),
    (ResultNotReadyError, "FAILED_PRECONDITION"),
    (ServiceUnavailableError, "UNAVAILABLE"),
]

TITLES = {400: "Bad request", 404: "Not found", 409: "Conflict", 413: "Too large",
          415: "Unsupported media type", 422: "Invalid input", 503: "Service unavailable",
          500: "Internal error"}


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
