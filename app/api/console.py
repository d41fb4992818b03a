"""The web console: static HTML, CSS and JavaScript served by the API process.

The console is a client of the public REST API like any other (it calls only
``/v1/...``); this module only serves its files and the little configuration
the page needs before it can call the API (``/console/config.json``). Nothing
comes from a CDN: every asset is in ``app/console/`` and ships as package data.

Caching: ``/`` is ``no-cache`` (revalidated on every load, so a new release is
picked up at once) and names each asset with a content hash (``console.js?v=…``);
an asset requested with that hash is cached for a year (``immutable``), without
it it is revalidated too. The page sends a Content-Security-Policy that allows
only this origin (and the tile server, when ``DTTGF_TILE_URL`` names one).
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from fastapi import APIRouter, FastAPI, HTTPException, Request
from fastapi.responses import HTMLResponse, JSONResponse, Response
from starlette.staticfiles import StaticFiles
from starlette.types import Scope

from app.core.config import Settings
from dttgf_core import __version__, defaults

CONSOLE_DIR = Path(__file__).resolve().parent.parent / "console"
# The files served under /console/ (the page itself is served at / only).
ASSETS: dict[str, str] = {
    "console.js": "text/javascript; charset=utf-8",
    "console.css": "text/css; charset=utf-8",
    "favicon.svg": "image/svg+xml",
}
IMMUTABLE = "public, max-age=31536000, immutable"
_ASSET_REF = re.compile(r"\{\{asset:([A-Za-z0-9._-]+)\}\}")

router = APIRouter(tags=["console"], include_in_schema=False)


@dataclass(frozen=True)
class ConsoleBundle:
    """What one app serves: the page with its asset hashes filled in, and its headers."""

    index_html: str
    csp: str
    config: dict[str, Any]


def _csp(tile_url: str | None) -> str:
    img = "'self' data: blob:"
    if tile_url and not tile_url.startswith("/"):
        parts = urlsplit(tile_url)
        img += f" {parts.scheme}://{parts.netloc}"
    return ("default-src 'self'; script-src 'self'; style-src 'self'; "
            f"img-src {img}; connect-src 'self'; font-src 'self'; object-src 'none'; "
            "base-uri 'none'; form-action 'none'; frame-ancestors 'none'")


def build_bundle(settings: Settings) -> ConsoleBundle:
    """Read the page once and name every asset by the hash of its content."""

    def ref(m: re.Match[str]) -> str:
        name = m.group(1)
        if name not in ASSETS:
            raise RuntimeError(f"index.html names an unknown console asset {name!r}")
        digest = hashlib.sha256((CONSOLE_DIR / name).read_bytes()).hexdigest()[:12]
        return f"/console/{name}?v={digest}"

    html = _ASSET_REF.sub(ref, (CONSOLE_DIR / "index.html").read_text(encoding="utf-8"))
    config = {
        "tile_url": settings.tile_url, "tile_attribution": settings.tile_attribution,
        "version": __version__, "max_sites": settings.max_sites,
        "sync_max_sites": settings.sync_max_sites,
        "default_time_limit_s": settings.default_time_limit_s,
        "max_time_limit_s": settings.max_time_limit_s,
        "default_solver": defaults.SOLVER, "default_decoder": defaults.DECODER}
    return ConsoleBundle(index_html=html, csp=_csp(settings.tile_url), config=config)


def _bundle(request: Request) -> ConsoleBundle:
    bundle: ConsoleBundle = request.app.state.console
    return bundle


@router.get("/", response_class=HTMLResponse)
def console_page(request: Request) -> HTMLResponse:
    """The console's page."""
    b = _bundle(request)
    return HTMLResponse(b.index_html, headers={
        "Cache-Control": "no-cache", "Content-Security-Policy": b.csp,
        "X-Content-Type-Options": "nosniff", "Referrer-Policy": "no-referrer"})


@router.get("/console/config.json")
def console_config(request: Request) -> JSONResponse:
    """The settings the page needs: tile URL, version and the request limits."""
    return JSONResponse(_bundle(request).config, headers={"Cache-Control": "no-store"})


class ConsoleFiles(StaticFiles):
    """StaticFiles limited to :data:`ASSETS`, with their content types and cache rules."""

    async def get_response(self, path: str, scope: Scope) -> Response:
        if path not in ASSETS:
            raise HTTPException(status_code=404)
        response = await super().get_response(path, scope)
        query = scope.get("query_string", b"")
        response.headers["Cache-Control"] = IMMUTABLE if b"v=" in query else "no-cache"
        response.headers["X-Content-Type-Options"] = "nosniff"
        if response.status_code == 200:
            response.headers["Content-Type"] = ASSETS[path]
        return response


def mount_console(app: FastAPI, settings: Settings) -> None:
    """Serve the console on ``app``: ``GET /``, ``/console/config.json`` and the assets."""
    app.state.console = build_bundle(settings)
    app.include_router(router)
    app.mount("/console", ConsoleFiles(directory=CONSOLE_DIR), name="console")
