"""The console's browser setup, shared by its tests and by the screenshot and benchmark
scripts in ``benchmarks/``: Debian's headless Chromium driven through Debian's
chromedriver (both paths given, so Selenium Manager never downloads a browser or a
driver), and a real ``dttgf serve`` on free ports.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any
from urllib.parse import urlsplit

CHROMIUM = "/usr/bin/chromium"
CHROMEDRIVER = "/usr/bin/chromedriver"
LOCAL_HOSTS = frozenset({"127.0.0.1", "localhost", "::1", "[::1]"})
# Page-internal URL schemes: nothing leaves the machine for these.
LOCAL_SCHEMES = frozenset({"data", "blob", "about", "chrome", "chrome-error", "devtools"})


def browser_missing() -> str | None:
    """Why the browser tests cannot run here, or None."""
    missing = [p for p in (CHROMIUM, CHROMEDRIVER) if not os.access(p, os.X_OK)]
    if missing:
        return (f"{' and '.join(missing)} missing: the console's browser tests drive Debian's "
                "chromium and chromium-driver (.ci/run installs them with apt)")
    return None


def chrome(download_dir: Path | None = None, width: int = 1440, height: int = 900,
           scale: float = 1.0) -> Any:
    """A headless Chromium WebDriver with the performance log on (for network checks).

    ``width`` x ``height`` is the page's viewport in CSS pixels; ``scale`` its device
    pixel ratio (2 for crisp screenshots).
    """
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage",
                "--no-first-run", "--no-default-browser-check", "--disable-extensions",
                "--disable-background-networking", "--disable-component-update",
                "--disable-sync", "--disable-default-apps", "--disable-features=Translate,"
                "OptimizationHints,MediaRouter,DialMediaRouteProvider",
                f"--window-size={width},{height}", f"--force-device-scale-factor={scale}"):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"performance": "ALL", "browser": "ALL"})
    if download_dir is not None:
        opts.add_experimental_option("prefs", {
            "download.default_directory": str(download_dir),
            "download.prompt_for_download": False, "download.directory_upgrade": True,
            "safebrowsing.enabled": False})
    driver = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=opts)
    # --window-size sizes the window; make the viewport itself exactly width x height.
    driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride", {
        "width": width, "height": height, "deviceScaleFactor": scale, "mobile": False})
    if download_dir is not None:
        driver.execute_cdp_cmd("Browser.setDownloadBehavior", {
            "behavior": "allow", "downloadPath": str(download_dir)})
    return driver


def requested_urls(driver: Any) -> list[str]:
    """Every URL the page asked for since the last call (Network.requestWillBeSent)."""
    urls = []
    for entry in driver.get_log("performance"):
        msg = json.loads(entry["message"])["message"]
        if msg.get("method") == "Network.requestWillBeSent":
            urls.append(msg["params"]["request"]["url"])
    return urls


def non_local(urls: list[str]) -> list[str]:
    """The URLs that would leave this machine."""
    out = []
    for url in urls:
        parts = urlsplit(url)
        if parts.scheme in LOCAL_SCHEMES:
            continue
        if parts.hostname not in LOCAL_HOSTS and f"[{parts.hostname}]" not in LOCAL_HOSTS:
            out.append(url)
    return out


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Serve:
    """A real ``dttgf serve`` (API + one worker) on free ports, against ``redis_url``.

    Its jobs go to queues of their own, so only its own worker runs them (other test
    workers may share the Redis database).
    """

    def __init__(self, redis_url: str, log_path: Path, env: dict[str, str] | None = None,
                 workers: int = 1) -> None:
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        tag = uuid.uuid4().hex[:8]
        self.queue = f"dttgf-console-{tag}"
        self.env = {**os.environ, "DTTGF_REDIS_URL": redis_url, "DTTGF_QUEUE_NAME": self.queue,
                    "DTTGF_SYNC_QUEUE_NAME": f"{self.queue}-sync",
                    "DTTGF_PROGRESS_INTERVAL_S": "0.1", **(env or {})}
        self.redis_url = redis_url
        self.log_path = log_path
        self._log: IO[bytes] | None = None
        self.proc: subprocess.Popen[bytes] | None = None
        self.workers = workers
        self.mine: set[bytes | str] = set()

    def _worker_keys(self) -> set[bytes | str]:
        import redis

        from app.service.store import workers_alive

        return set(workers_alive(redis.Redis.from_url(self.redis_url)))

    def start(self, timeout: float = 600.0) -> Serve:
        before = self._worker_keys()
        self._log = open(self.log_path, "wb")  # noqa: SIM115 (closed in stop())
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--port", str(self.port),
             "--grpc-port", str(free_port()), "--workers", str(self.workers)],
            env=self.env, stdout=self._log, stderr=subprocess.STDOUT)
        try:
            self.wait_ready(timeout)
        except BaseException:
            self.stop()
            raise
        self.mine = self._worker_keys() - before
        return self

    def log(self) -> str:
        return self.log_path.read_text(errors="replace")[-4000:]

    def wait_ready(self, timeout: float) -> None:
        """Until /readyz answers 200 and this serve's own worker listens on its queue
        (a cold numba cache makes the worker compile for about a minute first)."""
        import redis
        from rq import Queue, Worker

        r = redis.Redis.from_url(self.redis_url)
        deadline = time.monotonic() + timeout
        while True:
            assert self.proc is not None
            if self.proc.poll() is not None:
                raise RuntimeError(f"dttgf serve exited ({self.proc.returncode}):\n{self.log()}")
            with contextlib.suppress(urllib.error.URLError, OSError), \
                    urllib.request.urlopen(self.base + "/readyz", timeout=2) as resp:
                if resp.status == 200 and Worker.all(
                        connection=r, queue=Queue(self.queue, connection=r)):
                    return
            if time.monotonic() > deadline:
                raise RuntimeError(f"dttgf serve not ready within {timeout:.0f} s:\n{self.log()}")
            time.sleep(0.3)

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self._log is not None:
            self._log.close()
            self._log = None
        # Its worker is gone: drop an announcement it may have left (a heartbeat written
        # as it stopped), so that a test counting workers right after sees none of it.
        if self.mine:
            import redis

            redis.Redis.from_url(self.redis_url).delete(*self.mine)


@contextlib.contextmanager
def serving(redis_url: str, log_path: Path, env: dict[str, str] | None = None
            ) -> Iterator[Serve]:
    s = Serve(redis_url, log_path, env).start()
    try:
        yield s
    finally:
        s.stop()
