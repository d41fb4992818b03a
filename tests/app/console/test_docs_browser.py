"""/docs and /redoc render in a real headless Chromium with nothing fetched from outside
127.0.0.1 (Swagger UI and ReDoc are served by the app: fastapi-offline).

ReDoc's bundle always asks for its logo on cdn.redoc.ly; the pages' Content-Security-
Policy makes the browser block that before it is sent. The checks below therefore count
what the browser really sent: asked for and not blocked by the policy."""

from __future__ import annotations

import json
from typing import Any

from selenium.webdriver.common.by import By
from selenium.webdriver.support.ui import WebDriverWait

from tests.app.console.browser import Serve, non_local


def sent_urls(driver: Any) -> tuple[list[str], list[str]]:
    """(URLs the page sent, URLs the CSP blocked) since the last read of the log."""
    asked: dict[str, str] = {}
    blocked: set[str] = set()
    for entry in driver.get_log("performance"):
        msg = json.loads(entry["message"])["message"]
        if msg.get("method") == "Network.requestWillBeSent":
            asked[msg["params"]["requestId"]] = msg["params"]["request"]["url"]
        elif msg.get("method") == "Network.loadingFailed" and \
                msg["params"].get("blockedReason") == "csp":
            blocked.add(msg["params"]["requestId"])
    return ([u for r, u in asked.items() if r not in blocked],
            [u for r, u in asked.items() if r in blocked])


def test_swagger_ui_renders_offline_with_both_examples(browser: Any,
                                                       console_server: Serve) -> None:
    browser.get(console_server.base + "/docs")
    WebDriverWait(browser, 60).until(
        lambda d: d.find_elements(By.CSS_SELECTOR, ".opblock-tag-section"))
    tags = {e.get_attribute("data-tag") for e in
            browser.find_elements(By.CSS_SELECTOR, ".opblock-tag")}
    assert {"jobs", "plans", "sites", "catalog", "health"} <= tags, tags
    # Open "submit a job": its example menu offers both site kinds.
    browser.find_element(By.CSS_SELECTOR, "#operations-jobs-submit_job_v1_jobs_post").click()
    WebDriverWait(browser, 30).until(lambda d: d.find_elements(
        By.CSS_SELECTOR, "#operations-jobs-submit_job_v1_jobs_post .examples-select"))
    options = [o.get_attribute("value") for o in browser.find_elements(
        By.CSS_SELECTOR, "#operations-jobs-submit_job_v1_jobs_post .examples-select option")]
    assert {"geographic", "planar", "fleet"} <= set(options), options
    urls, blocked = sent_urls(browser)
    assert any(u.endswith("/openapi.json") for u in urls), urls
    assert any("swagger-ui-bundle.js" in u for u in urls), urls
    assert non_local(urls) == [] and blocked == []


def test_redoc_renders_offline(browser: Any, console_server: Serve) -> None:
    browser.get(console_server.base + "/redoc")
    WebDriverWait(browser, 60).until(
        lambda d: "Submit Job" in d.find_element(By.TAG_NAME, "body").text)
    urls, blocked = sent_urls(browser)
    assert any("redoc.standalone.js" in u for u in urls), urls
    assert non_local(urls) == []
    assert all("cdn.redoc.ly" in u for u in blocked), blocked
