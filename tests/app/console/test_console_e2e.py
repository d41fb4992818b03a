"""The console in a real browser: headless Debian Chromium, driven by Selenium through
Debian's chromedriver, against a real ``dttgf serve`` (API + worker + the test Redis).

Every browser test also checks, when its browser closes, that the page asked for
nothing outside 127.0.0.1 (the ``browser`` fixture reads Chromium's performance log).
"""

from __future__ import annotations

import csv
import io
import json
import os
import random
import time
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from selenium.common.exceptions import JavascriptException, StaleElementReferenceException
from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.by import By
from selenium.webdriver.remote.webdriver import WebDriver
from selenium.webdriver.support.ui import Select, WebDriverWait

from tests.app.console.browser import Serve, non_local, requested_urls

# Generous: a job may wait for the worker, and a loaded 2-core machine is slow.
JOB_TIMEOUT = 300
UI_TIMEOUT = 30
TERMINAL = {"succeeded", "failed", "cancelled"}


# ------------------------------------------------------------------ data
def geo_sites(n: int, seed: int = 1) -> list[dict[str, Any]]:
    """``n`` sites with ids in a 6 x 7 km box in Zurich; the first one is the base."""
    rng = random.Random(seed)
    sites: list[dict[str, Any]] = [{"id": "base", "lat": 47.398, "lon": 8.544}]
    for i in range(n - 1):
        sites.append({"id": f"s{i}", "lat": round(47.37 + rng.random() * 0.06, 6),
                      "lon": round(8.50 + rng.random() * 0.09, 6)})
    return sites


def sites_csv(sites: list[dict[str, Any]], bad_rows: int = 0) -> str:
    out = io.StringIO()
    out.write("id,lat,lon\n")
    for s in sites:
        out.write(f"{s['id']},{s['lat']},{s['lon']}\n")
    bad = ["bad-lat,95.0,8.5", "bad-number,north,8.5", "bad-lon,47.4,200"]
    for row in bad[:bad_rows]:
        out.write(row + "\n")
    return out.getvalue()


@pytest.fixture()
def api(console_server: Serve) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=console_server.base, timeout=60) as c:
        yield c


@pytest.fixture()
def csv_file(tmp_path: Path) -> Callable[..., Path]:
    def make(n: int, bad_rows: int = 0, name: str = "sites.csv") -> Path:
        p = tmp_path / name
        p.write_text(sites_csv(geo_sites(n), bad_rows))
        return p

    return make


# ------------------------------------------------------------------ page helpers
def wait(driver: WebDriver, cond: Callable[[WebDriver], Any], timeout: float = UI_TIMEOUT,
         what: str = "") -> Any:
    return WebDriverWait(driver, timeout, poll_frequency=0.1,
                         ignored_exceptions=(StaleElementReferenceException,)).until(
        cond, message=what)


def text(driver: WebDriver, css: str) -> str:
    return str(driver.find_element(By.CSS_SELECTOR, css).text)


def visible(driver: WebDriver, css: str) -> bool:
    return bool(driver.find_element(By.CSS_SELECTOR, css).is_displayed())


def open_console(driver: WebDriver, server: Serve, fragment: str = "") -> None:
    driver.get(server.base + "/" + fragment)
    wait(driver, lambda d: d.execute_script(
        "return document.body.dataset.ready === '1' && "
        "document.querySelectorAll('#solver option').length > 0"), what="console start-up")


def load_file(driver: WebDriver, path: Path) -> None:
    driver.find_element(By.ID, "file-input").send_keys(str(path))
    wait(driver, lambda d: "sites from" in text(d, "#sites-summary")
         or visible(d, "#sites-problem"), what="sites loaded")


def set_value(driver: WebDriver, css: str, value: object) -> None:
    el = driver.find_element(By.CSS_SELECTOR, css)
    el.clear()
    el.send_keys(str(value))


def job_id(driver: WebDriver) -> str:
    return str(driver.find_element(By.ID, "job-id").get_attribute("title"))


def status(driver: WebDriver) -> str:
    return text(driver, "#job-status")


def stats(driver: WebDriver) -> dict[str, Any]:
    out: dict[str, Any] = driver.execute_script("return {...window.dttgfConsole.stats}")
    return out


def wait_terminal(driver: WebDriver) -> str:
    wait(driver, lambda d: status(d) in TERMINAL, JOB_TIMEOUT, "job finished")
    # The result (when there is one) is drawn right after the status turns terminal.
    wait(driver, lambda d: visible(d, "#result-card") or status(d) == "failed",
         what="result shown")
    return status(driver)


def painted(driver: WebDriver) -> int:
    return int(driver.execute_script("return window.dttgfConsole.paintedPixels()"))


def pixels_of(driver: WebDriver, colour: str) -> int:
    """Map pixels of exactly ``colour`` (#rrggbb): the inside of a route's site dots."""
    return int(driver.execute_script("""
        const [r, g, b] = [1, 3, 5].map((i) => parseInt(arguments[0].slice(i, i + 2), 16));
        const c = document.getElementById('map');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let n = 0;
        for (let i = 0; i < d.length; i += 4) if (d[i] === r && d[i+1] === g && d[i+2] === b) n++;
        return n;""", colour))


def api_job(api: httpx.Client, body: dict[str, Any]) -> str:
    r = api.post("/v1/jobs", json=body)
    assert r.status_code == 202, r.text
    jid: str = r.json()["job_id"]
    deadline = time.monotonic() + JOB_TIMEOUT
    while api.get(f"/v1/jobs/{jid}").json()["status"] not in TERMINAL:
        assert time.monotonic() < deadline, f"job {jid} did not finish"
        time.sleep(0.2)
    return jid


def route_table(driver: WebDriver) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = driver.execute_script("""
        return [...document.querySelectorAll('#routes tbody tr')].map((tr) => {
          const td = tr.querySelectorAll('td');
          return {vehicle: td[1].textContent, sortie: Number(td[2].textContent),
                  sites: Number(td[3].dataset.value), length_m: Number(td[4].dataset.value),
                  duration_s: td[5].dataset.value === '' ? null : Number(td[5].dataset.value),
                  length_text: td[4].textContent};
        });""")
    return rows


def waypoints(route: dict[str, Any]) -> int:
    """Sites of a route without its start (and its end depot, when it has one)."""
    end_depot = not route["closed"] and not route["open_path"]
    return len(route["sites"]) - 1 - (1 if end_depot else 0)


def hover_site(driver: WebDriver, i: int) -> str:
    """Move the mouse onto site ``i`` of the map and return the tooltip's text."""
    canvas = driver.find_element(By.ID, "map")
    x, y = driver.execute_script("return window.dttgfConsole.sitePosition(arguments[0])", i)
    w, h = canvas.size["width"], canvas.size["height"]
    assert 0 <= x < w and 0 <= y < h, (x, y, w, h)
    # Selenium offsets are from the element's centre.
    ActionChains(driver).move_to_element_with_offset(canvas, round(x - w / 2),
                                                     round(y - h / 2)).perform()
    wait(driver, lambda d: visible(d, "#tooltip"), what="tooltip")
    return text(driver, "#tooltip")


def new_download(folder: Path, before: set[str], timeout: float = UI_TIMEOUT) -> Path:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        done = [p for p in folder.iterdir()
                if p.name not in before and not p.name.endswith((".crdownload", ".tmp"))]
        if done:
            return done[0]
        time.sleep(0.1)
    raise AssertionError(f"no download arrived in {folder}: {sorted(os.listdir(folder))}")


# ------------------------------------------------------------------ tests
def test_plan_a_fleet_from_a_csv_file(browser: WebDriver, console_server: Serve,
                                      api: httpx.Client, csv_file: Callable[..., Path]) -> None:
    path = csv_file(800, bad_rows=2)
    open_console(browser, console_server)
    assert painted(browser) == 0  # nothing drawn before sites are loaded

    # Load the file through the file input: the count and the rejected rows are the API's.
    load_file(browser, path)
    parsed = api.post("/v1/sites/parse?format=auto", content=path.read_bytes(),
                      headers={"Content-Type": "text/csv"}).json()
    assert parsed["n"] == 800 and parsed["n_rejected"] == 2
    assert f"{parsed['n']:,} lat/lon sites" in text(browser, "#sites-summary")
    assert "2 rejected" in text(browser, "#sites-summary")
    rejected = browser.execute_script("""
        return [...document.querySelectorAll('#rejected tbody tr')].map(
          (tr) => [...tr.querySelectorAll('td')].map((td) => td.textContent));""")
    # The API's upload:LINE, said as "line LINE".
    assert rejected == [[r["field"].replace("upload:", "line "), r["detail"]]
                        for r in parsed["rejected"]]
    wait(browser, lambda d: painted(d) > 500, what="sites drawn")

    # A fleet: two drones of at most 250 waypoints a route.
    set_value(browser, "#time-limit", 4)
    browser.find_element(By.ID, "fleet-on").click()
    set_value(browser, "#vehicles .vt-count", 2)
    set_value(browser, "#vehicles .vt-max-sites", 250)
    set_value(browser, "#vehicles .vt-speed", 12)
    browser.find_element(By.ID, "submit").click()
    wait(browser, lambda d: visible(d, "#job-card") and job_id(d), what="job opened")

    # Watch it live: the status, and the progress figures changing while it runs.
    seen_status, seen_progress = set(), set()
    deadline = time.monotonic() + JOB_TIMEOUT
    while (st := status(browser)) not in TERMINAL:
        seen_status.add(st)
        if st == "running":
            seen_progress.add((text(browser, "#job-fraction"), text(browser, "#job-elapsed")))
        assert time.monotonic() < deadline, "the job did not finish"
        time.sleep(0.1)
    assert wait_terminal(browser) == "succeeded"
    assert "running" in seen_status
    assert len(seen_progress) >= 2, seen_progress

    # The routes drawn, and the table equal to the API's result.
    jid = job_id(browser)
    res = api.get(f"/v1/jobs/{jid}/result").json()
    assert len(res["routes"]) >= 4  # 799 waypoints, 250 a route
    rows = route_table(browser)
    assert [(r["vehicle"], r["sortie"], r["sites"]) for r in rows] == [
        (r["vehicle"], r["sortie"], waypoints(r)) for r in res["routes"]]
    for row, route in zip(rows, res["routes"], strict=True):
        assert row["length_m"] == pytest.approx(route["length_m"])
        assert row["duration_s"] == pytest.approx(route["duration_s"])
        assert row["length_text"].endswith(" km")
    assert stats(browser)["routesDrawn"] == len(res["routes"])
    assert painted(browser) > 3000
    colours = browser.execute_script(
        "return window.dttgfConsole.state.model.routes.map((r) => r.colour)")
    assert all(pixels_of(browser, c) > 0 for c in colours[:2]), "route colours not on the map"
    assert f"{res['totals']['n_routes']} routes" in text(browser, "#totals")

    # Hover a waypoint: its id and its place in its route.
    route = res["routes"][1]
    site = route["site_indices"][3]
    tip = hover_site(browser, site)
    assert route["sites"][3] in tip
    assert "route 1" in tip and f"stop 3 of {waypoints(route)}" in tip


def test_the_best_tour_is_drawn_while_it_improves(
        browser: WebDriver, console_server: Serve, api: httpx.Client,
        csv_file: Callable[..., Path]) -> None:
    # Needs the API's progress.tour_version and GET /v1/jobs/{id}/best.
    open_console(browser, console_server)
    load_file(browser, csv_file(2000))
    set_value(browser, "#time-limit", 8)
    browser.find_element(By.ID, "submit").click()
    wait(browser, lambda d: job_id(d), what="job opened")
    versions = set()
    deadline = time.monotonic() + JOB_TIMEOUT
    while status(browser) not in TERMINAL:
        v = stats(browser)["tourVersion"]
        if v is not None and status(browser) == "running":
            versions.add(v)
        assert time.monotonic() < deadline
        time.sleep(0.1)
    assert versions, "no best tour was drawn while the job ran"
    best = api.get(f"/v1/jobs/{job_id(browser)}/best").json()
    assert best["version"] >= max(versions)
    assert len(best["tour_indices"]) == 2000


def test_download_every_export(browser: WebDriver, console_server: Serve, api: httpx.Client,
                               downloads: Path) -> None:
    # A job submitted by another client, opened by its link: the page draws its result
    # from the result's coordinates.
    sites = geo_sites(300, seed=2)
    jid = api_job(api, {"sites": sites, "home": "base", "time_limit_s": 2,
                        "vehicles": [{"id": "drone", "count": 2, "max_sites": 100}]})
    res = api.get(f"/v1/jobs/{jid}/result").json()
    n_routes = len(res["routes"])
    assert n_routes >= 3
    open_console(browser, console_server, f"#job={jid}")
    wait(browser, lambda d: visible(d, "#result-card"), JOB_TIMEOUT, "result shown")
    assert len(route_table(browser)) == n_routes
    assert painted(browser) > 1000

    def download(fmt: str, route: str = "") -> Path:
        Select(browser.find_element(By.ID, "export-format")).select_by_value(fmt)
        Select(browser.find_element(By.ID, "export-route")).select_by_value(route)
        href = browser.find_element(By.ID, "download").get_attribute("href")
        assert href is not None and href.endswith(
            f"/v1/jobs/{jid}/result?format={fmt}" + (f"&route={route}" if route else ""))
        before = {p.name for p in downloads.iterdir()}
        browser.find_element(By.ID, "download").click()
        return new_download(downloads, before)

    gj = json.loads(download("geojson").read_text())
    lines = [f for f in gj["features"] if f["geometry"]["type"] == "LineString"]
    assert len(lines) == n_routes

    rows = list(csv.reader(io.StringIO(download("csv").read_text())))
    assert len(rows) > 300  # a header and one row per site of every route

    plan = download("qgc-plan", "1")
    assert plan.suffix == ".plan"
    assert json.loads(plan.read_text())["fileType"] == "Plan"

    wpl = download("wpl")
    assert wpl.suffix == ".zip"  # several routes: one mission file each
    with zipfile.ZipFile(wpl) as z:
        names = z.namelist()
        assert len(names) == n_routes
        assert all(z.read(n).decode().startswith("QGC WPL 110") for n in names)


def test_cancel_a_running_job(browser: WebDriver, console_server: Serve, api: httpx.Client,
                              csv_file: Callable[..., Path]) -> None:
    open_console(browser, console_server)
    load_file(browser, csv_file(3000))
    set_value(browser, "#time-limit", 300)
    browser.find_element(By.ID, "submit").click()
    wait(browser, lambda d: status(d) == "running" and "decode" in text(d, "#job-stage"),
         JOB_TIMEOUT, "the job decoding")
    jid = job_id(browser)
    browser.find_element(By.ID, "cancel").click()
    # A running job stops within about a second and keeps its best tour.
    assert wait_terminal(browser) == "cancelled"
    view = api.get(f"/v1/jobs/{jid}").json()
    assert view["status"] == "cancelled" and view["progress"]["elapsed_s"] < 120
    assert browser.find_element(By.ID, "cancel").get_attribute("disabled") is not None
    res = api.get(f"/v1/jobs/{jid}/result").json()
    assert len(route_table(browser)) == len(res["routes"]) == 1
    assert painted(browser) > 3000


def test_recent_jobs_are_listed(browser: WebDriver, console_server: Serve,
                                api: httpx.Client) -> None:
    # Needs the API's GET /v1/jobs.
    jid = api_job(api, {"sites": geo_sites(60, seed=3), "time_limit_s": 1})
    open_console(browser, console_server)
    item = f'#jobs li[data-job="{jid}"]'
    wait(browser, lambda d: d.find_elements(By.CSS_SELECTOR, item), what="job listed")
    listed = api.get("/v1/jobs?limit=20").json()["jobs"]
    mine = next(j for j in listed if j["job_id"] == jid)
    li = browser.find_element(By.CSS_SELECTOR, item)
    assert mine["status"] in li.text and "60 lat/lon sites" in li.text
    li.click()
    wait(browser, lambda d: job_id(d) == jid and visible(d, "#result-card"), what="job opened")
    assert status(browser) == "succeeded"
    assert "current" in (browser.find_element(By.CSS_SELECTOR, item).get_attribute("class") or "")


def test_problems_are_the_apis(browser: WebDriver, console_server: Serve, api: httpx.Client,
                               csv_file: Callable[..., Path]) -> None:
    open_console(browser, console_server)
    # Nothing valid to parse: the API's 422 detail, shown as it is.
    bad = "x,y\nnorth,south\n"
    expected = api.post("/v1/sites/parse?format=auto", content=bad.encode(),
                        headers={"Content-Type": "text/csv"})
    assert expected.status_code == 422
    browser.find_element(By.CSS_SELECTOR, "#paste-box summary").click()
    browser.find_element(By.ID, "paste").send_keys(bad)
    browser.find_element(By.ID, "paste-load").click()
    wait(browser, lambda d: visible(d, "#sites-problem"), what="parse problem")
    assert expected.json()["detail"] in text(browser, "#sites-problem")
    assert browser.find_element(By.ID, "submit").get_attribute("disabled") is not None

    # A request the API refuses: its detail and field, and the field's input marked.
    load_file(browser, csv_file(20))
    browser.find_element(By.ID, "fleet-on").click()
    set_value(browser, "#vehicles .vt-range", -5)
    browser.find_element(By.ID, "submit").click()
    wait(browser, lambda d: visible(d, "#submit-problem"), what="submit problem")
    body = {"sites": geo_sites(20), "vehicles": [{"id": "drone", "count": 2,
                                                  "max_distance_m": -5, "end": "start"}]}
    problem = api.post("/v1/jobs", json=body).json()
    shown = text(browser, "#submit-problem")
    assert problem["field"] == "vehicles[0].max_distance_m"
    assert shown.splitlines()[0] == problem["detail"]  # it names the field
    assert "invalid" in (browser.find_element(By.CSS_SELECTOR, "#vehicles .vt-range")
                         .get_attribute("class") or "")


def test_zoom_pan_and_hover_on_20k_sites(browser: WebDriver, console_server: Serve) -> None:
    open_console(browser, console_server)
    # A synthetic result through the page's hook: 20,000 sites on a 160 x 125 grid,
    # 100 routes of 199 waypoints from site 0 (sites 200, 400, ... are in none).
    browser.execute_script("""
        const sites = [], routes = [];
        for (let i = 0; i < 20000; i++) sites.push([i % 160, Math.floor(i / 160)]);
        for (let k = 0; k < 100; k++) {
          const r = [0];
          for (let j = 1; j < 200; j++) r.push(k * 200 + j);
          routes.push(r);
        }
        window.dttgfConsole.render({kind: 'planar', sites, routes, home: 0});""")
    st = stats(browser)
    assert (st["sitesDrawn"], st["routesDrawn"]) == (19999, 100)  # the home drawn apart
    assert painted(browser) > 20000
    tip = hover_site(browser, 5 * 200 + 17)
    assert "#1017" in tip and "route 5" in tip and "stop 17 of 199" in tip

    def view() -> list[float]:
        out: list[float] = browser.execute_script(
            "const m = window.dttgfConsole.map; return [m.s, m.cx, m.cy]")
        return out

    s0, cx0, cy0 = view()
    canvas = browser.find_element(By.ID, "map")
    ActionChains(browser).scroll_from_origin(_origin(canvas), 0, -300).perform()
    wait(browser, lambda d: view()[0] > s0 * 1.2, what="wheel zoom")
    s1, cx1, _ = view()
    ActionChains(browser).move_to_element(canvas).click_and_hold().move_by_offset(
        120, 60).release().perform()
    wait(browser, lambda d: abs(view()[1] - cx1) > 1, what="drag pan")
    s2, cx2, _ = view()
    assert s2 == s1 and cx2 == pytest.approx(cx1 - 120 / s1, rel=0.05)
    browser.find_element(By.ID, "zoom-fit").click()
    wait(browser, lambda d: view() == pytest.approx([s0, cx0, cy0]), what="fit")


def _origin(canvas: Any) -> Any:
    from selenium.webdriver.common.actions.wheel_input import ScrollOrigin

    return ScrollOrigin.from_element(canvas)


def test_no_request_leaves_the_machine(browser: WebDriver, console_server: Serve,
                                       csv_file: Callable[..., Path]) -> None:
    # The whole page in use: load, plan, watch, result, hover, select, export link.
    open_console(browser, console_server)
    load_file(browser, csv_file(200))
    set_value(browser, "#time-limit", 1)
    browser.find_element(By.ID, "fleet-on").click()
    set_value(browser, "#vehicles .vt-max-sites", 80)
    browser.find_element(By.ID, "submit").click()
    wait(browser, lambda d: job_id(d), what="job opened")
    assert wait_terminal(browser) == "succeeded"
    hover_site(browser, 5)
    browser.find_element(By.CSS_SELECTOR, '#routes tbody tr[data-route="1"]').click()
    browser.find_element(By.ID, "zoom-in").click()
    browser.find_element(By.ID, "jobs-refresh").click()
    time.sleep(1)
    urls = requested_urls(browser)
    paths = {u.split("//", 1)[1].split("/", 1)[1].split("?")[0] for u in urls if "//" in u}
    # The log saw the page's own traffic (so the check below is not vacuous)...
    assert {"", "console/console.js", "console/config.json", "v1/solvers",
            "v1/sites/parse", "v1/jobs"} <= paths, paths
    # ...and nothing of it left 127.0.0.1.
    assert non_local(urls) == []


def test_browser_log_has_no_errors(browser: WebDriver, console_server: Serve) -> None:
    open_console(browser, console_server)
    try:
        browser.execute_script("window.dttgfConsole.map.drawNow()")
    except JavascriptException as exc:  # pragma: no cover - the failure message
        raise AssertionError(exc.msg) from None
    time.sleep(1)  # the first readiness and job-list calls
    log: list[dict[str, Any]] = browser.get_log("browser")  # type: ignore[attr-defined]
    assert [e for e in log if e["level"] == "SEVERE"] == []


def test_an_api_key_is_asked_for_kept_and_sent(browser: WebDriver, console_server: Serve,
                                               redis_client: Any, downloads: Path) -> None:
    from app.service.access import KeyRegistry
    from app.service.store import API_KEY_NAMES, API_KEYS

    key = KeyRegistry(redis_client).add(f"console-{os.getpid()}")
    try:
        with httpx.Client(base_url=console_server.base, timeout=60,
                          headers={"Authorization": f"Bearer {key}"}) as keyed:
            jid = api_job(keyed, {"sites": geo_sites(30, seed=5), "home": "base",
                                  "time_limit_s": 0.5})
        # The first 401 opens the key form, with the API's reason.
        browser.get(console_server.base + f"/#job={jid}")
        wait(browser, lambda d: visible(d, "#key-form"), what="the key form")
        assert "API key" in text(browser, "#key-note")
        set_value(browser, "#api-key", key)
        browser.find_element(By.ID, "key-save").click()
        # Reloaded with the key: the catalog, the job and its result load.
        wait(browser, lambda d: d.execute_script(
            "return document.body.dataset.ready === '1' && "
            "document.querySelectorAll('#solver option').length > 0"), what="start-up")
        assert browser.execute_script("return sessionStorage.getItem('dttgf.apiKey')") == key
        assert browser.execute_script("return localStorage.getItem('dttgf.apiKey')") is None
        assert "✓" in text(browser, "#key-button")
        wait(browser, lambda d: visible(d, "#result-card"), JOB_TIMEOUT, "result shown")
        wait(browser, lambda d: d.find_elements(By.CSS_SELECTOR, f"#jobs li[data-job='{jid}']"),
             what="the key's job listed")
        # A download cannot carry the key in a link: fetched with it, saved from a blob.
        Select(browser.find_element(By.ID, "export-format")).select_by_value("csv")
        before = {p.name for p in downloads.iterdir()}
        browser.find_element(By.ID, "download").click()
        rows = list(csv.reader(io.StringIO(new_download(downloads, before).read_text())))
        assert len(rows) > 30
    finally:
        # Open again for the module's other tests.
        redis_client.delete(API_KEYS, API_KEY_NAMES)
