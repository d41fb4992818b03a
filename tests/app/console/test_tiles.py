"""The optional base map: with ``DTTGF_TILE_URL`` the page draws {z}/{x}/{y} tiles under
geographic sites (here from a local tile server), and only then."""

from __future__ import annotations

import struct
import threading
import time
import zlib
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any

import pytest
import uvicorn
from selenium.webdriver.remote.webdriver import WebDriver
from selenium.webdriver.support.ui import WebDriverWait

from app.api.main import create_app
from tests.app.conftest import make_settings
from tests.app.console.browser import free_port

TILE_RGB = (0xA3, 0xC4, 0xF3)


def png(rgb: tuple[int, int, int], size: int = 256) -> bytes:
    """A solid-colour RGB PNG."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    row = b"\0" + bytes(rgb) * size
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", size, size, 8, 2, 0,
                                                            0, 0))
            + chunk(b"IDAT", zlib.compress(row * size)) + chunk(b"IEND", b""))


class Tiles(ThreadingHTTPServer):
    def __init__(self) -> None:
        self.paths: list[str] = []
        self.body = png(TILE_RGB)
        super().__init__(("127.0.0.1", free_port()), _TileHandler)


class _TileHandler(BaseHTTPRequestHandler):
    server: Tiles

    def do_GET(self) -> None:
        self.server.paths.append(self.path)
        self.send_response(200)
        self.send_header("Content-Type", "image/png")
        self.send_header("Access-Control-Allow-Origin", "*")
        self.send_header("Content-Length", str(len(self.server.body)))
        self.end_headers()
        self.wfile.write(self.server.body)

    def log_message(self, format: str, *args: Any) -> None:
        pass


@pytest.fixture()
def tiles() -> Iterator[Tiles]:
    srv = Tiles()
    t = threading.Thread(target=srv.serve_forever, daemon=True)
    t.start()
    yield srv
    srv.shutdown()


@pytest.fixture()
def tiled_api(tiles: Tiles) -> Iterator[str]:
    """The API alone (no worker: the page needs none to draw), with a tile URL."""
    port = free_port()
    url = f"http://127.0.0.1:{tiles.server_address[1]}/{{z}}/{{x}}/{{y}}.png"
    app = create_app(make_settings(tile_url=url, tile_attribution="tiles: test server"))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    t = threading.Thread(target=server.run, daemon=True)
    t.start()
    deadline = time.monotonic() + 30
    while not server.started:
        assert time.monotonic() < deadline, "uvicorn did not start"
        time.sleep(0.05)
    yield f"http://127.0.0.1:{port}"
    server.should_exit = True
    t.join(timeout=10)


DRAW = """
    const sites = [];
    for (let i = 0; i < 400; i++) {
      sites.push([47.37 + (i % 20) * 0.003, 8.50 + Math.floor(i / 20) * 0.0045]);
    }
    return window.dttgfConsole.render({kind: arguments[0], sites, routes: [[...sites.keys()]]});"""


def tile_pixels(driver: WebDriver) -> int:
    return int(driver.execute_script("""
        const c = document.getElementById('map');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let n = 0;
        const [r, g, b] = arguments;
        for (let i = 0; i < d.length; i += 4) if (d[i] === r && d[i+1] === g && d[i+2] === b) n++;
        return n;""", *TILE_RGB))


def test_tiles_are_drawn_under_geographic_sites(browser: WebDriver, tiles: Tiles,
                                                tiled_api: str) -> None:
    browser.get(tiled_api + "/")
    WebDriverWait(browser, 30).until(lambda d: d.execute_script(
        "return document.body.dataset.ready === '1'"))
    assert browser.find_element("id", "attribution").text == "tiles: test server"
    browser.execute_script(DRAW, "geo")
    WebDriverWait(browser, 30, poll_frequency=0.1).until(lambda d: tile_pixels(d) > 10000)
    # The zoom level of the tiles matches the view's scale (world = 256 px at z = 0).
    zoom = round(browser.execute_script("return Math.log2(window.dttgfConsole.map.s)"))
    zs = {int(p.split("/")[1]) for p in tiles.paths}
    assert zs == {zoom}, (zs, zoom)
    # Planar sites have no place on a map: no tiles under them.
    before = len(tiles.paths)
    browser.execute_script(DRAW, "planar")
    assert tile_pixels(browser) == 0
    time.sleep(0.5)
    assert len(tiles.paths) == before
