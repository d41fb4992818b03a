"""How the API serves the console (no browser): routes, content types, cache headers,
the CSP, config.json, the OpenAPI schema, offline assets and package data."""

from __future__ import annotations

import fnmatch
import re
import tomllib
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from pydantic import ValidationError

from app.api.console import ASSETS, CONSOLE_DIR
from app.api.main import create_app
from tests.app.conftest import make_settings

ROOT = Path(__file__).resolve().parents[3]


@pytest.fixture(scope="module")
def web() -> TestClient:
    # Nothing here touches Redis: the console's files are served without it.
    return TestClient(create_app(make_settings(max_sites=5000, sync_max_sites=300,
                                               default_time_limit_s=7, max_time_limit_s=90)))


def asset_urls(html: str) -> dict[str, str]:
    refs = re.finditer(r"/console/([\w.-]+)\?v=[0-9a-f]{12}", html)
    return {m.group(1): m.group(0) for m in refs}


def test_the_page_is_served_at_the_root(web: TestClient) -> None:
    r = web.get("/")
    assert r.status_code == 200
    assert r.headers["content-type"] == "text/html; charset=utf-8"
    assert r.headers["cache-control"] == "no-cache"
    csp = r.headers["content-security-policy"]
    assert "default-src 'self'" in csp and "connect-src 'self'" in csp
    assert "script-src 'self'" in csp and "unsafe-inline" not in csp
    assert r.headers["x-content-type-options"] == "nosniff"
    # Every asset is named by its content hash; nothing is left as a template.
    assert set(asset_urls(r.text)) == set(ASSETS)
    assert "{{" not in r.text


def test_assets_have_their_types_and_cache_rules(web: TestClient) -> None:
    urls = asset_urls(web.get("/").text)
    for name, url in urls.items():
        r = web.get(url)
        assert r.status_code == 200, name
        assert r.headers["content-type"] == ASSETS[name]
        assert r.headers["cache-control"] == "public, max-age=31536000, immutable"
        assert r.content == (CONSOLE_DIR / name).read_bytes()
        # Without the hash: revalidated, and a revalidation is a 304.
        plain = web.get(f"/console/{name}")
        assert plain.headers["cache-control"] == "no-cache"
        again = web.get(f"/console/{name}", headers={"If-None-Match": plain.headers["etag"]})
        assert again.status_code == 304


@pytest.mark.parametrize("path", ["/console/index.html", "/console/nope.js", "/console/",
                                  "/console/../pyproject.toml", "/console/%2e%2e/main.py"])
def test_only_the_assets_are_served(web: TestClient, path: str) -> None:
    assert web.get(path).status_code == 404


def test_config_comes_from_the_settings(web: TestClient) -> None:
    r = web.get("/console/config.json")
    assert r.status_code == 200 and r.headers["cache-control"] == "no-store"
    cfg = r.json()
    assert cfg["tile_url"] is None
    assert (cfg["max_sites"], cfg["sync_max_sites"]) == (5000, 300)
    assert (cfg["default_time_limit_s"], cfg["max_time_limit_s"]) == (7, 90)
    assert cfg["version"] and cfg["default_solver"] and cfg["default_decoder"]


def test_a_tile_url_adds_its_origin_to_the_policy() -> None:
    url = "https://tile.example.org/{z}/{x}/{y}.png"
    web = TestClient(create_app(make_settings(tile_url=url, tile_attribution="© tiles")))
    assert web.get("/console/config.json").json()["tile_url"] == url
    csp = web.get("/").headers["content-security-policy"]
    assert "img-src 'self' data: blob: https://tile.example.org;" in csp
    assert "connect-src 'self';" in csp


@pytest.mark.parametrize("bad", ["https://tile.example.org/{z}/{x}.png", "tiles/{z}/{x}/{y}"])
def test_a_tile_url_must_be_a_template(bad: str) -> None:
    with pytest.raises(ValidationError, match="tile URL"):
        make_settings(tile_url=bad)


def test_console_routes_stay_out_of_the_api_schema(web: TestClient) -> None:
    paths = web.get("/openapi.json").json()["paths"]
    assert "/" not in paths and not any(p.startswith("/console") for p in paths)


def test_the_assets_name_no_other_host() -> None:
    # Offline: nothing is fetched from a CDN or any other origin. (Only the optional
    # tile URL, from the settings, names another host, at run time.)
    for name in [*ASSETS, "index.html"]:
        text = (CONSOLE_DIR / name).read_text().replace("http://www.w3.org/2000/svg", "")
        assert not re.search(r"(https?:)?//[\w.-]+\.[a-z]{2,}", text), name


def test_the_package_ships_every_console_file() -> None:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    patterns = cfg["tool"]["setuptools"]["package-data"]["app"]
    files = sorted(p.name for p in CONSOLE_DIR.iterdir() if p.is_file())
    assert files == sorted({*ASSETS, "index.html"})
    for f in files:
        assert any(fnmatch.fnmatch(f"console/{f}", pat) for pat in patterns), f
