"""Screenshots of the console's main views, for the docs (the tests' Selenium setup).

    PYTHONPATH=. python benchmarks/console_screenshots.py [--redis redis://127.0.0.1:6379/11]
        [--out docs/img]

Starts a real ``dttgf serve`` (API + worker) against ``--redis``, loads a CSV of 2,000
clustered sites in Zurich through the page's file input, plans them with a fleet of three
drones and saves ``console-sites.png`` (sites loaded, two rows rejected),
``console-running.png`` (the job running, its best tour so far drawn) and
``console-result.png`` (routes, route table, a hovered site) under ``--out``.
"""

from __future__ import annotations

import argparse
import math
import os
import random
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from tests.app.console.browser import Serve, chrome

WIDTH, HEIGHT = 1440, 900


def clustered_csv(path: Path, n: int = 2000, seed: int = 7) -> None:
    """Sites around a few villages and along a river, like a patrol area's; two bad rows."""
    rng = random.Random(seed)
    lat0, lon0 = 47.385, 8.54
    centres = [(0.0, 0.0, 0.010), (0.022, -0.035, 0.006), (-0.018, 0.040, 0.008),
               (0.030, 0.045, 0.005), (-0.026, -0.030, 0.007)]
    rows = ["id,lat,lon", f"base,{lat0:.6f},{lon0:.6f}"]
    for i in range(n - 1):
        if i % 4 == 3:  # along a river: a sine across the box
            t = rng.uniform(-0.07, 0.07)
            lat = lat0 + 0.012 * math.sin(t * 60) + rng.gauss(0, 0.0015)
            lon = lon0 + t
        else:
            cy, cx, sd = centres[i % len(centres)]
            lat, lon = lat0 + cy + rng.gauss(0, sd), lon0 + cx + rng.gauss(0, sd * 1.4)
        rows.append(f"p{i:04d},{lat:.6f},{lon:.6f}")
    rows += ["p-bad-1,97.1,8.55", "p-bad-2,47.39,east"]
    path.write_text("\n".join(rows) + "\n")


def wait(driver: Any, script: str, timeout: float = 300.0) -> None:
    deadline = time.monotonic() + timeout
    while not driver.execute_script(script):
        if time.monotonic() > deadline:
            raise RuntimeError(f"timed out waiting for: {script}")
        time.sleep(0.1)


def shoot(driver: Any, out: Path, name: str) -> None:
    driver.execute_script("document.activeElement && document.activeElement.blur()")
    time.sleep(0.3)  # the last animation frame and CSS transitions
    path = out / f"console-{name}.png"
    driver.save_screenshot(str(path))
    print(f"saved {path}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--redis", default=os.environ.get("DTTGF_REDIS_URL",
                                                      "redis://127.0.0.1:6379/11"))
    ap.add_argument("--out", type=Path, default=Path("docs/img"))
    a = ap.parse_args()
    a.out.mkdir(parents=True, exist_ok=True)
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    with tempfile.TemporaryDirectory() as tmp:
        csv = Path(tmp) / "zurich-patrol.csv"
        clustered_csv(csv)
        server = Serve(a.redis, Path(tmp) / "serve.log").start()
        driver = chrome(width=WIDTH, height=HEIGHT)
        try:
            driver.get(server.base + "/")
            wait(driver, "return document.body.dataset.ready === '1'")
            wait(driver, "return document.getElementById('ready').classList.contains('ok')")
            driver.find_element(By.ID, "file-input").send_keys(str(csv))
            wait(driver, "return document.getElementById('sites-summary')"
                 ".textContent.includes('sites from')")
            shoot(driver, a.out, "sites")

            tl = driver.find_element(By.ID, "time-limit")
            tl.clear()
            tl.send_keys("8")
            driver.find_element(By.ID, "fleet-on").click()
            for cls, value in ((".vt-count", "3"), (".vt-range", "24000"),
                               (".vt-max-sites", "400"), (".vt-speed", "12")):
                el = driver.find_element(By.CSS_SELECTOR, f"#vehicles {cls}")
                el.clear()
                el.send_keys(value)
            driver.find_element(By.ID, "submit").click()
            # Running, with a best tour drawn (when the API publishes one) and some time
            # on the clock.
            wait(driver, "return document.getElementById('job-status').textContent === "
                 "'running' && (window.dttgfConsole.stats.tourVersion >= 2 || "
                 "parseInt(document.getElementById('job-fraction').textContent) > 60)")
            driver.execute_script("document.getElementById('job-card')"
                                  ".scrollIntoView({block: 'start'})")
            shoot(driver, a.out, "running")

            wait(driver, "return ['succeeded', 'cancelled', 'failed'].includes("
                 "document.getElementById('job-status').textContent) && "
                 "!document.getElementById('result-card').hidden")
            driver.execute_script("document.getElementById('job-card')"
                                  ".scrollIntoView({block: 'start'})")
            # Hover a waypoint in the middle of route 1.
            site = driver.execute_script("const r = window.dttgfConsole.state.model.routes[1];"
                                         "return r.idx[Math.floor(r.idx.length / 2)]")
            x, y = driver.execute_script(
                "return window.dttgfConsole.sitePosition(arguments[0])", site)
            canvas = driver.find_element(By.ID, "map")
            w, h = canvas.size["width"], canvas.size["height"]
            ActionChains(driver).move_to_element_with_offset(
                canvas, round(x - w / 2), round(y - h / 2)).perform()
            wait(driver, "return !document.getElementById('tooltip').hidden", 10)
            shoot(driver, a.out, "result")
        finally:
            driver.quit()
            server.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
