"""Console fixtures: one real ``dttgf serve`` for the module's browser tests, and a fresh
headless Chromium per test (with its own download folder)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import redis

from tests.app.conftest import REDIS_URL
from tests.app.console.browser import (
    Serve,
    browser_missing,
    chrome,
    non_local,
    requested_urls,
)


@pytest.fixture(scope="module")
def console_server(redis_client: redis.Redis, tmp_path_factory: pytest.TempPathFactory
                   ) -> Iterator[Serve]:
    """``dttgf serve`` against the test Redis database, with its real worker.

    Module-scoped: it stops when the module's tests are done, so that its worker (whose
    reaper watches every job's lease) is not left beside the other service tests.
    """
    reason = browser_missing()
    if reason:
        pytest.skip(reason)
    log = tmp_path_factory.mktemp("console-serve") / "serve.log"
    server = Serve(REDIS_URL, log).start()
    yield server
    server.stop()


@pytest.fixture()
def downloads(tmp_path: Path) -> Path:
    d = tmp_path / "downloads"
    d.mkdir()
    return d


@pytest.fixture()
def browser(downloads: Path) -> Iterator[Any]:
    reason = browser_missing()
    if reason:
        pytest.skip(reason)
    driver = chrome(downloads)
    try:
        yield driver
        # Whatever the test did, the page asked for nothing outside this machine.
        leaked = non_local(requested_urls(driver))
    finally:
        driver.quit()
    assert leaked == [], f"the page requested other hosts: {leaked}"
