"""Flood cases (issue 18) against a real ``dttgf serve``: does each limit answer (413,
503 + Retry-After, RESOURCE_EXHAUSTED) with the memory of the API and gRPC processes
bounded, while the health checks keep answering?

    python -m benchmarks.flood [--cases a,b,c,d,e] [--out flood.json]

It starts ``dttgf serve --workers 2`` (embedded Redis in a temp ``--data-dir``, free
ports) and a probe process that asks ``/healthz``, ``/readyz`` and ``grpc.health.v1``
every ``--probe-s`` seconds (each with a ``--probe-timeout``), then runs the cases one
after the other:

* ``a``: one ``POST /v1/jobs`` body of ``--a-sites`` (1.86M) sites just under the body limit
  (``DTTGF_MAX_BODY_BYTES``, 32 MiB; ``a-over``: one byte over it, announced by
  Content-Length);
* ``b``: one gRPC ``SubmitJob`` of ``--b-mb`` (52) MB of sites;
* ``c``: ``--c-jobs`` (60) jobs of ``--c-sites`` (100,000) sites at time_limit_s 3600 from
  4 client threads (a queue cap would answer 503 + Retry-After); every accepted job is
  cancelled afterwards and waited for;
* ``d``: ``--d-calls`` (45) concurrent ``POST /v1/solve`` (200 sites, 1 s each);
* ``e``: ``--e-streams`` (40) open gRPC ``WatchJob`` streams on a long job, then
  ``GetJob``, ``ListSolvers`` and a health check, each with a 10 s deadline.

For each case: the status codes seen, the peak memory of the API and gRPC processes
(sampled VmRSS, and VmHWM when the case raised it), the workers' and Redis's peak, and
the probes' worst latency and failures during the case. Missing limits are findings,
not errors: every case runs to its end. Prints a table, writes JSON (``--out``), stops
every process and removes the temp directory.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import grpc
import httpx
import numpy as np
import redis
from grpc_health.v1 import health_pb2, health_pb2_grpc

from app.grpc.gen.dttgf.v1 import route_planner_pb2 as pb
from app.grpc.gen.dttgf.v1 import route_planner_pb2_grpc as pb_grpc
from benchmarks.serve_harness import ROOT, Serve, proc_mem_kib, redis_memory
from benchmarks.soak import git_commit, machine

MIB = 1024 * 1024
BODY_LIMIT = 32 * MIB  # app.core.config.Settings.max_body_bytes
GRPC_LIMIT = 64 * MIB  # Settings.grpc_max_message_bytes


# ----------------------------------------------------------------------------- probes
def probe_main(base: str, grpc_port: int, out: Path, every: float, timeout: float) -> int:
    """The probe process: one JSON line per probe until it is terminated."""
    ch = grpc.insecure_channel(f"127.0.0.1:{grpc_port}")
    hstub = health_pb2_grpc.HealthStub(ch)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with open(out, "a") as f, httpx.Client(base_url=base, timeout=timeout) as c:
        while not stop.is_set():
            t_next = time.monotonic() + every
            for name in ("/healthz", "/readyz", "grpc"):
                t0 = time.time()
                t = time.perf_counter()
                detail = None
                try:
                    if name == "grpc":
                        r = hstub.Check(health_pb2.HealthCheckRequest(service=""),
                                        timeout=timeout)
                        code = health_pb2.HealthCheckResponse.ServingStatus.Name(r.status)
                        ok = r.status == health_pb2.HealthCheckResponse.SERVING
                    else:
                        resp = c.get(name)
                        code, ok = str(resp.status_code), resp.status_code == 200
                        if not ok:
                            # Why it was not ready (the problem's detail), not just that.
                            detail = resp.text[:300]
                except grpc.RpcError as exc:
                    code, ok = exc.code().name, False
                except httpx.HTTPError as exc:
                    code, ok = type(exc).__name__, False
                line = {"t": t0, "probe": name, "ok": ok, "code": code,
                        "ms": round(1e3 * (time.perf_counter() - t), 1)}
                if detail is not None:
                    line["detail"] = detail
                f.write(json.dumps(line) + "\n")
                f.flush()
            stop.wait(max(0.0, t_next - time.monotonic()))
    ch.close()
    return 0


def probe_stats(path: Path, t0: float, t1: float) -> dict[str, Any]:
    out: dict[str, Any] = {}
    rows = []
    with contextlib.suppress(OSError):
        for line in path.read_text().splitlines():
            with contextlib.suppress(ValueError):
                rows.append(json.loads(line))
    for name in ("/healthz", "/readyz", "grpc"):
        sel = [r for r in rows if r["probe"] == name and t0 <= r["t"] <= t1]
        out[name] = {"n": len(sel), "max_ms": max((r["ms"] for r in sel), default=None),
                     "p50_ms": float(np.median([r["ms"] for r in sel])) if sel else None,
                     "failed": sum(1 for r in sel if not r["ok"]),
                     "codes": dict(Counter(r["code"] for r in sel if not r["ok"]))}
    return out


# ----------------------------------------------------------------------------- memory
class Sampler(threading.Thread):
    """Samples VmRSS of the API, gRPC and worker processes (every 50 ms) and Redis's
    used memory (every 0.5 s); peaks since the last reset."""

    def __init__(self, serve: Serve) -> None:
        super().__init__(daemon=True)
        self.serve = serve
        self.stop_event = threading.Event()
        self.lock = threading.Lock()
        self.pids: dict[str, list[int]] = {}
        self.reset()

    def reset(self) -> None:
        with self.lock:
            self.peak: dict[str, int] = Counter()
            self.redis_peak = 0
            self.pids_seen: dict[str, set[int]] = {"api": set(), "grpc": set(),
                                                   "workers": set()}

    def resolve(self) -> None:
        api, g = self.serve.api_pid(), self.serve.grpc_pid()
        self.pids = {"api": [api] if api else [], "grpc": [g] if g else [],
                     "workers": self.serve.worker_pids()}

    def run(self) -> None:
        last_resolve = last_redis = 0.0
        while not self.stop_event.is_set():
            now = time.monotonic()
            if now - last_resolve > 1.0:
                self.resolve()
                last_resolve = now
            for role, pids in self.pids.items():
                for pid in pids:
                    m = proc_mem_kib(pid)
                    if m is None:
                        continue
                    with self.lock:
                        self.pids_seen[role].add(pid)
                        key = role if role != "workers" else "worker"
                        self.peak[key] = max(self.peak[key], m[0])
            if now - last_redis > 0.5:
                last_redis = now
                with contextlib.suppress(RuntimeError):
                    mem = redis_memory(self.serve.redis_url())
                    with self.lock:
                        self.redis_peak = max(self.redis_peak, mem.get("used_memory", 0))
            self.stop_event.wait(0.05)


def hwm_kib(pid: int | None) -> int | None:
    m = proc_mem_kib(pid) if pid else None
    return m[1] if m else None


# ----------------------------------------------------------------------------- bodies
def big_body(n: int, target: int) -> bytes:
    """A JSON job body of ``n`` planar sites with integer coordinates, padded with
    whitespace to ``target`` bytes when shorter (a body as large as the limit lets
    through)."""
    items = ",".join([f'{{"x":{i % 1000},"y":{(i // 1000) % 1000}}}' for i in range(n)])
    body = ('{"time_limit_s":1,"sites":[' + items + "]}").encode()
    if len(body) < target:
        body += b" " * (target - len(body))
    return body


def sites_json(n: int, seed: int) -> list[dict[str, float]]:
    pts = np.random.default_rng(seed).random((n, 2)) * 10_000
    return [{"x": round(float(x), 2), "y": round(float(y), 2)} for x, y in pts]


def grpc_submit_bytes(megabytes: float) -> tuple[bytes, int]:
    """A serialized PlanRequest of about ``megabytes`` MB of sites: chunks of sites
    serialized apart and concatenated (protobuf appends repeated fields)."""
    rng = np.random.default_rng(7)
    chunk_n = 100_000
    pts = rng.random((chunk_n, 2)) * 10_000
    chunk = pb.PlanRequest(sites=[pb.Site(x=float(x), y=float(y)) for x, y in pts])
    raw = chunk.SerializeToString()
    reps = max(1, math.ceil(megabytes * 1e6 / len(raw)))
    head = pb.PlanRequest(time_limit_s=1.0).SerializeToString()
    return head + raw * reps, chunk_n * reps


# ----------------------------------------------------------------------------- flood
class Flood:
    def __init__(self, a: argparse.Namespace) -> None:
        self.a = a
        self.tmp = Path(tempfile.mkdtemp(prefix="dttgf-flood-"))
        self.serve = Serve(self.tmp / "data", self.tmp / "serve.log", workers=a.workers)
        self.probe: subprocess.Popen | None = None
        self.probe_path = self.tmp / "probes.jsonl"
        self.sampler: Sampler | None = None
        self.results: list[dict[str, Any]] = []
        self.channel: grpc.Channel | None = None

    def start(self) -> None:
        self.serve.start()
        ready = self.serve.wait_ready(timeout=self.a.ready_timeout)
        print(f"flood: serve ready in {ready:.0f} s at {self.serve.base}, gRPC "
              f":{self.serve.grpc_port}", flush=True)
        self.probe = subprocess.Popen(
            [sys.executable, "-m", "benchmarks.flood", "--probe", self.serve.base,
             str(self.serve.grpc_port), str(self.probe_path), str(self.a.probe_s),
             str(self.a.probe_timeout)], cwd=ROOT, env=self.serve.env)
        self.sampler = Sampler(self.serve)
        self.sampler.start()
        opts = [("grpc.max_send_message_length", -1), ("grpc.max_receive_message_length", -1)]
        self.channel = grpc.insecure_channel(f"127.0.0.1:{self.serve.grpc_port}", options=opts)
        grpc.channel_ready_future(self.channel).result(timeout=30)
        time.sleep(2 * self.a.probe_s + 0.5)

    def stub(self) -> pb_grpc.RoutePlannerStub:
        assert self.channel is not None
        return pb_grpc.RoutePlannerStub(self.channel)

    def close(self) -> None:
        if self.sampler is not None:
            self.sampler.stop_event.set()
        if self.channel is not None:
            self.channel.close()
        if self.probe is not None and self.probe.poll() is None:
            self.probe.terminate()
            try:
                self.probe.wait(timeout=15)
            except subprocess.TimeoutExpired:
                self.probe.kill()
                self.probe.wait()
        self.serve.stop()

    # -------------------------------------------------------------- one case
    def case(self, name: str, what: str, fn: Callable[[], dict[str, Any]]) -> None:
        assert self.sampler is not None
        self.sampler.resolve()
        api0, grpc0 = self.serve.api_pid(), self.serve.grpc_pid()
        hwm0 = {"api": hwm_kib(api0), "grpc": hwm_kib(grpc0)}
        rss0 = {"api": (proc_mem_kib(api0) or (0, 0))[0] if api0 else None,
                "grpc": (proc_mem_kib(grpc0) or (0, 0))[0] if grpc0 else None}
        self.sampler.reset()
        print(f"flood: case {name}: {what}", flush=True)
        t0 = time.time()
        t = time.perf_counter()
        try:
            out = fn()
        except Exception as exc:  # a case that breaks is a finding, not the end
            out = {"error": f"{type(exc).__name__}: {exc}"}
        wall = time.perf_counter() - t
        time.sleep(self.a.probe_s + 0.5)
        t1 = time.time()
        api1, grpc1 = self.serve.api_pid(), self.serve.grpc_pid()
        with self.sampler.lock:
            peak = dict(self.sampler.peak)
            redis_peak = self.sampler.redis_peak
            seen = {k: sorted(v) for k, v in self.sampler.pids_seen.items()}
        mem: dict[str, Any] = {}
        for role, pid0, pid1 in (("api", api0, api1), ("grpc", grpc0, grpc1)):
            hwm1 = hwm_kib(pid1) if pid1 == pid0 else None
            before = hwm0[role]
            exact = hwm1 is not None and before is not None and hwm1 > before
            mem[role] = {"before_mib": round((rss0[role] or 0) / 1024, 1),
                         "peak_mib": round((hwm1 if exact and hwm1 else
                                            peak.get(role, 0)) / 1024, 1),
                         "peak_from": "VmHWM" if exact else "sampled VmRSS",
                         "restarted": pid0 != pid1 or len(seen.get(role, [])) > 1}
        mem["worker_peak_mib"] = round(peak.get("worker", 0) / 1024, 1)
        mem["redis_used_peak_mib"] = round(redis_peak / MIB, 1)
        row = {"case": name, "what": what, "wall_s": round(wall, 2), **out, "memory": mem,
               "probes": probe_stats(self.probe_path, t0, t1)}
        self.results.append(row)
        print(f"flood: case {name} done in {wall:.1f} s: "
              + json.dumps({k: v for k, v in row.items() if k not in ("what",)},
                           default=str)[:1500], flush=True)

    # -------------------------------------------------------------- the cases
    def case_a(self) -> dict[str, Any]:
        body = big_body(self.a.a_sites, self.a.a_bytes)
        with httpx.Client(base_url=self.serve.base, timeout=600) as c:
            t = time.perf_counter()
            r = c.post("/v1/jobs", content=body, headers={"content-type": "application/json"})
            return {"sent": f"{len(body) / 1e6:.1f} MB, {self.a.a_sites} sites",
                    "codes": {str(r.status_code): 1},
                    "answer_s": round(time.perf_counter() - t, 2),
                    "detail": r.text[:200]}

    def case_a_over(self) -> dict[str, Any]:
        body = b'{"sites":[' + b" " * (BODY_LIMIT + 1 - 12) + b"]}"
        with httpx.Client(base_url=self.serve.base, timeout=600) as c:
            t = time.perf_counter()
            try:
                r = c.post("/v1/jobs", content=body,
                           headers={"content-type": "application/json"})
                code, detail = str(r.status_code), r.text[:200]
            except httpx.HTTPError as exc:  # the server may answer and close mid-upload
                code, detail = type(exc).__name__, str(exc)[:200]
            return {"sent": f"{len(body) / 1e6:.1f} MB", "codes": {code: 1},
                    "answer_s": round(time.perf_counter() - t, 2), "detail": detail}

    def case_b(self) -> dict[str, Any]:
        raw, n = grpc_submit_bytes(self.a.b_mb)
        assert self.channel is not None
        call = self.channel.unary_unary("/dttgf.v1.RoutePlanner/SubmitJob",
                                        request_serializer=None,
                                        response_deserializer=pb.Job.FromString)
        t = time.perf_counter()
        try:
            job = call(raw, timeout=600)
            code, detail = "OK", f"accepted as {job.job_id}"
            with contextlib.suppress(grpc.RpcError):
                self.stub().CancelJob(pb.JobRef(job_id=job.job_id), timeout=30)
        except grpc.RpcError as exc:
            code, detail = exc.code().name, (exc.details() or "")[:200]
        return {"sent": f"{len(raw) / 1e6:.1f} MB, {n} sites", "codes": {code: 1},
                "answer_s": round(time.perf_counter() - t, 2), "detail": detail}

    def case_c(self) -> dict[str, Any]:
        n, jobs = self.a.c_sites, self.a.c_jobs
        codes: Counter = Counter()
        retry_after: Counter = Counter()
        accepted: list[str] = []
        lock = threading.Lock()

        def one(k: int) -> None:
            body = {"sites": sites_json(n, 1000 + k), "time_limit_s": 3600}
            with httpx.Client(base_url=self.serve.base, timeout=600) as c:
                try:
                    r = c.post("/v1/jobs", json=body)
                except httpx.HTTPError as exc:
                    with lock:
                        codes[type(exc).__name__] += 1
                    return
            with lock:
                codes[str(r.status_code)] += 1
                if "retry-after" in r.headers:
                    retry_after[r.headers["retry-after"]] += 1
                if r.status_code == 202:
                    accepted.append(r.json()["job_id"])

        t = time.perf_counter()
        with ThreadPoolExecutor(4) as ex:
            list(ex.map(one, range(jobs)))
        submit_s = time.perf_counter() - t
        # Read from Redis: /readyz may answer 503 here (see BENCHMARKS.md).
        r = redis.Redis.from_url(self.serve.redis_url(), socket_timeout=10)
        queue = {"queued": r.llen("rq:queue:dttgf"), "running": r.scard("dttgf:running")}
        with httpx.Client(base_url=self.serve.base, timeout=30) as c:
            # Cancel everything accepted, then wait for every one to be terminal.
            t_cancel = time.perf_counter()
            for j in accepted:
                with contextlib.suppress(httpx.HTTPError):
                    c.delete(f"/v1/jobs/{j}")
            left = set(accepted)
            deadline = time.monotonic() + self.a.c_cancel_wait
            while left and time.monotonic() < deadline:
                for j in list(left):
                    with contextlib.suppress(httpx.HTTPError, ValueError):
                        if c.get(f"/v1/jobs/{j}").json()["status"] in ("succeeded", "failed",
                                                                         "cancelled"):
                            left.discard(j)
                time.sleep(0.5)
            cancel_s = time.perf_counter() - t_cancel
        return {"sent": f"{jobs} x {n} sites, time_limit_s 3600",
                "codes": dict(codes), "retry_after": dict(retry_after),
                "submit_s": round(submit_s, 1),
                "queue_after_submit": queue,
                "cancel_to_all_terminal_s": round(cancel_s, 1),
                "not_terminal_after_cancel": len(left)}

    def case_d(self) -> dict[str, Any]:
        calls = self.a.d_calls
        codes: Counter = Counter()
        lat: list[float] = []
        lock = threading.Lock()

        def one(k: int) -> None:
            body = {"sites": sites_json(200, 5000 + k), "time_limit_s": 1}
            t = time.perf_counter()
            with httpx.Client(base_url=self.serve.base, timeout=600) as c:
                try:
                    r = c.post("/v1/solve", json=body)
                    code = str(r.status_code)
                except httpx.HTTPError as exc:
                    code = type(exc).__name__
            with lock:
                codes[code] += 1
                lat.append(time.perf_counter() - t)

        with ThreadPoolExecutor(calls) as ex:
            list(ex.map(one, range(calls)))
        return {"sent": f"{calls} concurrent POST /v1/solve (200 sites, 1 s)",
                "codes": dict(codes), "call_s_max": round(max(lat), 1),
                "call_s_p50": round(float(np.median(lat)), 1)}

    def case_e(self) -> dict[str, Any]:
        streams = self.a.e_streams
        with httpx.Client(base_url=self.serve.base, timeout=60) as c:
            job = c.post("/v1/jobs", json={"sites": sites_json(1000, 77),
                                           "time_limit_s": 600}).json()["job_id"]
        stub = self.stub()
        calls = []
        updates: Counter = Counter()
        ends: Counter = Counter()

        def drain(k: int, it: Any) -> None:
            try:
                for _ in it:
                    updates[k] += 1
                ends["completed"] += 1
            except grpc.RpcError as exc:
                ends[exc.code().name] += 1

        threads = []
        for k in range(streams):
            it = stub.WatchJob(pb.JobRef(job_id=job), timeout=900)
            calls.append(it)
            th = threading.Thread(target=drain, args=(k, it), daemon=True)
            th.start()
            threads.append(th)
        time.sleep(3)
        after: dict[str, Any] = {}
        hstub = health_pb2_grpc.HealthStub(self.channel)
        assert self.channel is not None
        for name, fn in (
                ("GetJob", lambda: stub.GetJob(pb.JobRef(job_id=job), timeout=10)),
                ("ListSolvers", lambda: stub.ListSolvers(pb.ListSolversRequest(), timeout=10)),
                ("Health", lambda: hstub.Check(health_pb2.HealthCheckRequest(), timeout=10))):
            t = time.perf_counter()
            try:
                fn()
                code = "OK"
            except grpc.RpcError as exc:
                code = exc.code().name
            after[name] = {"code": code, "ms": round(1e3 * (time.perf_counter() - t), 1)}
        streaming = sum(1 for k in range(streams) if updates[k] > 0)
        for it in calls:
            it.cancel()
        for th in threads:
            th.join(timeout=10)
        with httpx.Client(base_url=self.serve.base, timeout=30) as c:
            c.delete(f"/v1/jobs/{job}")
        codes = Counter(v["code"] for v in after.values())
        return {"sent": f"{streams} WatchJob streams, then GetJob/ListSolvers/Health",
                "codes": dict(codes), "after_streams": after,
                "streams_with_an_update": streaming, "stream_ends": dict(ends)}

    def run(self) -> dict[str, Any]:
        self.start()
        cases = {
            "a": ("POST /v1/jobs, a body just under 32 MiB of many sites", self.case_a),
            "a-over": ("POST /v1/jobs, a body 1 byte over 32 MiB", self.case_a_over),
            "b": ("gRPC SubmitJob of a large message", self.case_b),
            "c": ("many 100k-site jobs at time_limit_s 3600 (a queue cap?)", self.case_c),
            "d": ("concurrent POST /v1/solve", self.case_d),
            "e": ("open WatchJob streams, then other RPCs", self.case_e),
        }
        for name in self.a.cases.split(","):
            what, fn = cases[name]
            self.case(name, what, fn)
        return {"benchmark": "flood", "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
                "commit": git_commit(), "machine": machine(),
                "command": " ".join(["python", "-m", "benchmarks.flood", *sys.argv[1:]]),
                "args": vars(self.a), "cases": self.results}


def table(rep: dict[str, Any]) -> str:
    lines = ["| case | sent | answers | took s | API peak MiB (before) | gRPC peak MiB "
             "(before) | worker / Redis peak MiB | /healthz max ms (fails) | /readyz max ms "
             "(fails) | gRPC health max ms (fails) |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rep["cases"]:
        m, p = r["memory"], r["probes"]
        codes = ", ".join(f"{k} x{v}" for k, v in (r.get("codes") or {}).items()) \
            or r.get("error", "?")

        pr = {k: f"{x['max_ms']} ({x['failed']}/{x['n']})" for k, x in p.items()}
        mm = {k: f"{m[k]['peak_mib']} ({m[k]['before_mib']})"
              + (" restarted" if m[k]["restarted"] else "") for k in ("api", "grpc")}
        lines.append(f"| {r['case']} | {r.get('sent', '')} | {codes} | {r['wall_s']} | "
                     f"{mm['api']} | {mm['grpc']} | {m['worker_peak_mib']} / "
                     f"{m['redis_used_peak_mib']} | {pr['/healthz']} | {pr['/readyz']} | "
                     f"{pr['grpc']} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--probe":
        base, port, out, every, timeout = argv[1:6]
        return probe_main(base, int(port), Path(out), float(every), float(timeout))
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default="a,a-over,b,c,d,e")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--a-sites", type=int, default=1_860_000)
    ap.add_argument("--a-bytes", type=int, default=BODY_LIMIT - 64,
                    help="pad case a's body with whitespace to this size (0: no padding)")
    ap.add_argument("--b-mb", type=float, default=52.0)
    ap.add_argument("--c-jobs", type=int, default=60)
    ap.add_argument("--c-sites", type=int, default=100_000)
    ap.add_argument("--c-cancel-wait", type=float, default=300.0,
                    help="seconds to wait for the cancelled jobs to be terminal")
    ap.add_argument("--d-calls", type=int, default=45)
    ap.add_argument("--e-streams", type=int, default=40)
    ap.add_argument("--probe-s", type=float, default=0.5)
    ap.add_argument("--probe-timeout", type=float, default=5.0)
    ap.add_argument("--ready-timeout", type=float, default=900.0)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--keep", action="store_true", help="keep the temp directory")
    args = ap.parse_args(argv)
    flood = Flood(args)

    def _term(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, _term)
    rep = None
    try:
        rep = flood.run()
    finally:
        flood.close()
        if not args.keep:
            shutil.rmtree(flood.tmp, ignore_errors=True)
    print(table(rep))
    if args.out:
        args.out.write_text(json.dumps(rep, indent=1, default=str))
        print(f"flood: wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
