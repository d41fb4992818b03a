"""ASGI middleware: the request id, the access log line and the HTTP metrics of every
request (docs/decisions.md §23).

The request id is the client's ``X-Request-ID`` when it is tame (see
:func:`app.core.logging.new_request_id`), else a new one; it is answered in
``X-Request-ID`` and is on every log record written while the request is served. Routes
are labelled by their template (``/v1/jobs/{job_id}``), never the path, so the series stay
few whatever ids clients send; a path no route matches is ``unmatched``.
"""

from __future__ import annotations

import logging
import time

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.core.logging import new_request_id, request_id
from app.service.metrics import HTTP_REQUESTS, HTTP_SECONDS
from app.service.store import JOB_ID

access = logging.getLogger("dttgf.access")

_LOCATION = b"/v1/jobs/"
_QUIET = frozenset({"/healthz", "/readyz", "/metrics"})


def route_template(scope: Scope, mounts: tuple[str, ...] = ()) -> str:
    """The path template of the route that served ``scope``: a mounted app's files are
    ``<mount>/{path}`` (FastAPI does not name a mount in the scope), ``unmatched`` when no
    route matched."""
    route = scope.get("route")
    path = getattr(route, "path", None)
    if isinstance(path, str):
        return path or "/"
    req = scope.get("path", "")
    for m in mounts:
        if req.startswith(m + "/"):
            return m + "/{path}"
    return "unmatched"


class Observe:
    """Request id, access log and metrics for every HTTP request of the app."""

    def __init__(self, app: ASGIApp, access_log: bool = True,
                 mounts: tuple[str, ...] = ()) -> None:
        self.app = app
        self.access_log = access_log
        self.mounts = mounts

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        client_id = None
        for k, v in scope.get("headers") or ():
            if k == b"x-request-id":
                client_id = v.decode("latin-1")
                break
        rid = new_request_id(client_id)
        token = request_id.set(rid)
        t0 = time.perf_counter()
        status = 500
        job = None

        async def observed(msg: Message) -> None:
            nonlocal status, job
            if msg["type"] == "http.response.start":
                status = int(msg["status"])
                headers = list(msg.get("headers") or ())
                for k, v in headers:
                    # A submit names its new job in Location: the access line carries it.
                    if k == b"location" and v.startswith(_LOCATION):
                        job = v[len(_LOCATION):].decode("latin-1")
                headers.append((b"x-request-id", rid.encode("latin-1")))
                msg = {**msg, "headers": headers}
            await send(msg)

        try:
            await self.app(scope, receive, observed)
        finally:
            seconds = time.perf_counter() - t0
            method = scope.get("method", "?")
            route = route_template(scope, self.mounts)
            HTTP_REQUESTS.labels(method=method, route=route, status=str(status)).inc()
            HTTP_SECONDS.labels(method=method, route=route).observe(seconds)
            if self.access_log:
                if job is None:
                    job = (scope.get("path_params") or {}).get("job_id")
                extra = {"method": method, "route": route, "status": status,
                         "duration_ms": round(seconds * 1e3, 3),
                         "job_id": job if isinstance(job, str) and JOB_ID.fullmatch(job)
                         else None}
                # Probes and scrapes come every few seconds: kept out of the INFO log.
                level = logging.DEBUG if route in _QUIET else logging.INFO
                access.log(level, "%s %s %d %.1f ms", method, route, status, seconds * 1e3,
                           extra=extra)
            request_id.reset(token)
