"""The FastAPI application: routes, RFC 9457 problem responses, body-size limit."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.api.console import mount_console
from app.api.deps import get_service
from app.api.routes import router
from app.core.config import Settings, get_settings
from app.service.errors import TITLES, error_field, field_path, http_status
from dttgf_core import __version__
from dttgf_core.errors import DTTGFError


def problem(status: int, detail: str, **extra: Any) -> JSONResponse:
    body = {"type": "about:blank", "title": TITLES.get(status, "Error"), "status": status,
            "detail": detail, **extra}
    return JSONResponse(body, status_code=status, media_type="application/problem+json")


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
                          f"{self.limit} bytes")(scope, receive, send)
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
            await problem(413, f"body exceeds the limit of {self.limit} bytes")(
                scope, receive, send)


class _TooLargeError(Exception):
    pass


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()
    app = FastAPI(title="dttgf route planner", version=__version__,
                  description="Plans closed patrol tours over large site sets with DTTGF.")
    app.state.settings = settings
    app.include_router(router)
    mount_console(app, settings)
    app.add_middleware(BodyLimit, limit=settings.max_body_bytes)

    @app.exception_handler(DTTGFError)
    async def _dttgf_error(request: Request, exc: DTTGFError) -> JSONResponse:
        status = http_status(exc)
        field = error_field(exc)
        extra = {"field": field} if field else {}
        return problem(status, str(exc), **extra)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [{"field": field_path(e.get("loc", ())), "message": e.get("msg", ""),
                   "type": e.get("type", "")} for e in exc.errors()]
        if any(e["type"] == "json_invalid" for e in errors):
            return problem(400, "the body is not valid JSON: " + errors[0]["message"],
                           errors=errors)
        first = errors[0] if errors else {"field": "body", "message": "invalid"}
        return problem(422, f"{first['field']}: {first['message']}", field=first["field"],
                       errors=errors)

    @app.get("/healthz")
    def healthz() -> dict[str, str]:
        """The process is up."""
        return {"status": "ok"}

    @app.get("/readyz", responses={503: {"content": {"application/problem+json": {}}}})
    def readyz(request: Request) -> dict[str, Any]:
        """Redis is reachable and at least one worker is alive."""
        return {"status": "ready", **get_service(request).ready()}

    return app
