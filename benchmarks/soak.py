"""Soak (issue 18): mixed jobs against a real ``dttgf serve`` while its processes are
killed, and an account of every job at the end.

    python -m benchmarks.soak [--jobs 1000] [--mode external|embedded] [--out soak.json]

It starts ``dttgf serve --workers 2`` on free ports with a private ``--data-dir`` and
waits for ``/readyz``. Client threads then submit ``--jobs`` valid jobs over REST (20-500
sites, planar and lat/lon, some with a fleet with ``max_distance_m``/``max_sites``, time
limits 0.2-1 s, some ``deterministic``, some cancelled: half right after they were
accepted, half once seen running, those with a 3 s limit so that the cancel lands mid-way)
and a few invalid requests (4xx expected; not counted as accepted), keeping at most
``--backlog`` accepted jobs unfinished, so that the faults land on a service under steady
load (just before the API kill and the Redis restart ``--fault-burst`` more submissions
are let through, and the fault waits for one to be on the wire). Faults while it runs:

* every ``--kill-every`` s (10) one worker child of serve gets SIGKILL (a worker that is
  running a job first; with ``--kill-policy keep-one``, the default, only while another
  worker is up, so the service keeps working; ``always`` kills whenever one is up);
  serve restarts it;
* the API child gets SIGKILL once (``--api-kill-at``, a fraction of the jobs accepted);
  serve restarts it and clients retry connection errors with backoff;
* Redis is restarted once (``--redis-restart-at``). ``--mode external`` (the default):
  serve runs on ``DTTGF_REDIS_URL``, a ``redis-server --appendonly yes`` of the soak's own,
  which gets ``SHUTDOWN`` (AOF flushed), stays down ``--redis-down-s`` and starts again on
  the same port and files. ``--mode embedded``: serve's own Redis, which serve cannot
  restart alone (it does not supervise it), so the whole ``dttgf serve`` gets SIGTERM and
  starts again on the same ``--data-dir`` (a restart of the machine's service).

Then every accepted job is polled to a terminal state (``--deadline`` for the whole run)
and classified: succeeded (the result is checked: the tour visits every site once from
home; the routes cover every site once, within ``max_distance_m`` and ``max_sites``),
failed with a reason, cancelled, lost (404, or not terminal at the deadline), and ran
twice to completion. The last comes from Redis's own append-only file, which keeps every
write of the run (the soak's Redis never rewrites it; serve's embedded one is told not
to): a job "ran to completion" each time a worker wrote its ``result``; two such writes
mean two attempts both finished. Jobs found in the jobs index but never acknowledged to a
client (a submit whose answer was lost to a fault) are reported as orphans. Prints a
table, writes JSON (``--out``), and stops every process and removes its temp directory
(``--keep`` keeps it).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx
import redis

from app.service.store import workers_alive
from benchmarks.serve_harness import ROOT, RedisServer, Serve, pid_alive

TERMINAL = frozenset({"succeeded", "failed", "cancelled"})
JOB_HASH = re.compile(rb"^dttgf:job:[0-9a-f]{32}$")
# A worker's name is <host>-<pid>-<6 hex> (workers.runtime.worker_name), -rK after a
# reconnect.
WORKER_PID = re.compile(r"-(\d+)-[0-9a-f]{6}(?:-r\d+)?$")


def _text(v: Any) -> str:
    """A Redis reply (bytes: our clients do not decode) as text."""
    return v.decode() if isinstance(v, bytes) else str(v)


# ----------------------------------------------------------------------------- jobs
def _sites(rng: random.Random, n: int, geo: bool, ids: bool) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    for i in range(n):
        if geo:
            s: dict[str, Any] = {"lat": round(47.40 + rng.uniform(-0.03, 0.03), 7),
                                 "lon": round(8.54 + rng.uniform(-0.045, 0.045), 7)}
        else:
            s = {"x": round(rng.uniform(0, 5000), 3), "y": round(rng.uniform(0, 5000), 3)}
        if ids:
            s["id"] = f"s{i}"
        out.append(s)
    return out


def _dist_m(a: dict[str, Any], b: dict[str, Any]) -> float:
    if "x" in a:
        return math.hypot(a["x"] - b["x"], a["y"] - b["y"])
    p1, p2 = math.radians(a["lat"]), math.radians(b["lat"])
    dp, dl = p2 - p1, math.radians(b["lon"] - a["lon"])
    h = math.sin(dp / 2) ** 2 + math.cos(p1) * math.cos(p2) * math.sin(dl / 2) ** 2
    return 2 * 6_371_008.8 * math.asin(math.sqrt(h))


def make_job(rng: random.Random, idx: int, sizes: tuple[int, int],
             tls: tuple[float, float], p_fleet: float, p_det: float,
             p_cancel: float) -> tuple[dict[str, Any], dict[str, Any]]:
    """(spec, body) of one valid job. Sizes are log-uniform in ``sizes``."""
    n = round(math.exp(rng.uniform(math.log(sizes[0]), math.log(sizes[1]))))
    geo = rng.random() < 0.5
    ids = rng.random() < 0.5
    sites = _sites(rng, n, geo, ids)
    tl = round(rng.uniform(*tls), 2)
    body: dict[str, Any] = {"sites": sites, "time_limit_s": tl, "seed": idx}
    spec: dict[str, Any] = {"idx": idx, "n": n, "kind": "geo" if geo else "planar",
                            "ids": ids, "time_limit_s": tl, "fleet": None,
                            "deterministic": False, "cancel": None}
    if rng.random() < p_fleet:
        far = max(_dist_m(sites[0], s) for s in sites)
        count = rng.randint(1, 3)
        veh = {"id": "drone", "count": count, "max_distance_m": round(2.6 * far + 1, 1),
               "max_sites": max(5, n // rng.randint(2, 6))}
        body["vehicles"] = [veh]
        body["objective"] = rng.choice(["min_total", "min_max"])
        spec["fleet"] = {**veh, "objective": body["objective"]}
    if rng.random() < p_det:
        body["deterministic"] = True
        spec["deterministic"] = True
    if rng.random() < 0.5:
        body["home"] = "s0" if ids else 0
    if rng.random() < p_cancel:
        # Half are cancelled while queued (right after they were accepted), half while
        # running: those get a 3 s time limit, so that the cancel lands mid-way.
        when = rng.choice(["queued", "running"])
        if when == "running":
            body["time_limit_s"] = spec["time_limit_s"] = 3.0
        spec["cancel"] = {"when": when, "after_s": round(rng.uniform(0.0, 0.5), 2)}
    return spec, body


def invalid_bodies(rng: random.Random) -> list[tuple[str, Any]]:
    """(what, body) of requests the API must refuse with a 4xx. A ``bytes`` body is sent
    as is (not JSON)."""
    ok = _sites(rng, 30, False, False)
    geo = _sites(rng, 30, True, False)
    return [
        ("no sites", {"sites": []}),
        ("mixed site kinds", {"sites": ok[:10] + geo[:10]}),
        ("time_limit_s 0", {"sites": ok, "time_limit_s": 0}),
        ("home out of range", {"sites": ok, "home": 99}),
        ("a site out of every route's range", {"sites": ok, "vehicles": [
            {"count": 1, "max_distance_m": 1.0}]}),
        ("unknown decoder", {"sites": ok, "decoder": "no-such-decoder"}),
        ("not JSON", b"{this is not json"),
        ("time_limit_s over the maximum", {"sites": ok, "time_limit_s": 1e9}),
    ]


# ----------------------------------------------------------------------------- state
@dataclass
class JobRec:
    spec: dict[str, Any]
    body: dict[str, Any]
    job_id: str
    accepted_at: float
    cancel_due: float | None = None
    cancel_sent_at: float | None = None
    cancel_answer: str | None = None
    seen: list[tuple[float, str, int]] = field(default_factory=list)
    terminal_at: float | None = None
    not_found: int = 0
    final: dict[str, Any] | None = None
    check: str | None = None  # result check: "ok", "no result", or what is wrong


@dataclass
class Stats:
    conn_errors: int = 0
    http_5xx: Counter = field(default_factory=Counter)
    invalid_codes: list[tuple[str, int | None]] = field(default_factory=list)
    submit_gave_up: int = 0
    poll_errors: int = 0
    poll_5xx: int = 0


class Soak:
    def __init__(self, args: argparse.Namespace) -> None:
        self.a = args
        self.rng = random.Random(args.seed)
        self.tmp = Path(tempfile.mkdtemp(prefix="dttgf-soak-"))
        self.redis: RedisServer | None = None
        if args.mode == "external":
            self.redis = RedisServer(self.tmp / "redis")
        self.serve = Serve(self.tmp / "data", self.tmp / "serve.log", workers=args.workers,
                           redis_url=self.redis.url if self.redis else None,
                           env=dict(kv.split("=", 1) for kv in args.env))
        self.lock = threading.Lock()
        self.jobs: dict[str, JobRec] = {}
        self.active: set[str] = set()
        self.stats = Stats()
        self.events: list[dict[str, Any]] = []
        self.t0 = time.monotonic()
        self.stop = threading.Event()
        self.submitting_done = threading.Event()
        self.faults_done = threading.Event()
        self.faults_idle = threading.Event()  # the fault thread has nothing more to do
        self.closed = threading.Event()  # every process is stopped
        self.pending: list[tuple[dict[str, Any], Any]] = []
        self.burst = 0  # submissions allowed past the backlog (just before a fault)
        self.inflight = 0  # POSTs on the wire
        self.n_valid = args.jobs
        self._rclients: dict[str, redis.Redis] = {}
        self.api_kills = 0
        self.redis_restarts = 0
        self.worker_kills: list[dict[str, Any]] = []
        self.kill_skips: Counter = Counter()

    # -------------------------------------------------------------- helpers
    def now(self) -> float:
        return round(time.monotonic() - self.t0, 3)

    def event(self, kind: str, **kw: Any) -> None:
        e = {"t": self.now(), "kind": kind, **kw}
        with self.lock:
            self.events.append(e)
        print(f"[{e['t']:8.1f}s] {kind} " + " ".join(f"{k}={v}" for k, v in kw.items()),
              flush=True)

    def r(self) -> redis.Redis:
        """A client of the Redis serve uses (instrumentation: reads only, and CONFIG)."""
        url = self.serve.redis_url()
        if url not in self._rclients:
            self._rclients[url] = redis.Redis.from_url(url, socket_timeout=5)
        return self._rclients[url]

    def accepted_count(self) -> int:
        with self.lock:
            return len(self.jobs)

    # -------------------------------------------------------------- start/stop
    def start(self) -> None:
        if self.redis:
            self.redis.start()
        self.serve.start()
        ready = self.serve.wait_ready(timeout=self.a.ready_timeout)
        self.keep_aof_history()
        self.event("ready", seconds=round(ready, 1), api=self.serve.base,
                   grpc=self.serve.grpc_port, redis=self.serve.redis_url())

    def keep_aof_history(self) -> None:
        """The AOF must keep every write for the twice-to-completion check: no rewrite.
        (The soak's own Redis is started so; serve's embedded one is told here.)"""
        with contextlib.suppress(redis.RedisError):
            self.r().config_set("auto-aof-rewrite-percentage", 0)

    def close(self) -> None:
        self.stop.set()
        rc = self.serve.stop()
        self.event("serve stopped", rc=rc)
        if self.redis:
            self.redis.shutdown()

    # -------------------------------------------------------------- submit
    def post(self, c: httpx.Client, body: Any, retry: bool = True) -> httpx.Response | None:
        """POST /v1/jobs, retrying connection errors and 5xx with backoff (for at most
        ``--submit-timeout`` s). None when it gave up."""
        deadline = time.monotonic() + self.a.submit_timeout
        delay = 0.2
        while not self.stop.is_set():
            with self.lock:
                self.inflight += 1
            try:
                if isinstance(body, bytes):
                    resp = c.post("/v1/jobs", content=body,
                                  headers={"content-type": "application/json"})
                else:
                    resp = c.post("/v1/jobs", json=body)
            except httpx.TransportError:
                with self.lock:
                    self.stats.conn_errors += 1
                resp = None
            finally:
                with self.lock:
                    self.inflight -= 1
            if resp is not None and resp.status_code < 500:
                return resp
            if resp is not None:
                with self.lock:
                    self.stats.http_5xx[resp.status_code] += 1
            if not retry or time.monotonic() > deadline:
                return resp
            wait = delay
            if resp is not None and resp.headers.get("retry-after", "").isdigit():
                wait = max(wait, float(resp.headers["retry-after"]))
            time.sleep(wait)
            delay = min(5.0, delay * 2)
        return None

    def client_loop(self) -> None:
        with httpx.Client(base_url=self.serve.base, timeout=30) as c:
            while not self.stop.is_set():
                with self.lock:
                    if not self.pending:
                        return
                    full = len(self.active) >= self.a.backlog
                    if full and self.burst > 0:
                        self.burst -= 1
                        full = False
                    item = None if full else self.pending.pop(0)
                if item is None:
                    time.sleep(0.05)
                    continue
                spec, body = item
                if spec.get("invalid"):
                    resp = self.post(c, body)
                    with self.lock:
                        self.stats.invalid_codes.append(
                            (spec["invalid"], resp.status_code if resp else None))
                    continue
                t = time.monotonic()
                resp = self.post(c, body)
                if resp is None or resp.status_code != 202:
                    with self.lock:
                        self.stats.submit_gave_up += 1
                    self.event("submit refused", idx=spec["idx"],
                               code=resp.status_code if resp else None,
                               text=(resp.text[:200] if resp is not None else ""))
                    continue
                job_id = resp.json()["job_id"]
                rec = JobRec(spec, body, job_id, time.monotonic())
                if spec["cancel"] is not None and spec["cancel"]["when"] == "queued":
                    rec.cancel_due = t + spec["cancel"]["after_s"]
                with self.lock:
                    self.jobs[job_id] = rec
                    self.active.add(job_id)

    # -------------------------------------------------------------- poll
    def poll_loop(self) -> None:
        with httpx.Client(base_url=self.serve.base, timeout=10) as c:
            while not self.stop.is_set():
                with self.lock:
                    ids = list(self.active)
                    if not ids and self.submitting_done.is_set():
                        return
                t_sweep = time.monotonic()
                for job_id in ids:
                    if self.stop.is_set():
                        return
                    rec = self.jobs[job_id]
                    if rec.cancel_due is not None and rec.cancel_sent_at is None \
                            and time.monotonic() >= rec.cancel_due:
                        self.cancel(c, rec)
                    self.poll_one(c, rec)
                time.sleep(max(0.0, self.a.poll_s - (time.monotonic() - t_sweep)))

    def cancel(self, c: httpx.Client, rec: JobRec) -> None:
        try:
            resp = c.delete(f"/v1/jobs/{rec.job_id}")
        except httpx.TransportError:
            return  # tried again at the next sweep
        if resp.status_code >= 500:
            return
        rec.cancel_sent_at = time.monotonic()
        rec.cancel_answer = resp.json().get("status") if resp.status_code == 200 \
            else f"http {resp.status_code}"

    def poll_one(self, c: httpx.Client, rec: JobRec) -> None:
        try:
            resp = c.get(f"/v1/jobs/{rec.job_id}")
        except httpx.TransportError:
            with self.lock:
                self.stats.poll_errors += 1
            return
        if resp.status_code == 404:
            rec.not_found += 1
            return
        if resp.status_code != 200:
            with self.lock:
                self.stats.poll_5xx += 1
            return
        v = resp.json()
        st, att = v["status"], int(v.get("attempts", 0))
        if not rec.seen or rec.seen[-1][1:] != (st, att):
            rec.seen.append((self.now(), st, att))
        want = rec.spec["cancel"]
        if st == "running" and want is not None and rec.cancel_due is None:
            rec.cancel_due = time.monotonic() + want["after_s"]
        if st in TERMINAL:
            rec.terminal_at = time.monotonic()
            with self.lock:
                self.active.discard(rec.job_id)

    # -------------------------------------------------------------- faults
    def worker_map(self) -> tuple[set[int], dict[int, str]]:
        """(PIDs of registered workers, PID -> the job it is running), from Redis."""
        r = self.r()
        registered = set()
        for name in workers_alive(r):
            m = WORKER_PID.search(name)
            if m:
                registered.add(int(m.group(1)))
        busy: dict[int, str] = {}
        for raw in r.smembers("dttgf:running"):
            job_id = _text(raw)
            w = r.hget(f"dttgf:job:{job_id}", "worker")
            st = r.hget(f"dttgf:job:{job_id}", "status")
            m = WORKER_PID.search(_text(w)) if w else None
            if m and st == b"running":
                busy[int(m.group(1))] = job_id
        return registered, busy

    def kill_worker(self) -> None:
        pids = [p for p in self.serve.worker_pids() if pid_alive(p)]
        try:
            registered, busy = self.worker_map()
        except redis.RedisError:
            self.kill_skips["redis down"] += 1
            return
        up = [p for p in pids if p in registered]
        if not up:
            self.kill_skips["no worker up"] += 1
            return
        if self.a.kill_policy == "keep-one" and len(up) < 2:
            self.kill_skips["only one worker up"] += 1
            return
        running = [p for p in up if p in busy]
        victim = self.rng.choice(running or up)
        with contextlib.suppress(ProcessLookupError):
            os.kill(victim, signal.SIGKILL)
        k = {"t": self.now(), "pid": victim, "job": busy.get(victim)}
        self.worker_kills.append(k)
        self.event("SIGKILL worker", pid=victim, job=busy.get(victim))

    def kill_api(self) -> None:
        pid = self.serve.api_pid()
        if pid is None:
            self.event("API not found")
            return
        os.kill(pid, signal.SIGKILL)
        t = time.monotonic()
        self.api_kills += 1
        self.event("SIGKILL api", pid=pid)
        while time.monotonic() - t < 120 and not self.stop.is_set():
            with contextlib.suppress(httpx.HTTPError):
                if httpx.get(self.serve.base + "/healthz", timeout=2).status_code == 200:
                    break
            time.sleep(0.1)
        self.event("api back", down_s=round(time.monotonic() - t, 2),
                   pid=self.serve.api_pid())

    def restart_redis(self) -> None:
        t = time.monotonic()
        self.redis_restarts += 1
        if self.redis is not None:
            self.event("Redis SHUTDOWN")
            self.redis.shutdown()
            time.sleep(self.a.redis_down_s)
            load = self.redis.start()
            self.event("Redis started again", down_s=round(time.monotonic() - t, 2),
                       load_s=round(load, 2))
            return
        # Embedded: serve does not restart its Redis alone; restart the whole serve.
        self.event("SIGTERM serve (embedded Redis: the whole service restarts)")
        rc = self.serve.stop(signal.SIGTERM)
        time.sleep(self.a.redis_down_s)
        self.serve.start()
        ready = self.serve.wait_ready(timeout=self.a.ready_timeout, workers=1)
        self.keep_aof_history()
        self.event("serve started again", rc=rc, down_s=round(time.monotonic() - t, 2),
                   ready_s=round(ready, 2), redis=self.serve.redis_url())

    def fault_loop(self) -> None:
        try:
            self._faults()
        finally:
            self.faults_idle.set()
            # Processes started here (Redis, serve) carry PR_SET_PDEATHSIG, which fires
            # when the *thread* that started them ends: park until everything is stopped.
            self.closed.wait()

    def _faults(self) -> None:
        next_kill = time.monotonic() + self.a.kill_every
        api_at = math.ceil(self.a.api_kill_at * self.n_valid)
        redis_at = math.ceil(self.a.redis_restart_at * self.n_valid)
        api_done = self.a.api_kill_at < 0
        redis_done = self.a.redis_restart_at < 0
        while not self.stop.is_set():
            n = self.accepted_count()
            if not api_done and n >= api_at:
                api_done = True
                self.while_submitting()
                self.kill_api()
            if not redis_done and n >= redis_at:
                redis_done = True
                self.while_submitting()
                self.restart_redis()
                next_kill = time.monotonic() + self.a.kill_every
            if self.a.kill_every > 0 and time.monotonic() >= next_kill:
                next_kill += self.a.kill_every
                self.kill_worker()
            enough_kills = self.a.kill_every <= 0 or \
                len(self.worker_kills) >= self.a.min_worker_kills
            if api_done and redis_done and enough_kills:
                self.faults_done.set()
            if self.faults_done.is_set() and self.drained():
                return
            time.sleep(0.1)

    def while_submitting(self) -> None:
        """Let ``--fault-burst`` submissions past the backlog and wait (up to 10 s) until
        one is on the wire: the API kill and the Redis restart must hit submits too, not
        only polls."""
        with self.lock:
            self.burst = self.a.fault_burst
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not self.stop.is_set():
            with self.lock:
                if self.inflight > 0 or not self.pending:
                    return
            time.sleep(0.002)

    def drained(self) -> bool:
        with self.lock:
            return self.submitting_done.is_set() and not self.active

    # -------------------------------------------------------------- run
    def run(self) -> dict[str, Any]:
        specs: list[tuple[dict[str, Any], Any]] = []
        for i in range(self.n_valid):
            specs.append(make_job(self.rng, i, (self.a.min_sites, self.a.max_sites),
                                  (self.a.min_tl, self.a.max_tl), self.a.p_fleet,
                                  self.a.p_deterministic, self.a.p_cancel))
        bad = invalid_bodies(self.rng)[: self.a.invalid]
        for k, (what, body) in enumerate(bad):
            at = (k + 1) * len(specs) // (len(bad) + 1)
            specs.insert(at + k, ({"idx": -1 - k, "invalid": what}, body))
        self.pending = specs
        self.start()
        t_run = time.monotonic()
        deadline = t_run + self.a.deadline
        clients = [threading.Thread(target=self.client_loop, daemon=True)
                   for _ in range(self.a.clients)]
        poller = threading.Thread(target=self.poll_loop, daemon=True)
        faults = threading.Thread(target=self.fault_loop, daemon=True)
        for th in (*clients, poller, faults):
            th.start()
        while any(c.is_alive() for c in clients) and time.monotonic() < deadline:
            time.sleep(0.2)
        t_submitted = time.monotonic()
        self.submitting_done.set()
        self.event("submitting done", accepted=self.accepted_count())
        while time.monotonic() < deadline and (poller.is_alive()
                                                or not self.faults_idle.is_set()):
            time.sleep(0.2)
        timed_out = time.monotonic() >= deadline
        self.stop.set()
        self.faults_idle.wait(timeout=self.a.redis_down_s + self.a.ready_timeout)
        poller.join(timeout=30)
        t_drained = time.monotonic()
        self.event("drained" if not timed_out else "deadline reached",
                   active=len(self.active))
        # Let leases lapse and reapers act on anything still in flight, then look again.
        time.sleep(self.a.settle_s)
        self.final_pass()
        orphans = self.orphans()
        self.close()
        aof = analyse_aof(self.aof_dir())
        for job_id in orphans.get("ids", []):
            h = aof["jobs"].get(job_id, {})
            orphans.setdefault("history", {})[job_id] = {
                "enqueues": h.get("enqueues"), "events": h.get("events")}
        orphans["never_enqueued"] = sum(
            1 for j in orphans.get("ids", []) if not aof["jobs"].get(j, {}).get("enqueues"))
        return self.report(aof, orphans, t_run, t_submitted, t_drained, timed_out)

    # -------------------------------------------------------------- account
    def final_pass(self) -> None:
        with httpx.Client(base_url=self.serve.base, timeout=30) as c:
            for rec in self.jobs.values():
                for _ in range(20):
                    try:
                        resp = c.get(f"/v1/jobs/{rec.job_id}")
                    except httpx.TransportError:
                        time.sleep(0.5)
                        continue
                    if resp.status_code >= 500:
                        time.sleep(0.5)
                        continue
                    rec.final = resp.json() if resp.status_code == 200 else \
                        {"status": "http 404" if resp.status_code == 404 else
                         f"http {resp.status_code}", "detail": resp.text[:300]}
                    break
                if rec.final is None:
                    rec.final = {"status": "unreachable"}
                if rec.final.get("status") in ("succeeded", "cancelled"):
                    rec.check = self.check_result(c, rec)

    def check_result(self, c: httpx.Client, rec: JobRec) -> str:
        try:
            resp = c.get(f"/v1/jobs/{rec.job_id}/result")
        except httpx.TransportError as exc:
            return f"result unreachable: {exc}"
        if resp.status_code == 409:
            return "no result"
        if resp.status_code != 200:
            return f"result http {resp.status_code}"
        return verify(rec.body, resp.json())

    def orphans(self) -> dict[str, Any]:
        """Jobs in the jobs index that no client was told about (a submit whose answer
        a fault swallowed: the client retried and got another job)."""
        try:
            r = self.r()
            ids = [_text(x) for x in r.zrange("dttgf:jobs", 0, -1)]
            extra = [j for j in ids if j not in self.jobs]
            status = Counter(_text(r.hget(f"dttgf:job:{j}", "status") or b"gone")
                             for j in extra)
        except redis.RedisError as exc:
            return {"error": str(exc)}
        return {"count": len(extra), "by_status": dict(status), "ids": extra}

    def aof_dir(self) -> Path:
        if self.redis is not None:
            return self.redis.dir / "appendonlydir"
        return self.serve.data_dir / "redis" / "appendonlydir"

    def report(self, aof: dict[str, Any], orphans: dict[str, Any], t_run: float,
               t_submitted: float, t_drained: float, timed_out: bool) -> dict[str, Any]:
        per_job = aof["jobs"]
        rows = []
        cls: Counter = Counter()
        fail_types: Counter = Counter()
        attempts: Counter = Counter()
        lost, twice, wrong, reopened = [], [], [], []
        cancels: dict[str, Counter] = {w: Counter() for w in ("queued", "running")}
        for rec in self.jobs.values():
            f = rec.final or {}
            st = f.get("status", "?")
            att = int(f.get("attempts", 0) or 0)
            attempts[att] += 1
            hist = per_job.get(rec.job_id, {})
            if rec.spec["cancel"] is not None:
                cc = cancels[rec.spec["cancel"]["when"]]
                cc["requested"] += 1
                cc["sent"] += rec.cancel_sent_at is not None
                cc[st] += 1
                cc["with a verified result"] += rec.check == "ok"
            if st == "succeeded":
                c = "succeeded, result verified" if rec.check == "ok" else \
                    "succeeded, result WRONG"
                if rec.check != "ok":
                    wrong.append({"job_id": rec.job_id, "check": rec.check})
            elif st == "failed":
                err = f.get("error") or {}
                if err.get("message"):
                    c = "failed with a reason"
                    fail_types[err.get("type", "?")] += 1
                else:
                    c = "failed WITHOUT a reason"
            elif st == "cancelled":
                c = "cancelled (requested)" if rec.spec["cancel"] is not None \
                    else "cancelled WITHOUT a request"
                if rec.check not in ("ok", "no result"):
                    wrong.append({"job_id": rec.job_id, "check": rec.check})
            else:
                c = "LOST"
                lost.append({"job_id": rec.job_id, "final": f, "seen": rec.seen,
                             "spec": rec.spec, "history": hist.get("events", [])})
            cls[c] += 1
            if hist.get("result_writes", 0) >= 2:
                twice.append({"job_id": rec.job_id, "history": hist.get("events", []),
                              "seen": rec.seen})
            # A terminal state that changed: the poller's first terminal status is not
            # the final one, or the AOF shows a run starting after a terminal write.
            first = next((s for _, s, _ in rec.seen if s in TERMINAL), None)
            statuses = [e["status"] for e in hist.get("events", []) if e["status"]]
            ran_after = any(s == "running" and any(x in TERMINAL for x in statuses[:k])
                            for k, s in enumerate(statuses))
            if (first is not None and first != st) or ran_after:
                reopened.append({"job_id": rec.job_id, "seen": rec.seen, "final": st,
                                 "history": hist.get("events", [])})
            rows.append({"job_id": rec.job_id, **{k: rec.spec[k] for k in (
                "idx", "n", "kind", "ids", "time_limit_s", "deterministic",
                "cancel")}, "fleet": bool(rec.spec["fleet"]), "status": st,
                "attempts": att, "error": (f.get("error") or {}).get("type"),
                "check": rec.check, "starts": hist.get("starts"),
                "result_writes": hist.get("result_writes"),
                "cancel_answer": rec.cancel_answer, "seen": rec.seen})
        log = self.serve.log_text()
        restarts = re.findall(r"dttgf: (\S+) exited \((-?\d+)\) after (\d+) s; "
                              r"restarting in (\d+) s", log)
        inv = self.stats.invalid_codes
        out = {
            "benchmark": "soak", "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
            "commit": git_commit(), "machine": machine(),
            "command": " ".join(["python", "-m", "benchmarks.soak", *sys.argv[1:]]),
            "args": vars(self.a),
            "accepted": len(self.jobs), "classes": dict(cls),
            "failed_by_type": dict(fail_types),
            "lost": len(lost), "ran_twice_to_completion": len(twice),
            "terminal_state_changed": len(reopened),
            "attempts": {str(k): v for k, v in sorted(attempts.items())},
            "cancel": {w: dict(c) for w, c in cancels.items()},
            "invalid": {"sent": len(inv), "answered_4xx": sum(
                1 for _, c in inv if c is not None and 400 <= c < 500),
                "codes": [[w, c] for w, c in inv]},
            "submits_given_up": self.stats.submit_gave_up,
            "orphans": orphans,
            "faults": {"worker_kills": len(self.worker_kills),
                       "worker_kills_hit_a_job": sum(1 for k in self.worker_kills
                                                     if k["job"]),
                       "worker_kill_skips": dict(self.kill_skips),
                       "api_kills": self.api_kills, "redis_restarts": self.redis_restarts,
                       "redis_restart": "redis-server SHUTDOWN + start (external)"
                       if self.redis else "SIGTERM + start of dttgf serve (embedded)"},
            "client": {"connection_errors_retried": self.stats.conn_errors,
                       "http_5xx_retried": dict(self.stats.http_5xx),
                       "poll_connection_errors": self.stats.poll_errors,
                       "poll_5xx": self.stats.poll_5xx},
            "serve": {"restarts": len(restarts),
                      "restarts_by_child": dict(Counter(c for c, *_ in restarts)),
                      "max_restart_wait_s": max((int(w) for *_, w in restarts), default=0),
                      "reaper_retries": len(re.findall(r"lost its worker; retrying", log)),
                      "reaper_gave_up": len(re.findall(r"died \d+ times", log)),
                      # Jobs a worker took off the queue and died before starting.
                      "reaper_redeliveries": len(re.findall(
                          r"taken off its queue by a worker that died", log)),
                      "skipped_not_queued": len(re.findall(r"; not running it", log)),
                      "job_tracebacks": len(re.findall(r"dttgf.worker job \S+ failed", log)),
                      "starts": self.serve.starts},
            "aof": {k: v for k, v in aof.items() if k != "jobs"},
            "wall_s": {"total": round(time.monotonic() - t_run, 1),
                       "submitting": round(t_submitted - t_run, 1),
                       "to_drained": round(t_drained - t_run, 1)},
            "timed_out": timed_out,
            "details": {"lost": lost, "ran_twice": twice, "wrong_results": wrong,
                        "terminal_state_changed": reopened},
            "events": self.events, "worker_kills": self.worker_kills, "jobs": rows,
        }
        return out


# ----------------------------------------------------------------------------- checks
def verify(body: dict[str, Any], res: dict[str, Any]) -> str:
    """"ok", or what is wrong with ``res`` (a job result) for the request ``body``."""
    sites = body["sites"]
    n = len(sites)
    ids = [str(s["id"]) for s in sites] if "id" in sites[0] else [str(i) for i in range(n)]
    home = body.get("home", 0)
    home_id = str(home) if isinstance(home, str) else ids[int(home)]
    tour = [str(x) for x in res["tour"]]
    if len(tour) != n or sorted(tour) != sorted(ids):
        return f"tour is not a permutation of the {n} sites (len {len(tour)})"
    if tour[0] != home_id:
        return f"tour starts at {tour[0]}, not home {home_id}"
    if sorted(res["tour_indices"]) != list(range(n)):
        return "tour_indices is not a permutation"
    if not (isinstance(res["length_m"], int | float) and math.isfinite(res["length_m"])
            and res["length_m"] > 0):
        return f"length_m {res['length_m']}"
    routes = res.get("routes") or []
    if not routes:
        return "no routes"
    seen: Counter = Counter()
    veh = (body.get("vehicles") or [None])[0]
    for k, r in enumerate(routes):
        s = [str(x) for x in r["sites"]]
        way = s[1:] if r["closed"] or r["open_path"] else s[1:-1]
        seen.update(way)
        if s[0] != home_id:
            return f"route {k} starts at {s[0]}, not home"
        if veh is not None:
            if veh.get("max_sites") is not None and len(way) > veh["max_sites"]:
                return f"route {k} has {len(way)} waypoints > max_sites {veh['max_sites']}"
            lim = veh.get("max_distance_m")
            if lim is not None and r["length_m"] > lim * (1 + 1e-6) + 1e-6:
                return f"route {k} is {r['length_m']:.1f} m > max_distance_m {lim}"
    if veh is None and len(routes) != 1:
        return f"{len(routes)} routes without vehicles"
    for sid in ids:
        want = (0, 1) if sid == home_id else (1,)
        if seen[sid] not in want:
            return f"site {sid} is a waypoint {seen[sid]} times"
    if sum(seen.values()) - seen[home_id] != n - 1:
        return "routes visit unknown sites"
    return "ok"


# ----------------------------------------------------------------------------- AOF
def resp_commands(data: bytes) -> Iterator[list[bytes]]:
    """The commands of an append-only file (RESP arrays); stops at a truncated tail."""
    i, n = 0, len(data)
    while i < n:
        c = data[i]
        if c == 0x23:  # '#': an annotation line
            j = data.find(b"\n", i)
            if j < 0:
                return
            i = j + 1
            continue
        if c != 0x2A:  # '*'
            raise ValueError(f"unexpected byte {data[i:i + 1]!r} at {i} of the AOF")
        j = data.find(b"\r\n", i)
        if j < 0:
            return
        count = int(data[i + 1:j])
        i = j + 2
        args = []
        for _ in range(count):
            j = data.find(b"\r\n", i)
            if j < 0 or data[i] != 0x24:  # '$'
                return
            ln = int(data[i + 1:j])
            i = j + 2
            if i + ln + 2 > n:
                return
            args.append(data[i:i + ln])
            i += ln + 2
        yield args


def aof_files(d: Path) -> tuple[list[Path], list[str]]:
    """The AOF files of a Redis 7 ``appendonlydir`` in load order, and notes."""
    manifests = sorted(d.glob("*.manifest"))
    notes: list[str] = []
    if not manifests:
        return [], [f"no AOF manifest in {d}"]
    files: list[tuple[int, int, Path]] = []
    for line in manifests[0].read_text().splitlines():
        kv = line.split()
        meta = dict(zip(kv[::2], kv[1::2], strict=False))
        name, kind, seq = meta.get("file"), meta.get("type"), int(meta.get("seq", 0))
        if not name:
            continue
        p = d / name
        if kind == "b":
            if seq != 1 or (p.exists() and p.stat().st_size > 4096):
                notes.append(f"base {name} is a rewrite: the history before it is gone")
            if name.endswith(".aof"):
                files.append((0, seq, p))
        elif kind == "i":
            files.append((1, seq, p))
    return [p for _, _, p in sorted(files)], notes


def analyse_aof(d: Path) -> dict[str, Any]:
    """Per job: every write of its hash that set a status or a result, in order."""
    files, notes = aof_files(d)
    jobs: dict[str, dict[str, Any]] = {}
    enqueues: Counter = Counter()  # RQ jobs pushed onto a queue, per dttgf job
    n_cmds = 0
    size = 0
    for p in files:
        data = p.read_bytes()
        size += len(data)
        for args in resp_commands(data):
            n_cmds += 1
            cmd = args[0].upper()
            if cmd in (b"RPUSH", b"LPUSH") and args[1].startswith(b"rq:queue:"):
                for v in args[2:]:
                    enqueues[v.decode().split("-retry")[0]] += 1
                continue
            if cmd not in (b"HSET", b"HMSET") or len(args) < 4 \
                    or not JOB_HASH.match(args[1]):
                continue
            f = {args[k]: args[k + 1] for k in range(2, len(args) - 1, 2)}
            if b"status" not in f and b"result" not in f:
                continue
            job_id = args[1].decode()[len("dttgf:job:"):]
            j = jobs.setdefault(job_id, {"events": [], "starts": 0, "result_writes": 0,
                                         "terminal_writes": 0, "retries": 0})
            ev: dict[str, Any] = {"status": f.get(b"status", b"").decode() or None}
            if b"attempts" in f:
                ev["attempts"] = int(f[b"attempts"])
            if b"worker" in f:
                ev["worker"] = f[b"worker"].decode()
            if b"result" in f:
                ev["result"] = True
                j["result_writes"] += 1
            if b"error" in f:
                with contextlib.suppress(ValueError):
                    ev["error"] = json.loads(f[b"error"]).get("type")
            if b"lost_worker" in f:
                ev["retry_of"] = f[b"lost_worker"].decode()
                j["retries"] += 1
            j["starts"] += ev["status"] == "running"
            j["terminal_writes"] += ev["status"] in TERMINAL
            j["events"].append(ev)
    for job_id, j in jobs.items():
        j["enqueues"] = enqueues.get(job_id, 0)
    return {"dir": str(d), "files": [p.name for p in files], "bytes": size,
            "commands": n_cmds, "notes": notes, "jobs": jobs,
            "jobs_with_two_results": sum(1 for j in jobs.values()
                                         if j["result_writes"] >= 2),
            "jobs_with_two_terminal_writes": sum(1 for j in jobs.values()
                                                 if j["terminal_writes"] >= 2),
            "starts": dict(Counter(j["starts"] for j in jobs.values())),
            "never_enqueued": sum(1 for j in jobs.values() if not j["enqueues"])}


# ----------------------------------------------------------------------------- report
def git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                             capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "app", "workers",
                                "dttgf_core"], cwd=ROOT, capture_output=True, text=True,
                               check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "?"
    return out + ("-dirty" if dirty else "")


def machine() -> str:
    return f"{platform.node()}: {os.cpu_count()} cores, {platform.platform()}, " \
           f"Python {platform.python_version()}"


def table(rep: dict[str, Any]) -> str:
    f = rep["faults"]
    rows: list[tuple[str, Any]] = [
        ("jobs accepted (202)", rep["accepted"]),
    ]
    for k in ("succeeded, result verified", "succeeded, result WRONG", "failed with a reason",
              "failed WITHOUT a reason", "cancelled (requested)", "cancelled WITHOUT a request",
              "LOST"):
        if rep["classes"].get(k) or k in ("succeeded, result verified",
                                          "failed with a reason", "cancelled (requested)"):
            rows.append((k, rep["classes"].get(k, 0)))
    rows += [
        ("failed, by error type", ", ".join(f"{k} {v}" for k, v in
                                           sorted(rep["failed_by_type"].items())) or "-"),
        ("**lost** (404 or not terminal at the end; must be 0)", rep["lost"]),
        ("**ran twice to completion** (two results written; must be 0)",
         rep["ran_twice_to_completion"]),
        ("terminal state seen to change", rep["terminal_state_changed"]),
        ("attempts (runs started) per job", ", ".join(
            f"{k}: {v}" for k, v in rep["attempts"].items())),
        *((f"cancel requests, {w}", ", ".join(f"{k} {v}" for k, v in c.items()) or "-")
          for w, c in rep["cancel"].items()),
        ("invalid requests answered 4xx", f"{rep['invalid']['answered_4xx']} of "
                                          f"{rep['invalid']['sent']}"),
        ("submits given up", rep["submits_given_up"]),
        ("orphans: jobs created, never acknowledged (of them never enqueued)",
         f"{rep['orphans'].get('count')} {rep['orphans'].get('by_status', '')} "
         f"({rep['orphans'].get('never_enqueued')})"),
        ("worker SIGKILLs (running a job)", f"{f['worker_kills']} "
                                            f"({f['worker_kills_hit_a_job']})"),
        ("worker kills skipped", ", ".join(f"{k}: {v}" for k, v in
                                          f["worker_kill_skips"].items()) or "-"),
        ("API SIGKILLs", f["api_kills"]),
        ("Redis restarts", f"{f['redis_restarts']} ({f['redis_restart']})"),
        ("client retries: connection errors / 5xx",
         f"{rep['client']['connection_errors_retried']} / "
         f"{sum(rep['client']['http_5xx_retried'].values())}"),
        ("serve restarts of children (max wait s)",
         f"{rep['serve']['restarts']} {rep['serve']['restarts_by_child']} "
         f"({rep['serve']['max_restart_wait_s']})"),
        ("reaper retries / gave up / redelivered (dequeued, never started)",
         f"{rep['serve']['reaper_retries']} / {rep['serve']['reaper_gave_up']} / "
         f"{rep['serve'].get('reaper_redeliveries', 0)}"),
        ("wall s: total / submitting / drained", f"{rep['wall_s']['total']} / "
         f"{rep['wall_s']['submitting']} / {rep['wall_s']['to_drained']}"),
    ]
    lines = ["| measure | result |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", type=int, default=1000, help="valid jobs to submit")
    ap.add_argument("--mode", choices=("external", "embedded"), default="external")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--clients", type=int, default=4)
    ap.add_argument("--backlog", type=int, default=24,
                    help="at most this many accepted jobs not finished at a time")
    ap.add_argument("--min-sites", type=int, default=20)
    ap.add_argument("--max-sites", type=int, default=500)
    ap.add_argument("--min-tl", type=float, default=0.2)
    ap.add_argument("--max-tl", type=float, default=1.0)
    ap.add_argument("--p-fleet", type=float, default=0.25)
    ap.add_argument("--p-deterministic", type=float, default=0.15)
    ap.add_argument("--p-cancel", type=float, default=0.05)
    ap.add_argument("--invalid", type=int, default=8, help="invalid requests (at most 8)")
    ap.add_argument("--kill-every", type=float, default=10.0,
                    help="seconds between worker SIGKILLs (0: none)")
    ap.add_argument("--kill-policy", choices=("keep-one", "always"), default="keep-one")
    ap.add_argument("--min-worker-kills", type=int, default=1,
                    help="go on until at least this many worker kills happened")
    ap.add_argument("--api-kill-at", type=float, default=0.3,
                    help="SIGKILL the API once this fraction of the jobs is accepted "
                    "(negative: never)")
    ap.add_argument("--redis-restart-at", type=float, default=0.6,
                    help="restart Redis once this fraction is accepted (negative: never)")
    ap.add_argument("--redis-down-s", type=float, default=8.0,
                    help="seconds Redis (or serve) stays down; 8 > the 6 s lease")
    ap.add_argument("--fault-burst", type=int, default=8,
                    help="submissions let past the backlog just before the API kill and "
                    "the Redis restart, so that those land on submits in flight")
    ap.add_argument("--poll-s", type=float, default=0.5)
    ap.add_argument("--submit-timeout", type=float, default=180.0)
    ap.add_argument("--deadline", type=float, default=5400.0,
                    help="seconds for the whole run after ready")
    ap.add_argument("--ready-timeout", type=float, default=900.0)
    ap.add_argument("--settle-s", type=float, default=15.0,
                    help="wait after the last job finished before the final look")
    ap.add_argument("--env", action="append", default=[], metavar="DTTGF_X=V",
                    help="extra environment for serve (repeatable)")
    ap.add_argument("--seed", type=int, default=18)
    ap.add_argument("--out", type=Path, default=None, help="write the JSON report here")
    ap.add_argument("--keep", action="store_true", help="keep the temp directory")
    args = ap.parse_args(argv)

    soak = Soak(args)
    print(f"soak: temp dir {soak.tmp}", flush=True)

    def _term(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _term)
    rep: dict[str, Any] | None = None
    try:
        rep = soak.run()
    finally:
        soak.stop.set()
        with contextlib.suppress(Exception):
            soak.serve.stop()
        if soak.redis is not None:
            with contextlib.suppress(Exception):
                soak.redis.shutdown(timeout=20)
            soak.redis.kill()
        if rep is not None:
            rep["temp_dir"] = str(soak.tmp) if args.keep else None
        soak.closed.set()
        if not args.keep:
            shutil.rmtree(soak.tmp, ignore_errors=True)
    print(table(rep))
    if args.out:
        args.out.write_text(json.dumps(rep, indent=1, default=str))
        print(f"soak: wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
