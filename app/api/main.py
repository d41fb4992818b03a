"""The FastAPI application: routes, RFC 9457 problem responses, body-size limit, and the
API documentation served offline (/docs, /redoc: every asset from this process)."""

from __future__ import annotations

import logging
from typing import Any

import anyio
import anyio.to_thread
from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.responses import JSONResponse
from fastapi_offline import FastAPIOffline
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.middleware.gzip import GZipMiddleware
from starlette.responses import Response
from starlette.routing import BaseRoute, Match, Mount
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.api.console import mount_console
from app.api.deps import PROBES, limiter, service_of
from app.api.observe import Observe
from app.api.problems import component_schemas, problem, problems
from app.api.routes import router
from app.core.config import Settings, get_settings
from app.core.logging import configure_logging
from app.service.errors import (
    ServiceUnavailableError,
    UnauthorizedError,
    error_field,
    field_path,
    http_status,
    retry_after,
)
from app.service.metrics import exposition
from app.service.metrics import registry as metrics_registry
from app.service.schemas import PlanRequest
from dttgf_core import __version__
from dttgf_core.errors import DTTGFError

log = logging.getLogger("dttgf.api")

__all__ = ["create_app", "problem"]

DESCRIPTION = """Plans patrols over large site sets with DTTGF: one closed tour from home, or
the routes (sorties) of a fleet with range and waypoint limits, exported as GeoJSON,
QGroundControl `.plan`, MAVLink waypoint lists or CSV.

Submit a job (`POST /v1/jobs`), watch it (`GET /v1/jobs/{job_id}`), fetch its result
(`GET /v1/jobs/{job_id}/result`). Sites are either all geographic (`lat`, `lon` in WGS84
degrees; lengths are geodesic metres) or all planar (`x`, `y` in metres). Every error is an
RFC 9457 problem (`application/problem+json`) whose `detail` names the field and the site.
The same operations are served over gRPC (`proto/dttgf/v1/route_planner.proto`)."""

TAGS = [
    {"name": "jobs", "description": "Submit planning jobs, watch their progress, fetch "
     "their results and mission files, cancel them."},
    {"name": "plans", "description": "Plan a small site set synchronously."},
    {"name": "sites", "description": "Read a CSV or GeoJSON site file into a request's "
     "sites, with every rejected row and why."},
    {"name": "catalog", "description": "The sub-solvers and decoders this server offers, "
     "with their parameters."},
    {"name": "health", "description": "Liveness and readiness probes."},
]


class BodyLimit:
    """ASGI middleware: 413 for bodies above ``limit`` bytes, by header or while streaming."""

    def __init__(self, app: ASGIApp, limit: int) -> None:
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        length = headers.get(b"content-length")
        if length is not None and length.isdigit() and int(length) > self.limit:
            await problem(413, f"body of {int(length)} bytes exceeds the limit of "
                          f"{self.limit} bytes", field="body")(scope, receive, send)
            return
        seen = 0

        async def limited() -> Message:
            nonlocal seen
            msg = await receive()
            if msg["type"] == "http.request":
                seen += len(msg.get("body", b""))
                if seen > self.limit:
                    raise _TooLargeError
            return msg

        try:
            await self.app(scope, limited, send)
        except _TooLargeError:
            await problem(413, f"body exceeds the limit of {self.limit} bytes",
                          field="body")(
                scope, receive, send)


class _TooLargeError(Exception):
    pass


def leaf_routes(routes: list[BaseRoute]) -> list[BaseRoute]:
    """``routes`` with each included router replaced by its own routes, recursively (this
    FastAPI keeps an ``include_router`` as one route that matches for any of its routes,
    ``original_router``; the included router here has no prefix of its own)."""
    out: list[BaseRoute] = []
    for route in routes:
        inner = getattr(route, "original_router", None)
        out.extend(leaf_routes(inner.routes) if inner is not None else [route])
    return out


def label_route(scope: Scope, routes: list[BaseRoute]) -> None:
    """Put in ``scope`` the route of ``routes`` (leaf routes: :func:`leaf_routes`) that
    the router would pick for it (a full match, else the first partial one) and its path
    parameters, for a request answered before routing: its metrics and access line then
    name ``/v1/jobs``, not ``unmatched``, and a job route's line its job id."""
    partial = None
    for route in routes:
        match, child = route.matches(scope)
        if match is Match.FULL:
            scope["route"] = route
            scope.update(child)
            return
        if match is Match.PARTIAL and partial is None:
            partial = (route, child)
    if partial is not None:
        scope["route"] = partial[0]
        scope.update(partial[1])


class RefuseFullKeys:
    """ASGI middleware: a /v1 request of a key this process knows to be over its rate
    (:meth:`PlannerService.refused`, no Redis) is answered 429 here, before routing,
    dependencies and the body: a flooding key's requests then cost as little as an API
    process can answer them for, which leaves the CPU to the other keys. The refused
    request is labelled with its route all the same (:func:`label_route`: a few regex
    matches, on this path only)."""

    def __init__(self, app: ASGIApp, routes: list[BaseRoute]) -> None:
        self.app = app
        self.routes = leaf_routes(routes)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and scope["path"].startswith("/v1/"):
            header = None
            for k, v in scope.get("headers") or ():
                if k == b"authorization":
                    header = v.decode("latin-1")
                    break
            if header is not None:
                over = service_of(Request(scope)).refused(header)
                if over is not None:
                    label_route(scope, self.routes)
                    resp = problem(429, str(over))
                    resp.headers["Retry-After"] = str(retry_after(over))
                    for k, v in over.rate_headers.items():
                        resp.headers[k] = v
                    await resp(scope, receive, send)
                    return
        await self.app(scope, receive, send)


class RateLimitHeaders:
    """ASGI middleware: the RateLimit fields of a keyed caller (put in the request's state
    by :func:`app.api.deps.authorize`) on every response it gets, errors included."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        # Made here: the request's state must be this dict, not one made in a copy of scope.
        state = scope.setdefault("state", {})

        async def with_fields(msg: Message) -> None:
            fields = state.get("ratelimit")
            if msg["type"] == "http.response.start" and fields:
                msg["headers"] = [*msg.get("headers", []),
                                  *((k.lower().encode(), v.encode()) for k, v in fields.items())]
            await send(msg)

        await self.app(scope, receive, with_fields)


# The documentation pages may load only what this server serves: ReDoc's bundle would
# otherwise fetch its "powered by" logo from cdn.redoc.ly. Inline scripts and styles are
# the pages' own (FastAPI's HTML); ReDoc's search runs in a blob: worker.
DOCS_CSP = ("default-src 'self'; script-src 'self' 'unsafe-inline'; style-src 'self' "
            "'unsafe-inline'; img-src 'self' data:; font-src 'self' data:; "
            "worker-src 'self' blob:; connect-src 'self'")


class DocsPolicy:
    """ASGI middleware: a Content-Security-Policy of this origin only on the docs pages."""

    def __init__(self, app: ASGIApp, paths: tuple[str, ...]) -> None:
        self.app = app
        self.paths = paths

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope.get("path") not in self.paths:
            await self.app(scope, receive, send)
            return

        async def with_policy(msg: Message) -> None:
            if msg["type"] == "http.response.start":
                msg.setdefault("headers", [])
                msg["headers"] = [*msg["headers"],
                                  (b"content-security-policy", DOCS_CSP.encode())]
            await send(msg)

        await self.app(scope, receive, with_policy)


# The methods a route may take, probed one by one (OPTIONS is answered for every route).
_METHODS = ("GET", "HEAD", "POST", "PUT", "PATCH", "DELETE")


def allowed_methods(routes: list[BaseRoute], path: str) -> list[str]:
    """Every method of every route whose path matches ``path``, and OPTIONS (which every
    route answers), sorted: the ``Allow`` of a 405 and of an OPTIONS answer. Empty when
    no route matches. Asks each route through Starlette's own matching (``matches``), so
    routers included in the app count; a mount (the docs' static files) takes GET, HEAD."""
    methods: set[str] = set()
    for method in _METHODS:
        scope = {"type": "http", "method": method, "path": path, "root_path": "",
                 "headers": [], "query_string": b""}
        for route in routes:
            if route.matches(scope)[0] is Match.FULL:
                methods |= {"GET", "HEAD"} if isinstance(route, Mount) else {method}
                break
    return sorted(methods | {"OPTIONS"}) if methods else []


class Options:
    """ASGI middleware: ``OPTIONS`` on any route's path is a 204 whose ``Allow`` lists
    every method of every route on that path (an unknown path falls through to 404)."""

    def __init__(self, app: ASGIApp, routes: list[BaseRoute]) -> None:
        self.app = app
        self.routes = routes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http" and scope["method"] == "OPTIONS":
            allow = allowed_methods(self.routes, scope["path"])
            if allow:
                await Response(status_code=204, headers={"Allow": ", ".join(allow)})(
                    scope, receive, send)
                return
        await self.app(scope, receive, send)


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()
    configure_logging(settings.log_format, settings.log_level)
    # Swagger UI and ReDoc from the package's own copies (fastapi-offline), so /docs works
    # on a host without internet; no validator badge (it would call validator.swagger.io).
    app = FastAPIOffline(title="dttgf route planner", version=__version__,
                         description=DESCRIPTION, openapi_tags=TAGS,
                         swagger_ui_parameters={"validatorUrl": None})
    app.state.settings = settings
    app.include_router(router)
    mount_console(app, settings)
    app.add_middleware(Options, routes=app.router.routes)
    app.add_middleware(BodyLimit, limit=settings.body_limit())
    app.add_middleware(DocsPolicy, paths=("/docs", "/redoc"))
    app.add_middleware(RateLimitHeaders)
    app.add_middleware(RefuseFullKeys, routes=app.router.routes)
    if settings.gzip_min_bytes:
        # Results and files run to megabytes of JSON and text; level 5 compresses them
        # about as well as 9 in a fraction of the CPU. Starlette leaves event streams
        # and already-compressed types (zip, images) alone.
        app.add_middleware(GZipMiddleware, minimum_size=settings.gzip_min_bytes,
                           compresslevel=5)
    # Outermost: it sees the final status and the matched route of every request.
    app.add_middleware(Observe, access_log=settings.access_log, mounts=tuple(
        r.path for r in app.router.routes if isinstance(r, Mount)))

    @app.exception_handler(DTTGFError)
    async def _dttgf_error(request: Request, exc: DTTGFError) -> JSONResponse:
        status = http_status(exc)
        field = error_field(exc)
        extra = {"field": field} if field else {}
        resp = problem(status, str(exc), **extra)
        # 503s (and 429s) say when to retry: one mapping, errors.retry_after.
        wait = retry_after(exc)
        if wait is not None:
            resp.headers["Retry-After"] = str(wait)
        if isinstance(exc, UnauthorizedError):
            resp.headers["WWW-Authenticate"] = 'Bearer realm="dttgf"'
        return resp

    @app.exception_handler(Exception)
    async def _internal(request: Request, exc: Exception) -> JSONResponse:
        # Never the exception's text: it may name hosts, files or internals.
        log.error("internal error on %s %s", request.method, request.url.path,
                  exc_info=exc)
        return problem(500, "internal error; the operator's log has the details")

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        # Unknown routes (404), wrong methods (405) and bodies the framework cannot read
        # (400) answer problem+json like every other error.
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        if exc.status_code == 400 and detail == "There was an error parsing the body":
            detail = "the body could not be read: send UTF-8 JSON (application/json)"
        elif exc.status_code == 404 and detail == "Not Found":
            detail = f"no route {request.url.path}"
        elif exc.status_code == 405:
            detail = f"{request.method} is not allowed on {request.url.path}"
        resp = problem(exc.status_code, detail)
        for k, v in (exc.headers or {}).items():
            resp.headers[k] = v
        if exc.status_code == 405:
            # Starlette names the methods of the first route on the path only (GET of
            # /v1/jobs/{id}, not its DELETE): every route's, and OPTIONS.
            allow = allowed_methods(request.app.router.routes, request.url.path)
            if allow:
                resp.headers["Allow"] = ", ".join(allow)
        return resp

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [{"field": field_path(e.get("loc", ())), "message": e.get("msg", ""),
                   "type": e.get("type", "")} for e in exc.errors()]
        if any(e["type"] == "json_invalid" for e in errors):
            return problem(400, "the body is not valid JSON: " + errors[0]["message"],
                           errors=errors)
        first = errors[0] if errors else {"field": "body", "message": "invalid"}
        if first["field"] == "body" and first.get("type") == "model_attributes_type":
            first = {**first, "message": "expected a JSON object (Content-Type: "
                     "application/json)"}
        return problem(422, f"{first['field']}: {first['message']}", field=first["field"],
                       errors=errors)

    @app.get("/healthz", tags=["health"])
    async def healthz() -> dict[str, str]:
        """Liveness: the API process is up (it checks nothing else). Answered on the event
        loop, never behind the thread pool that request handlers and sync solves share."""
        return {"status": "ok"}

    @app.get("/readyz", tags=["health"], responses=problems(503))
    async def readyz(request: Request) -> dict[str, Any]:
        """Readiness: Redis is reachable and at least one worker is alive; with the
        number of live workers and the queued and running job counts (no worker names:
        they carry hostnames and PIDs). Open to everyone, like /healthz. 503 when the checks take
        longer than DTTGF_READY_TIMEOUT_S (they run in threads of their own, never behind
        the thread pool of the request handlers)."""
        svc = service_of(request)
        timeout = settings.ready_timeout_s
        try:
            with anyio.fail_after(timeout):
                doc = await anyio.to_thread.run_sync(svc.ready, abandon_on_cancel=True,
                                                     limiter=limiter("probe", PROBES))
        except TimeoutError:
            log.warning("readiness checks took more than %.1f s", timeout)
            raise ServiceUnavailableError(
                f"the readiness checks took more than {timeout:g} s (the job store is slow "
                "or unreachable); retry later", retry_after_s=settings.retry_after_s) from None
        return {"status": "ready", **doc}

    @app.get("/metrics", include_in_schema=False)
    def metrics(request: Request) -> Response:
        """Prometheus metrics: this host's API processes, gRPC server and workers summed
        (PROMETHEUS_MULTIPROC_DIR, set by dttgf serve), and the job counts in Redis."""
        reg = getattr(app.state, "metrics_registry", None)
        if reg is None:
            svc = service_of(request)
            reg = app.state.metrics_registry = metrics_registry(svc.r, settings)
        body, content_type = exposition(reg)
        return Response(body, media_type=content_type)

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            doc = get_openapi(title=app.title, version=app.version,
                              description=app.description, routes=app.routes,
                              tags=app.openapi_tags)
            schemas = doc.setdefault("components", {}).setdefault("schemas", {})
            schemas.update(component_schemas())
            # The plan body is read by a dependency (app/api/deps.py), so FastAPI does not
            # see its model: PlanRequest and the models it refers to, as FastAPI would.
            plan = PlanRequest.model_json_schema(ref_template="#/components/schemas/{model}")
            for name, sub in plan.pop("$defs", {}).items():
                schemas.setdefault(name, sub)
            schemas.setdefault("PlanRequest", plan)
            # FastAPI documents its own 422 as HTTPValidationError JSON; this API answers
            # every error as a Problem (the handlers above), so the document says so.
            for ops in doc["paths"].values():
                for op in ops.values():
                    for code, resp in op.get("responses", {}).items():
                        if code.isdigit() and int(code) >= 400:
                            resp.update(problems(int(code))[int(code)])
            for name in ("HTTPValidationError", "ValidationError"):
                schemas.pop(name, None)
            # API keys (docs/decisions.md §22): optional ({}) while the server has none,
            # so one document serves both modes; Swagger UI gets its "Authorize" button.
            doc["components"]["securitySchemes"] = {"apiKey": {
                "type": "http", "scheme": "bearer", "description": "an API key of `dttgf "
                "keys add`; needed on every /v1 operation once the server has any key"}}
            for path, ops in doc["paths"].items():
                if path.startswith("/v1/"):
                    for op in ops.values():
                        op["security"] = [{}, {"apiKey": []}]
            app.openapi_schema = doc
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
    return app
