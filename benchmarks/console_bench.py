"""Console benchmarks in headless Debian Chromium (the tests' Selenium setup).

    PYTHONPATH=. python benchmarks/console_bench.py [--redis redis://127.0.0.1:6379/11]
        [--runs 5] [--redraws 20]

1. First paint: ``first-contentful-paint`` (Paint Timing API) of ``/`` served by a real
   ``uvicorn app.main:app`` process on loopback, in a fresh browser profile (cold: no
   cached asset) and on a reload (warm: the hashed assets come from the cache).
   Target < 1 s.
2. Drawing 20,000 sites and 100 routes of 200 (a synthetic result handed to the page's
   test hook ``window.dttgfConsole.render``, no job needed): the whole render (model,
   hover index and first draw) and a full redraw, each followed by a 1-pixel
   ``getImageData`` so that the time includes rasterising the canvas, not only recording
   the draw calls. Routes are spatially coherent (cut from a serpentine order, as a real
   plan's are) and, as a worst case, random (long crossing lines). Target < 500 ms.
3. A hover lookup (the spatial grid) at 20,000 sites, per mousemove.

Prints a table; no figure here is checked by a test.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
import urllib.request
from typing import Any

from tests.app.console.browser import chrome, free_port

SETUP = """
// 20,000 sites in a 10 km square and 100 routes of 199 waypoints from site 0.
let seed = 12345;
const rand = () => (seed = (seed * 16807) % 2147483647) / 2147483647;
const n = 20000, k = 100, per = (n - 1) / k;
const sites = [[5000, 5000]];
for (let i = 1; i < n; i++) sites.push([rand() * 10000, rand() * 10000]);
const rest = [...Array(n - 1).keys()].map((i) => i + 1);
const coherent = rest.slice().sort((a, b) => {
  // Serpentine over 100 horizontal strips: neighbours in the order are neighbours on the map.
  const sa = Math.floor(sites[a][1] / 100), sb = Math.floor(sites[b][1] / 100);
  if (sa !== sb) return sa - sb;
  return sa % 2 ? sites[b][0] - sites[a][0] : sites[a][0] - sites[b][0];
});
const shuffled = rest.slice();
for (let i = shuffled.length - 1; i > 0; i--) {
  const j = Math.floor(rand() * (i + 1));
  [shuffled[i], shuffled[j]] = [shuffled[j], shuffled[i]];
}
const cut = (order) => [...Array(k).keys()].map((r) => [0, ...order.slice(r * per, (r + 1) * per)]);
window.benchData = {
  coherent: {kind: 'planar', sites, routes: cut(coherent), home: 0},
  random: {kind: 'planar', sites, routes: cut(shuffled), home: 0},
  geo: {kind: 'geo', sites: sites.map(([x, y]) => [47.35 + y / 111000, 8.5 + x / 75000]),
        routes: cut(coherent), home: 0},
};
"""

# The render call, then a 1-pixel read that waits for the canvas to be rasterised.
RENDER = """
const c = window.dttgfConsole;
const t0 = performance.now();
c.render(window.benchData[arguments[0]]);
c.map.ctx.getImageData(0, 0, 1, 1);
return performance.now() - t0;
"""
REDRAW = """
const m = window.dttgfConsole.map;
const t0 = performance.now();
m.drawNow();
m.ctx.getImageData(0, 0, 1, 1);
return performance.now() - t0;
"""
HOVER = """
const m = window.dttgfConsole.map;
const t0 = performance.now();
let hits = 0;
for (let i = 0; i < 10000; i++) if (m.siteAt((i * 37) % m.W, (i * 53) % m.H) >= 0) hits++;
return [(performance.now() - t0) / 10000, hits];
"""
FCP = """
const p = performance.getEntriesByName('first-contentful-paint')[0];
const nav = performance.getEntriesByType('navigation')[0];
return [p ? p.startTime : null, nav.domContentLoadedEventEnd, nav.loadEventEnd];
"""


def start_api(redis_url: str, port: int) -> subprocess.Popen[bytes]:
    env = {**os.environ, "DTTGF_REDIS_URL": redis_url}
    p = subprocess.Popen([sys.executable, "-m", "uvicorn", "app.main:app", "--host",
                          "127.0.0.1", "--port", str(port), "--log-level", "warning"], env=env)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/healthz", timeout=1):
                return p
        except OSError:
            time.sleep(0.1)
    p.terminate()
    raise RuntimeError("the API did not start")


def wait_fcp(driver: Any) -> list[float]:
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        fcp, dcl, load = driver.execute_script(FCP)
        if fcp is not None and load:
            return [fcp, dcl, load]
        time.sleep(0.05)
    raise RuntimeError("no first-contentful-paint entry")


def first_paint(base: str, runs: int) -> dict[str, list[list[float]]]:
    out: dict[str, list[list[float]]] = {"cold": [], "warm": []}
    for _ in range(runs):
        driver = chrome()
        try:
            driver.get(base + "/")
            out["cold"].append(wait_fcp(driver))
            driver.get("about:blank")
            driver.get(base + "/")
            out["warm"].append(wait_fcp(driver))
        finally:
            driver.quit()
    return out


def drawing(base: str, redraws: int) -> dict[str, Any]:
    driver = chrome()
    res: dict[str, Any] = {}
    try:
        driver.get(base + "/")
        wait_fcp(driver)
        driver.execute_script(SETUP)
        for name in ("coherent", "random", "geo"):
            renders = [driver.execute_script(RENDER, name) for _ in range(3)]
            again = [driver.execute_script(REDRAW) for _ in range(redraws)]
            res[name] = {"render": renders, "redraw": again}
        driver.execute_script(RENDER, "coherent")
        res["hover_ms"], res["hover_hits"] = driver.execute_script(HOVER)
        st = driver.execute_script("return {...window.dttgfConsole.stats}")
        res["drawn"] = (st["sitesDrawn"], st["routesDrawn"])
        res["viewport"] = driver.execute_script("return [innerWidth, innerHeight]")
    finally:
        driver.quit()
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--redis", default=os.environ.get("DTTGF_REDIS_URL",
                                                      "redis://127.0.0.1:6379/11"))
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--redraws", type=int, default=20)
    a = ap.parse_args()
    port = free_port()
    api = start_api(a.redis, port)
    base = f"http://127.0.0.1:{port}"
    try:
        fp = first_paint(base, a.runs)
        dr = drawing(base, a.redraws)
    finally:
        api.terminate()
        api.wait(timeout=10)
    chromium = subprocess.run(["/usr/bin/chromium", "--version"], capture_output=True,
                              text=True).stdout.strip()
    print(f"\nconsole benchmarks: {chromium}, headless, viewport {dr['viewport'][0]}x"
          f"{dr['viewport'][1]}, {os.cpu_count()} cores\n")
    print("| measure | median | min | max | target |")
    print("|---|---:|---:|---:|---|")

    def row(name: str, xs: list[float], target: str = "") -> None:
        print(f"| {name} | {statistics.median(xs):.1f} ms | {min(xs):.1f} ms | "
              f"{max(xs):.1f} ms | {target} |")

    for kind in ("cold", "warm"):
        row(f"first-contentful-paint, {kind} ({a.runs} loads)", [r[0] for r in fp[kind]],
            "< 1000 ms")
        row(f"load event, {kind}", [r[2] for r in fp[kind]])
    labels = {"coherent": "planar, plan-like routes", "random": "planar, random routes",
              "geo": "lat/lon (Web Mercator), plan-like routes"}
    for name, label in labels.items():
        row(f"render 20k sites + 100 routes, {label} (3x)", dr[name]["render"], "< 500 ms")
        row(f"redraw, {label} ({a.redraws}x)", dr[name]["redraw"], "< 500 ms")
    print(f"| hover lookup at 20k sites (10,000 moves) | {dr['hover_ms'] * 1000:.1f} µs | | | |")
    print(f"\nsites, routes drawn: {dr['drawn'][0]:,}, {dr['drawn'][1]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
