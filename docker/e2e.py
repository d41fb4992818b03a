"""End-to-end test of the compose stack, through its published ports (docker/check.sh).

    PYTHONPATH=. python docker/e2e.py --env-file ENV --project NAME --compose docker-compose

Brings the stack up from built images, then checks, in order:
- cold start: ``/readyz`` answers 200, every container turns healthy, the worker loaded
  its kernels from the image's numba cache (seconds, not a compilation);
- memory per container at rest (``docker stats``);
- a 2,000-site lat/lon job submitted over REST and watched over gRPC (WatchJob): every
  site exactly once, ``length_m`` equal to the closed geodesic length recomputed here with
  pyproj.Geod;
- the worker killed mid-job, its process (SIGKILL from the host: the restart policy
  restarts it) and then its container (`docker kill`; `up -d` starts it): each job is
  retried and succeeds;
- the Redis container restarted: the finished and queued jobs are still there (AOF on
  the volume), and the queued ones then run;
- ``--scale worker=2``: both workers take jobs (the worker that ran each job is read
  from its job hash, inside the Redis container: Redis is not published).

Prints the figures as ``e2e: FIGURE name=value`` lines and exits non-zero on the first
failed check. Tearing the stack down is the caller's (check.sh's trap).
"""

from __future__ import annotations

import argparse
import json
import math
import random
import re
import shlex
import subprocess
import sys
import time
import urllib.error
import urllib.request
from collections.abc import Callable
from pathlib import Path
from typing import Any

import grpc
from pyproj import Geod

from app.grpc.gen.dttgf.v1 import route_planner_pb2 as pb
from app.grpc.gen.dttgf.v1 import route_planner_pb2_grpc as pb_grpc

ROOT = Path(__file__).resolve().parents[1]
N_SITES = 2000
GEOD = Geod(ellps="WGS84")
TERMINAL = {"succeeded", "failed", "cancelled"}


def say(msg: str) -> None:
    print(f"e2e: {msg}", flush=True)


def figure(name: str, value: object) -> None:
    say(f"FIGURE {name}={value}")


class CheckFailedError(Exception):
    pass


def check(cond: bool, what: str) -> None:
    if not cond:
        raise CheckFailedError(what)


class Stack:
    def __init__(self, compose: list[str], project: str, env_file: Path) -> None:
        self.base = [*compose, "--project-name", project, "--env-file", str(env_file),
                     "-f", str(ROOT / "docker-compose.yml")]
        self.project = project
        self.env = dict(line.split("=", 1) for line in env_file.read_text().splitlines()
                        if "=" in line and not line.startswith("#"))
        self.api = f"http://127.0.0.1:{self.env['DTTGF_API_PUBLISH']}"
        self.grpc_target = f"127.0.0.1:{self.env['DTTGF_GRPC_PUBLISH']}"

    def compose(self, *args: str, timeout: float = 300) -> str:
        res = subprocess.run([*self.base, *args], cwd=ROOT, capture_output=True, text=True,
                             timeout=timeout)
        if res.returncode != 0:
            raise CheckFailedError(f"compose {' '.join(args)}: {res.stderr[-2000:]}")
        return res.stdout

    def containers(self, service: str) -> list[str]:
        """Container ids of a service (running or not), oldest first."""
        out = docker("ps", "-a", "--filter", f"label=com.docker.compose.project={self.project}",
                     "--filter", f"label=com.docker.compose.service={service}",
                     "--format", "{{.ID}}")
        ids = out.split()
        return sorted(ids, key=lambda c: inspect(c, "{{.Created}}"))

    def redis_cli(self, *args: str) -> str:
        (cid,) = self.containers("redis")
        return docker("exec", "-e", f"REDISCLI_AUTH={self.env['DTTGF_REDIS_PASSWORD']}", cid,
                      "redis-cli", "--no-auth-warning", *args).strip()

    # --- REST -----------------------------------------------------------------------------
    def http(self, method: str, path: str, body: Any = None,
             timeout: float = 30) -> tuple[int, Any]:
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.api + path, data=data, method=method,
                                     headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=timeout) as r:
                return r.status, json.loads(r.read() or b"null")
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read() or b"null")

    def submit(self, body: dict[str, Any]) -> str:
        code, doc = self.http("POST", "/v1/jobs", body)
        check(code == 202, f"submit answered {code}: {doc}")
        return str(doc["job_id"])

    def job(self, job_id: str) -> dict[str, Any]:
        code, doc = self.http("GET", f"/v1/jobs/{job_id}")
        check(code == 200, f"GET job {job_id} answered {code}: {doc}")
        return dict(doc)

    def wait_job(self, job_id: str, timeout: float) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        while True:
            doc = self.job(job_id)
            if doc["status"] in TERMINAL:
                return doc
            check(time.monotonic() < deadline, f"job {job_id} still {doc['status']} "
                  f"after {timeout:.0f} s")
            time.sleep(0.5)

    def result(self, job_id: str) -> dict[str, Any]:
        code, doc = self.http("GET", f"/v1/jobs/{job_id}/result")
        check(code == 200, f"result of {job_id} answered {code}: {doc}")
        return dict(doc)

    def wait_ready(self, timeout: float, workers: int = 1) -> dict[str, Any]:
        deadline = time.monotonic() + timeout
        last: object = None
        while time.monotonic() < deadline:
            try:
                code, doc = self.http("GET", "/readyz", timeout=5)
                last = (code, doc)
                # /readyz counts the live workers (never names them: issue 19).
                if code == 200 and int(doc.get("workers", 0)) >= workers:
                    return dict(doc)
            except (OSError, ValueError) as exc:  # not listening yet, or a reset
                last = exc
            time.sleep(0.2)
        raise CheckFailedError(f"/readyz not 200 with {workers} worker(s) within "
                               f"{timeout:.0f} s: {last}")


def docker(*args: str, timeout: float = 120) -> str:
    res = subprocess.run(["docker", *args], capture_output=True, text=True, timeout=timeout)
    if res.returncode != 0:
        raise CheckFailedError(f"docker {' '.join(args)}: {res.stderr[-2000:]}")
    return res.stdout


def inspect(cid: str, fmt: str) -> str:
    return docker("inspect", "--format", fmt, cid).strip()


def sites(n: int, seed: int) -> list[dict[str, Any]]:
    """n sites scattered over about 40 km x 40 km around Stockholm."""
    rnd = random.Random(seed)
    return [{"id": f"s{i}", "lat": 59.15 + 0.36 * rnd.random(), "lon": 17.7 + 0.7 * rnd.random()}
            for i in range(n)]


def geodesic_closed_m(pts: list[dict[str, Any]], order: list[str]) -> float:
    by_id = {p["id"]: p for p in pts}
    lats = [by_id[i]["lat"] for i in order]
    lons = [by_id[i]["lon"] for i in order]
    _, _, d = GEOD.inv(lons, lats, lons[1:] + lons[:1], lats[1:] + lats[:1])
    return math.fsum(d)


def check_tour(pts: list[dict[str, Any]], res: dict[str, Any], what: str) -> float:
    tour = [str(s) for s in res["tour"]]
    check(len(tour) == len(pts) and set(tour) == {p["id"] for p in pts},
          f"{what}: the tour does not hold every site exactly once "
          f"({len(tour)} entries, {len(set(tour))} distinct, {len(pts)} sites)")
    ours = geodesic_closed_m(pts, tour)
    got = float(res["length_m"])
    # Same ellipsoid, same legs: only the summation order differs.
    check(math.isclose(got, ours, rel_tol=1e-9, abs_tol=1e-3),
          f"{what}: length_m {got!r} but the geodesic of its tour is {ours!r}")
    return got


def watch_grpc(stack: Stack, job_id: str, timeout: float) -> list[str]:
    """The statuses WatchJob streamed, in order, until the job ended."""
    names = {v: k.removeprefix("JOB_STATUS_").lower()
             for k, v in pb.JobStatus.items()}
    seen: list[str] = []
    with grpc.insecure_channel(stack.grpc_target) as ch:
        stub = pb_grpc.RoutePlannerStub(ch)
        for upd in stub.WatchJob(pb.JobRef(job_id=job_id), timeout=timeout):
            status = names[upd.job.status]
            if not seen or seen[-1] != status:
                seen.append(status)
    return seen


def health(cid: str) -> str:
    return inspect(cid, "{{if .State.Health}}{{.State.Health.Status}}{{else}}none{{end}}")


def wait_healthy(stack: Stack, services: list[str], timeout: float) -> float:
    t0 = time.monotonic()
    deadline = t0 + timeout
    while True:
        states = {(s, c): health(c) for s in services for c in stack.containers(s)}
        if states and all(v == "healthy" for v in states.values()):
            return time.monotonic() - t0
        check(time.monotonic() < deadline, f"not healthy within {timeout:.0f} s: {states}")
        time.sleep(0.5)


def kernels_ready_s(cid: str) -> float:
    logs = subprocess.run(["docker", "logs", cid], capture_output=True, text=True).stderr
    found = re.findall(r"kernels ready in ([\d.]+)s", logs)
    check(bool(found), f"worker {cid} logged no 'kernels ready'")
    return float(found[-1])


def mem_at_rest(stack: Stack) -> dict[str, str]:
    out = docker("stats", "--no-stream", "--format", "{{.Name}}\t{{.MemUsage}}")
    return {name: use for name, use in (ln.split("\t", 1) for ln in out.splitlines())
            if name.startswith(stack.project)}


def step_cold_start(stack: Stack) -> None:
    t0 = time.monotonic()
    stack.compose("up", "-d", "--no-build")
    doc = stack.wait_ready(timeout=180)
    figure("cold_start_to_readyz_s", f"{time.monotonic() - t0:.1f}")
    (worker,) = stack.containers("worker")
    figure("worker_kernels_ready_s", f"{kernels_ready_s(worker):.1f}")
    # Every kernel came from the image's cache: numba writes an index or code file for
    # each kernel it compiles, and the entrypoint's copy keeps the seed's sizes and times.
    listing = "find . -type f -printf '%P %s %T@\\n' | sort"
    seed, used = (docker("exec", worker, "sh", "-c", f"cd {d} && {listing}")
                  for d in ("/opt/numba-cache", "/tmp/numba-cache"))
    check(bool(seed.strip()), "the image has an empty numba cache")
    check(used == seed, "the worker compiled kernels the image's numba cache should have "
          f"held: {sorted(set(used.splitlines()) - set(seed.splitlines()))[:5]}")
    uid = docker("exec", worker, "id", "-u").strip()
    check(uid == "10001", f"the worker runs as uid {uid}")
    check(inspect(worker, "{{.HostConfig.ReadonlyRootfs}}") == "true", "root fs not read-only")
    say(f"ready: {doc}")
    t = wait_healthy(stack, ["redis", "api", "grpc", "worker"], timeout=120)
    figure("all_healthy_after_ready_s", f"{t:.1f}")
    # Settle before reading memory at rest.
    time.sleep(5)
    for name, use in sorted(mem_at_rest(stack).items()):
        figure(f"mem_at_rest[{name}]", use.replace(" ", ""))


def step_geographic_job(stack: Stack) -> str:
    pts = sites(N_SITES, seed=20)
    t0 = time.monotonic()
    job_id = stack.submit({"sites": pts, "time_limit_s": 5})
    statuses = watch_grpc(stack, job_id, timeout=300)
    say(f"WatchJob {job_id}: {' -> '.join(statuses)}")
    check(statuses[-1] == "succeeded", f"WatchJob ended with {statuses[-1]}")
    length = check_tour(pts, stack.result(job_id), "2,000-site job")
    figure("geo_job_wall_s", f"{time.monotonic() - t0:.1f}")
    figure("geo_job_length_m", f"{length:.1f}")
    return job_id


def _kill_mid_job(stack: Stack, seed: int, kill: Callable[[str], object]) -> tuple[str, str]:
    """Submit a job, let it run 3 s, kill its worker with ``kill``; (job id, worker id)."""
    pts = sites(N_SITES, seed=seed)
    job_id = stack.submit({"sites": pts, "time_limit_s": 10})
    deadline = time.monotonic() + 60
    while stack.job(job_id)["status"] != "running":
        check(time.monotonic() < deadline, "the job never started")
        time.sleep(0.2)
    time.sleep(3)
    (worker,) = stack.containers("worker")
    kill(worker)
    return job_id, worker


def _retried(stack: Stack, job_id: str, seed: int) -> None:
    doc = stack.wait_job(job_id, timeout=180)
    check(doc["status"] == "succeeded", f"after the kill the job is {doc}")
    check(doc["attempts"] == 2, f"the job ran {doc['attempts']} time(s), not 2")
    check_tour(sites(N_SITES, seed=seed), stack.result(job_id), "retried job")


def step_kill_worker(stack: Stack) -> None:
    # A worker that dies (SIGKILL of its process from the host, as the OOM killer or a
    # crash does): the restart policy brings the container back, the job is retried.
    restarts: dict[str, int] = {}

    def crash(worker: str) -> None:
        restarts[worker] = int(inspect(worker, "{{.RestartCount}}"))
        subprocess.run(["kill", "-KILL", inspect(worker, "{{.State.Pid}}")], check=True)

    job_id, worker = _kill_mid_job(stack, 21, crash)
    say(f"SIGKILLed the process of worker {worker} mid-job {job_id}")
    _retried(stack, job_id, 21)
    check(int(inspect(worker, "{{.RestartCount}}")) == restarts[worker] + 1,
          "the dead worker was not restarted by its restart policy")
    say(f"job {job_id} retried on the restarted worker and succeeded")
    # `docker kill` of the container: Docker counts it as the operator's stop, and
    # unless-stopped leaves it down (seen with Docker 20.10); `up -d` starts it again,
    # and the job it was running is retried there.
    job_id, worker = _kill_mid_job(stack, 22, lambda c: docker("kill", c))
    say(f"docker kill of worker container {worker} mid-job {job_id}")
    time.sleep(2)
    check(inspect(worker, "{{.State.Running}}") == "false", "docker kill left it running")
    stack.compose("up", "-d", "--no-build")
    _retried(stack, job_id, 22)
    say(f"job {job_id} retried after `up -d` and succeeded")


def step_restart_redis(stack: Stack, finished: str) -> None:
    before = stack.result(finished)
    # One long job keeps the single worker busy, so the next two stay queued.
    pts = sites(300, seed=30)
    busy = stack.submit({"sites": pts, "time_limit_s": 15})
    deadline = time.monotonic() + 60
    while stack.job(busy)["status"] != "running":
        check(time.monotonic() < deadline, "the long job never started")
        time.sleep(0.2)
    queued = [stack.submit({"sites": sites(200, seed=23 + i), "time_limit_s": 2})
              for i in range(2)]
    for q in queued:
        check(stack.job(q)["status"] == "queued", f"{q} is not queued")
    check(stack.redis_cli("CONFIG", "GET", "appendonly").split()[-1] == "yes", "AOF is off")
    time.sleep(1.5)  # appendfsync everysec
    (redis_c,) = stack.containers("redis")
    t0 = time.monotonic()
    stack.compose("restart", "redis")
    check(inspect(redis_c, "{{.State.Running}}") == "true", "Redis did not come back")
    stack.wait_ready(timeout=60)
    figure("redis_restart_to_ready_s", f"{time.monotonic() - t0:.1f}")
    after = stack.result(finished)
    check(after["tour"] == before["tour"] and after["length_m"] == before["length_m"],
          "the finished job's result changed across the Redis restart")
    for q in queued:
        status = stack.job(q)["status"]
        check(status in ("queued", "running", "succeeded"),
              f"queued job {q} is {status} after the Redis restart")
    files = docker("exec", redis_c, "ls", "/data/appendonlydir")
    check(".aof" in files, f"no AOF files on the volume: {files}")
    for j in [busy, *queued]:
        doc = stack.wait_job(j, timeout=180)
        check(doc["status"] == "succeeded", f"job {j} after the Redis restart: {doc}")
    say(f"across the Redis restart: finished {finished} kept, queued {queued} kept and ran")


def step_two_workers(stack: Stack) -> None:
    stack.compose("up", "-d", "--no-build", "--no-recreate", "--scale", "worker=2")
    stack.wait_ready(timeout=120, workers=2)
    workers = stack.containers("worker")
    check(len(workers) == 2, f"{len(workers)} worker containers")
    hosts = {inspect(c, "{{.Config.Hostname}}"): c for c in workers}
    jobs = [stack.submit({"sites": sites(500, seed=40 + i), "time_limit_s": 3})
            for i in range(6)]
    ran_on: dict[str, str] = {}
    for j in jobs:
        doc = stack.wait_job(j, timeout=180)
        check(doc["status"] == "succeeded", f"job {j}: {doc}")
        name = stack.redis_cli("HGET", f"dttgf:job:{j}", "worker")
        host = next((h for h in hosts if name.startswith(f"{h}-")), None)
        check(host is not None, f"job {j} ran on {name!r}, none of {sorted(hosts)}")
        ran_on[j] = hosts[str(host)]
    counts = {c: list(ran_on.values()).count(c) for c in workers}
    say(f"jobs per worker container: {counts}")
    check(all(n > 0 for n in counts.values()), f"a worker took no job: {counts}")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--env-file", type=Path, required=True)
    ap.add_argument("--project", required=True)
    ap.add_argument("--compose", default="docker-compose")
    ap.add_argument("--build-seconds", default="")
    a = ap.parse_args()
    stack = Stack(shlex.split(a.compose), a.project, a.env_file)
    if a.build_seconds:
        figure("build_s", a.build_seconds)
    try:
        step_cold_start(stack)
        finished = step_geographic_job(stack)
        step_kill_worker(stack)
        step_restart_redis(stack, finished)
        step_two_workers(stack)
    except CheckFailedError as exc:
        say(f"FAIL: {exc}")
        for svc in ("worker", "api", "grpc", "redis"):
            for c in stack.containers(svc):
                tail = subprocess.run(["docker", "logs", "--tail", "30", c], capture_output=True,
                                      text=True)
                say(f"--- {svc} {c} ---\n{tail.stdout}{tail.stderr}")
        return 1
    say("all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
