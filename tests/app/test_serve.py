"""``dttgf serve`` end to end: an embedded Redis, the API and two real workers."""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
import urllib.request
from queue import Empty, Queue

from tests.app.conftest import free_port, redis_server_binary


def test_serve_says_when_it_is_ready() -> None:
    redis_server_binary()  # the embedded Redis needs it on PATH
    port = free_port()
    # No DTTGF_* from the caller: serve starts its own Redis and picks its ports.
    env = {k: v for k, v in os.environ.items() if not k.startswith("DTTGF_")}
    p = subprocess.Popen([sys.executable, "-m", "app.cli", "serve", "--port", str(port),
                          "--grpc-port", str(free_port()), "--workers", "2"],
                         env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines: Queue[str] = Queue()
    def pump() -> None:
        assert p.stderr is not None
        for line in p.stderr:
            lines.put(line)

    threading.Thread(target=pump, daemon=True).start()
    seen: list[str] = []
    try:
        # A cold numba cache makes the first worker compile every kernel: be patient.
        deadline = time.monotonic() + 600
        while not any(x.startswith("dttgf: ready after") for x in seen):
            assert p.poll() is None, "".join(seen)
            assert time.monotonic() < deadline, "".join(seen)
            with contextlib.suppress(Empty):
                seen.append(lines.get(timeout=1))
        text = "".join(seen)
        assert f"serving on http://127.0.0.1:{port}" in text
        # The loading notice is printed only when the API came up first.
        if "is loading its numba kernels" in text:
            assert text.index("is loading") < text.index("ready after")
            assert "/readyz answers 503" in text and "the other 1 start" in text
        assert re.search(r"ready after \d+ s", text)
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/readyz", timeout=5) as resp:
            assert resp.status == 200
        # The second worker starts after the first is ready, and registers too.
        deadline = time.monotonic() + 120
        while True:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/readyz", timeout=5) as resp:
                if len(json.load(resp)["workers"]) == 2:
                    break
            assert time.monotonic() < deadline
            time.sleep(0.2)
    finally:
        p.send_signal(signal.SIGINT)
        p.wait(timeout=30)
