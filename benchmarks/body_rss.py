"""Peak memory of a real API process answering one oversized site list (issue 18).

Starts ``uvicorn app.main:app`` from ``--src`` (a checkout: the tree to measure), posts
one body of about ``--mb`` MiB holding as many small planar sites as fit (18 bytes each:
1.86 million in 32 MiB) to ``POST /v1/jobs``, and prints the answer's status and time,
the process's resident memory before and its peak (``VmHWM``), and the longest
``/healthz`` answer while the body was being handled (the event loop's stall).

    python benchmarks/body_rss.py --src . --redis redis://127.0.0.1:6379/13

The server inherits the environment (``DTTGF_MAX_BODY_BYTES=33554432`` keeps the body
limit of 32 MiB, so that a 32 MiB body reaches the site count).

Not a test: the numbers go in the report of the change that moves them.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _status_kb(pid: int, key: str) -> int:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith(key + ":"):
                return int(line.split()[1])
    raise KeyError(key)


def body(mib: float, sites: int | None = None) -> tuple[bytes, int]:
    """``{"sites": [{"x":123,"y":456}, ...]}`` of at most ``mib`` MiB (or of ``sites``
    sites), and its site count."""
    item = b'{"x":123,"y":456}'
    n = sites if sites is not None else int((mib * 1024 * 1024 - 16) // (len(item) + 1))
    return b'{"sites":[' + b",".join([item] * n) + b"]}", n


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--src", default=".", help="the checkout to run (PYTHONPATH)")
    ap.add_argument("--redis", default="redis://127.0.0.1:6379/13")
    ap.add_argument("--mb", type=float, default=32.0)
    ap.add_argument("--sites", type=int, default=None,
                    help="send this many sites instead (e.g. 100000: a valid job, queued "
                    "on a queue no worker serves)")
    args = ap.parse_args()
    port = _port()
    env = {**os.environ, "PYTHONPATH": os.path.abspath(args.src), "DTTGF_REDIS_URL": args.redis,
           "DTTGF_QUEUE_NAME": "dttgf-bench-body-rss"}
    proc = subprocess.Popen([sys.executable, "-m", "uvicorn", "app.main:app", "--port",
                             str(port), "--log-level", "warning"], env=env,
                            cwd=os.path.abspath(args.src))
    base = f"http://127.0.0.1:{port}"
    try:
        for _ in range(200):
            try:
                urllib.request.urlopen(base + "/healthz", timeout=1).read()
                break
            except OSError:
                time.sleep(0.05)
        data, n = body(args.mb, args.sites)
        rss0 = _status_kb(proc.pid, "VmRSS")
        stop = threading.Event()
        worst = [0.0]

        def poll() -> None:
            while not stop.is_set():
                t = time.perf_counter()
                with contextlib.suppress(OSError):
                    urllib.request.urlopen(base + "/healthz", timeout=30).read()
                worst[0] = max(worst[0], time.perf_counter() - t)
                time.sleep(0.02)

        th = threading.Thread(target=poll, daemon=True)
        th.start()
        req = urllib.request.Request(base + "/v1/jobs", data=data, method="POST",
                                     headers={"content-type": "application/json"})
        t = time.perf_counter()
        try:
            with urllib.request.urlopen(req, timeout=120) as resp:
                status, text = resp.status, resp.read()[:200]
        except urllib.error.HTTPError as exc:
            status, text = exc.code, exc.read()[:200]
        except urllib.error.URLError as exc:
            # A 413 from Content-Length alone: the server answers and closes while the
            # body is still being sent.
            status, text = 0, f"connection closed while sending: {exc.reason}".encode()
        elapsed = time.perf_counter() - t
        time.sleep(0.3)
        stop.set()
        th.join()
        peak = _status_kb(proc.pid, "VmHWM")
        print(f"src={args.src} body={len(data) / 2**20:.1f} MiB sites={n}")
        print(f"status={status} in {elapsed:.2f} s: {text.decode(errors='replace')}")
        print(f"rss_before={rss0 / 1024:.0f} MiB peak_rss={peak / 1024:.0f} MiB "
              f"worst_healthz={worst[0]:.2f} s")
    finally:
        proc.terminate()
        proc.wait(timeout=10)
    return 0


if __name__ == "__main__":
    sys.exit(main())
