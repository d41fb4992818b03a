"""Logging of the API, gRPC and worker processes: one line per record on stderr, JSON
(``DTTGF_LOG_FORMAT=json``, the default: python-json-logger) or text, each with the
request id and job id of the work it belongs to (docs/decisions.md §23).

The ids travel in context variables: the API's middleware and the gRPC interceptor set
the request id, the worker sets the job id while it runs a job. anyio runs a thread's
function in a copy of the caller's context, so code run off the event loop logs the
request's id too. What is logged is ours to choose: never a request body (coordinates),
never a header (``Authorization``), only ids, routes, statuses and durations.
"""

from __future__ import annotations

import contextvars
import logging
import re
import sys
import uuid

from pythonjsonlogger.json import JsonFormatter

request_id: contextvars.ContextVar[str | None] = contextvars.ContextVar(
    "dttgf_request_id", default=None)
job_id: contextvars.ContextVar[str | None] = contextvars.ContextVar(
    "dttgf_job_id", default=None)

# A client's X-Request-ID is kept when it is this tame (it ends up in logs and headers);
# anything else is replaced by a fresh one.
_CLIENT_ID = re.compile(r"[A-Za-z0-9._:-]{1,128}")


def new_request_id(client: str | None = None) -> str:
    """``client``'s request id when it is safe to log and echo, else a new uuid4 hex."""
    if client and _CLIENT_ID.fullmatch(client):
        return client
    return uuid.uuid4().hex


class ContextFilter(logging.Filter):
    """Puts the current request id and job id on every record (None when there is none)."""

    def filter(self, record: logging.LogRecord) -> bool:
        if not hasattr(record, "request_id"):
            record.request_id = request_id.get()
        if not hasattr(record, "job_id"):
            record.job_id = job_id.get()
        return True


class TextFormatter(logging.Formatter):
    """``time level logger message [request_id=... job_id=...]``."""

    def __init__(self) -> None:
        super().__init__("%(asctime)s %(levelname)s %(name)s %(message)s")

    def format(self, record: logging.LogRecord) -> str:
        line = super().format(record)
        ids = [f"{k}={getattr(record, k)}" for k in ("request_id", "job_id")
               if getattr(record, k, None)]
        return f"{line} [{' '.join(ids)}]" if ids else line


def formatter(fmt: str) -> logging.Formatter:
    if fmt == "text":
        return TextFormatter()
    return JsonFormatter("%(asctime)s %(levelname)s %(name)s %(message)s",
                         rename_fields={"asctime": "time", "levelname": "level",
                                        "name": "logger"})


# uvicorn's loggers keep handlers of their own (text); ours replace them, and its access
# log is off: the API writes its own access line (app/api/observe.py).
_UVICORN = ("uvicorn", "uvicorn.error", "uvicorn.access")


def configure_logging(fmt: str = "json", level: str = "INFO") -> None:
    """One stderr handler on the root logger in ``fmt`` (``json`` or ``text``), replacing
    any this function installed before (an app may be created more than once)."""
    root = logging.getLogger()
    for h in list(root.handlers):
        if getattr(h, "_dttgf", False):
            root.removeHandler(h)
    handler = logging.StreamHandler(sys.stderr)
    handler._dttgf = True  # type: ignore[attr-defined]
    handler.setFormatter(formatter(fmt))
    handler.addFilter(ContextFilter())
    root.addHandler(handler)
    root.setLevel(level.upper())
    for name in _UVICORN:
        lg = logging.getLogger(name)
        lg.handlers = []
        lg.propagate = True
    logging.getLogger("uvicorn.access").disabled = True
