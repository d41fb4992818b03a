"""Per-key quotas (issue 19): one API key floods while another submits normally; is the
second key's submit latency (p99) still under 100 ms?

    python -m benchmarks.quota [--seconds 20] [--flood-threads 8] [--out quota.json]

It starts ``dttgf serve --workers 1`` (embedded Redis in a temp ``--data-dir``, free
ports), adds two keys with ``dttgf keys add`` (the flooder with ``--flood-rate`` and
``--flood-jobs``, the normal key with the defaults), then runs two phases of
``--seconds`` each, on loopback:

* ``alone``: the normal key submits a ``--sites``-site job every ``--every`` seconds
  (each cancelled at once, so its own quota never fills) and nothing else runs;
* ``flood``: the same, while ``--flood-threads`` threads submit with the flooder's key as
  fast as they get answers, or at ``--flood-pace`` requests/s in all (jobs of ``--sites``
  sites at a 60 s time limit: the worker is busy and the flooder's queue fills up to its
  ``max_jobs``; past it and past its rate, every answer is a 429).

Reported per phase: the normal key's submit latency (p50, p90, p99, max) and status codes,
the flooder's status codes and answers per second, and the CPU each process used (ms per
second of the phase: the API, the worker, Redis, and this process with its clients).
``--worker-nice N`` runs the worker at nice N (every thread of it, numba's pool included:
it exists by the time serve is ready) once serve is ready, to see how much of the normal
key's latency is the worker's CPU rather than the API's. Writes JSON (``--out``), stops serve
and removes the temp directory. Numbers depend on the machine (see BENCHMARKS.md for the
one they were taken on).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from benchmarks.serve_harness import ROOT, Serve
from benchmarks.soak import git_commit, machine


def sites(n: int, seed: int) -> list[dict[str, float]]:
    pts = np.random.default_rng(seed).random((n, 2)) * 5000
    return [{"x": float(x), "y": float(y)} for x, y in pts]


def add_key(serve: Serve, name: str, *args: str) -> str:
    """``dttgf keys add`` against serve's embedded Redis (found through its data dir)."""
    res = subprocess.run([sys.executable, "-m", "app.cli", "keys", "--data-dir",
                          str(serve.data_dir), "add", name, *args], cwd=ROOT, env=serve.env,
                         capture_output=True, text=True, timeout=120, check=True)
    return res.stdout.strip().splitlines()[-1]


def normal_client(base: str, key: str, n: int, every: float, seconds: float,
                  out: dict[str, Any]) -> None:
    """One job every ``every`` s for ``seconds``: the submit's latency, then a cancel."""
    lat: list[float] = []
    codes: Counter[int] = Counter()
    h = {"Authorization": f"Bearer {key}"}
    body = {"sites": sites(n, 1), "time_limit_s": 5}
    with httpx.Client(base_url=base, headers=h, timeout=30) as c:
        end = time.monotonic() + seconds
        nxt = time.monotonic()
        while time.monotonic() < end:
            t = time.perf_counter()
            resp = c.post("/v1/jobs", json=body)
            lat.append((time.perf_counter() - t) * 1000)
            codes[resp.status_code] += 1
            if resp.status_code == 202:
                c.delete(f"/v1/jobs/{resp.json()['job_id']}")
            nxt += every
            time.sleep(max(0.0, nxt - time.monotonic()))
    out["latency_ms"] = lat
    out["codes"] = dict(codes)


def flooder(base: str, key: str, n: int, stop: threading.Event, codes: Counter[int],
            lock: threading.Lock, every: float) -> None:
    """Submits until ``stop``: one every ``every`` s, or as fast as answers come (0)."""
    h = {"Authorization": f"Bearer {key}"}
    body = {"sites": sites(n, 2), "time_limit_s": 60}
    with httpx.Client(base_url=base, headers=h, timeout=30) as c:
        nxt = time.monotonic()
        while not stop.is_set():
            try:
                code = c.post("/v1/jobs", json=body).status_code
            except httpx.HTTPError:
                code = 0
            with lock:
                codes[code] += 1
            if every > 0:
                nxt += every
                time.sleep(max(0.0, nxt - time.monotonic()))


def cpu_s(pid: int) -> float:
    """CPU seconds (user + system) ``pid`` has used so far, 0 when it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def processes(serve: Serve) -> dict[str, list[int]]:
    """The pids whose CPU the report gives, by role."""
    return {"api": [p for p in [serve.api_pid()] if p is not None],
            "worker": serve.worker_pids(), "redis": serve.children("redis-server"),
            "bench": [os.getpid()]}


def renice(pid: int, nice: int) -> None:
    """Every thread of ``pid`` at ``nice`` (a thread's nice is its own on Linux)."""
    for tid in os.listdir(f"/proc/{pid}/task"):
        os.setpriority(os.PRIO_PROCESS, int(tid), nice)


def stats(lat: list[float]) -> dict[str, float]:
    a = np.asarray(lat)
    if not a.size:
        return {}
    return {"n": int(a.size), "p50_ms": round(float(np.percentile(a, 50)), 1),
            "p90_ms": round(float(np.percentile(a, 90)), 1),
            "p99_ms": round(float(np.percentile(a, 99)), 1),
            "max_ms": round(float(a.max()), 1)}


def phase(serve: Serve, a: argparse.Namespace, normal: str, flood_key: str | None
          ) -> dict[str, Any]:
    out: dict[str, Any] = {}
    stop = threading.Event()
    codes: Counter[int] = Counter()
    lock = threading.Lock()
    threads = []
    if flood_key is not None:
        every = a.flood_threads / a.flood_pace if a.flood_pace > 0 else 0.0
        threads = [threading.Thread(target=flooder, args=(serve.base, flood_key, a.sites,
                                                          stop, codes, lock, every),
                                    daemon=True)
                   for _ in range(a.flood_threads)]
        for t in threads:
            t.start()
        time.sleep(1.0)  # the flooder's queue fills and its 429s begin
    pids = processes(serve)
    t0 = time.monotonic()
    cpu0 = {role: sum(cpu_s(p) for p in ps) for role, ps in pids.items()}
    with lock:
        codes.clear()
    normal_client(serve.base, normal, a.sites, a.every, a.seconds, out)
    took = time.monotonic() - t0
    cpu = {role: round(1e3 * (sum(cpu_s(p) for p in ps) - cpu0[role]) / took, 1)
           for role, ps in pids.items()}
    stop.set()
    for t in threads:
        t.join(timeout=30)
    res: dict[str, Any] = {"normal": {**stats(out["latency_ms"]), "codes": out["codes"]},
                           "cpu_ms_per_s": cpu}
    if flood_key is not None:
        total = sum(codes.values())
        res["flooder"] = {"codes": dict(codes), "answers_per_s": round(total / took, 1)}
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--every", type=float, default=0.1, help="the normal key's pace (s)")
    ap.add_argument("--sites", type=int, default=50)
    ap.add_argument("--flood-threads", type=int, default=8)
    ap.add_argument("--flood-pace", type=float, default=0.0,
                    help="the flooder's requests per second, all threads together (0: each "
                    "thread as fast as its answers come)")
    ap.add_argument("--flood-rate", default="50/second")
    ap.add_argument("--flood-jobs", type=int, default=20)
    ap.add_argument("--ready-timeout", type=float, default=900)
    ap.add_argument("--worker-nice", type=int, default=0,
                    help="run the worker at this nice value (0: as serve starts it)")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    tmp = Path(tempfile.mkdtemp(prefix="dttgf-quota-"))
    serve = Serve(tmp / "data", tmp / "serve.log", workers=1)
    report: dict[str, Any] = {"commit": git_commit(), "machine": machine(),
                              "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                              "args": {k: (str(v) if isinstance(v, Path) else v)
                                       for k, v in vars(a).items()}}
    try:
        serve.start()
        print(f"quota: serve ready in {serve.wait_ready(timeout=a.ready_timeout):.0f} s",
              flush=True)
        flood_key = add_key(serve, "flooder", "--rate", a.flood_rate, "--max-jobs",
                            str(a.flood_jobs))
        normal = add_key(serve, "normal")
        if a.worker_nice:
            for pid in serve.worker_pids():
                renice(pid, a.worker_nice)
        with open("/proc/loadavg") as fh:
            report["loadavg_before"] = fh.read().split()[:3]
        report["alone"] = phase(serve, a, normal, None)
        print("quota: alone", json.dumps(report["alone"]), flush=True)
        report["flood"] = phase(serve, a, normal, flood_key)
        print("quota: flood", json.dumps(report["flood"]), flush=True)
        with open("/proc/loadavg") as fh:
            report["loadavg_after"] = fh.read().split()[:3]
    finally:
        serve.stop()
        shutil.rmtree(tmp, ignore_errors=True)
    if a.out is not None:
        a.out.write_text(json.dumps(report, indent=1) + "\n")
    p99 = report["flood"]["normal"].get("p99_ms")
    print(f"quota: the normal key's submit p99 under the flood: {p99} ms "
          f"({'under' if p99 is not None and p99 < 100 else 'NOT under'} 100 ms)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
