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
import urllib.error
import urllib.request
from pathlib import Path
from queue import Empty, Queue

from tests.app.conftest import free_port, listening_addresses, redis_server_binary, refuses


class Serve:
    """A real ``dttgf serve`` (embedded Redis in ``data_dir``) with its stderr collected."""

    def __init__(self, data_dir: Path, workers: int = 1, grpc: bool = True,
                 args: tuple[str, ...] = (), env: dict[str, str] | None = None) -> None:
        self.port = free_port()
        # No DTTGF_* from the caller: serve starts its own Redis and picks its ports.
        env = {**{k: v for k, v in os.environ.items() if not k.startswith("DTTGF_")},
               **(env or {})}
        cmd = [sys.executable, "-m", "app.cli", "serve", "--port", str(self.port),
               "--workers", str(workers), "--data-dir", str(data_dir), *args]
        self.grpc_port = free_port() if grpc else None
        cmd += ["--grpc-port", str(self.grpc_port)] if grpc else []
        self.p = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL,
                                  stderr=subprocess.PIPE, text=True)
        self.base = f"http://127.0.0.1:{self.port}"
        self.lines: Queue[str] = Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.p.stderr is not None
        for line in self.p.stderr:
            self.lines.put(line)

    def text(self) -> str:
        with contextlib.suppress(Empty):
            while True:
                self.seen.append(self.lines.get_nowait())
        return "".join(self.seen)

    def wait_line(self, prefix: str, timeout: float = 600) -> str:
        # A cold numba cache makes the first worker compile every kernel: be patient.
        deadline = time.monotonic() + timeout
        while not any(x.startswith(prefix) for x in self.seen):
            assert self.p.poll() is None, "".join(self.seen)
            assert time.monotonic() < deadline, "".join(self.seen)
            with contextlib.suppress(Empty):
                self.seen.append(self.lines.get(timeout=1))
        return "".join(self.seen)

    def children(self, needle: str) -> list[int]:
        """PIDs of this serve's children whose command line contains ``needle``."""
        out = []
        for d in Path("/proc").iterdir():
            if not d.name.isdigit():
                continue
            try:
                ppid = int((d / "stat").read_text().rsplit(")", 1)[1].split()[1])
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except (OSError, IndexError, ValueError):
                continue
            if ppid == self.p.pid and needle in cmd:
                out.append(int(d.name))
        return out

    def stop(self) -> None:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGINT)
            self.p.wait(timeout=60)


def proc_children(ppid: int, needle: str = "") -> list[int]:
    """PIDs of the children of ``ppid`` whose command line contains ``needle``."""
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            with contextlib.suppress(OSError, IndexError, ValueError):
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode()
                if int((d / "stat").read_text().rsplit(")", 1)[1].split()[1]) == ppid \
                        and needle in cmd:
                    out.append(int(d.name))
    return sorted(out)


def api_processes(master: int) -> list[int]:
    """The API processes uvicorn's supervisor ``master`` runs (not its resource tracker)."""
    return proc_children(master, "spawn_main")


def _get(url: str) -> dict:
    with urllib.request.urlopen(url, timeout=5) as resp:
        return dict(json.load(resp))


def _post(url: str, body: dict) -> dict:
    req = urllib.request.Request(url, data=json.dumps(body).encode(), method="POST",
                                 headers={"content-type": "application/json"})
    with urllib.request.urlopen(req, timeout=10) as resp:
        return dict(json.load(resp))


def test_serve_says_when_it_is_ready(tmp_path: Path) -> None:
    redis_server_binary()  # the embedded Redis needs it on PATH
    srv = Serve(tmp_path / "state", workers=2)
    port, p = srv.port, srv.p
    try:
        text = srv.wait_line("dttgf: ready after")
        assert f"serving on http://127.0.0.1:{port}" in text
        # The loading notice is printed only when the API came up first.
        if "is loading its numba kernels" in text:
            assert text.index("is loading") < text.index("ready after")
            assert "/readyz answers 503" in text and "the other 1 start" in text
        assert re.search(r"ready after \d+ s", text)
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/readyz", timeout=5) as resp:
            assert resp.status == 200
        # gRPC listens on serve's host (127.0.0.1 by default) only: not on [::].
        [grpc_pid] = srv.children("app.grpc")
        assert srv.grpc_port is not None
        deadline = time.monotonic() + 60
        while not listening_addresses(grpc_pid):
            assert time.monotonic() < deadline, "the gRPC server never listened"
            time.sleep(0.2)
        assert listening_addresses(grpc_pid) == {("127.0.0.1", srv.grpc_port)}
        assert refuses("127.0.0.2", srv.grpc_port)
        # The second worker starts after the first is ready, and registers too.
        deadline = time.monotonic() + 120
        while True:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/readyz", timeout=5) as resp:
                if json.load(resp)["workers"] == 2:
                    break
            assert time.monotonic() < deadline
            time.sleep(0.2)
    finally:
        srv.stop()
    assert p.returncode == 0


def test_jobs_outlive_an_api_crash_and_a_restart_of_serve(tmp_path: Path) -> None:
    """The API killed: serve restarts it alone (the worker keeps its PID); serve stopped
    and started again on its data directory: the finished job is still there, result
    included (the embedded Redis's append-only file). A second serve on the same data
    directory is refused while the first runs."""
    redis_server_binary()
    data = tmp_path / "state"
    srv = Serve(data, grpc=False)
    try:
        srv.wait_line("dttgf: ready after")
        sites = [{"id": f"s{i}", "x": float((i * 37) % 101), "y": float((i * 53) % 97)}
                 for i in range(60)]
        job = _post(srv.base + "/v1/jobs", {"sites": sites, "time_limit_s": 0.5})["job_id"]
        deadline = time.monotonic() + 120
        while _get(f"{srv.base}/v1/jobs/{job}")["status"] != "succeeded":
            assert time.monotonic() < deadline
            time.sleep(0.1)
        tour = _get(f"{srv.base}/v1/jobs/{job}/result")["tour"]
        assert sorted(tour) == sorted(str(s["id"]) for s in sites)

        second = subprocess.run([sys.executable, "-m", "app.cli", "serve", "--port",
                                 str(free_port()), "--data-dir", str(data)],
                                env={k: v for k, v in os.environ.items()
                                     if not k.startswith("DTTGF_")},
                                capture_output=True, text=True, timeout=60)
        assert second.returncode != 0 and "is in use by another dttgf serve" in second.stderr

        (api,) = srv.children("uvicorn")
        (worker,) = srv.children("-m workers")
        os.kill(api, signal.SIGKILL)
        srv.wait_line("dttgf: api exited (-9)", timeout=30)
        deadline = time.monotonic() + 60
        while True:
            with contextlib.suppress(OSError):
                if _get(f"{srv.base}/v1/jobs/{job}")["status"] == "succeeded":
                    break
            assert time.monotonic() < deadline, srv.text()
            time.sleep(0.2)
        assert srv.children("uvicorn") != [api]
        assert srv.children("-m workers") == [worker], "the API restart touched the worker"
    finally:
        srv.stop()

    again = Serve(data, grpc=False)
    try:
        again.wait_line("dttgf: serving on", timeout=120)
        assert _get(f"{again.base}/v1/jobs/{job}/result")["tour"] == tour
    finally:
        again.stop()


def test_the_embedded_redis_has_a_maxmemory_and_never_evicts(tmp_path: Path) -> None:
    import redis

    from app.serve import start_embedded_redis

    url, proc, _cmd = start_embedded_redis(tmp_path, maxmemory=123_456_789)
    try:
        r = redis.Redis.from_url(url)
        assert r.config_get("maxmemory") == {"maxmemory": "123456789"}
        assert r.config_get("maxmemory-policy") == {"maxmemory-policy": "noeviction"}
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_serve_restarts_its_redis_and_the_service_comes_back(tmp_path: Path) -> None:
    """The embedded Redis shut down under serve: serve starts it again on the same port and
    data (its AOF), the API and the worker reconnect, old jobs are still there and new ones
    run."""
    import redis

    redis_server_binary()
    srv = Serve(tmp_path / "state", grpc=False)
    try:
        text = srv.wait_line("dttgf: ready after")
        m = re.search(r"embedded Redis at (redis://127\.0\.0\.1:\d+/0)", text)
        assert m, text
        sites = [{"x": float((i * 37) % 101), "y": float((i * 53) % 97)} for i in range(40)]

        def run_job() -> str:
            deadline = time.monotonic() + 180
            while True:  # a client retries the 503 while Redis comes back
                try:
                    job = _post(srv.base + "/v1/jobs", {"sites": sites,
                                                        "time_limit_s": 0.3})["job_id"]
                    break
                except urllib.error.HTTPError as exc:
                    assert exc.code == 503 and time.monotonic() < deadline, srv.text()
                    time.sleep(0.5)
            while True:
                with contextlib.suppress(OSError):
                    if _get(f"{srv.base}/v1/jobs/{job}")["status"] == "succeeded":
                        return str(job)
                assert time.monotonic() < deadline, srv.text()
                time.sleep(0.2)

        first = run_job()
        (worker,) = srv.children("-m workers")
        with contextlib.suppress(redis.ConnectionError):
            redis.Redis.from_url(m.group(1)).shutdown()  # saves nothing new: AOF is on
        srv.wait_line("dttgf: embedded Redis exited", timeout=30)
        second = run_job()
        assert _get(f"{srv.base}/v1/jobs/{first}")["status"] == "succeeded"
        assert second != first
        assert srv.children("-m workers") == [worker], "the worker was restarted"
    finally:
        srv.stop()


def _metric(text: str, series: str) -> float:
    """The value of ``series`` (name and labels, as exposed) in a /metrics text; 0 if absent."""
    for line in text.splitlines():
        if line.startswith(series + " "):
            return float(line.rsplit(" ", 1)[1])
    return 0.0


def _scrape(base: str) -> str:
    with urllib.request.urlopen(base + "/metrics", timeout=10) as resp:
        return str(resp.read().decode())


def test_api_workers_share_one_port_one_metrics_set_and_are_restarted(tmp_path: Path
                                                                     ) -> None:
    """``--api-workers 2``: two API processes behind serve's port, whose metrics (and the
    worker's and gRPC server's) are summed by /metrics of either, from the multiprocess
    directory serve empties on start. A killed API process is replaced and its counts
    stay in the sums. The JSON log has an access line with the request and job ids, and
    not the sites' coordinates (no key in a log line: tests/app/test_ops.py, with a real
    key; here the service runs open, where any key sent is refused)."""
    import grpc

    from app.grpc.gen.dttgf.v1 import route_planner_pb2 as pb
    from app.grpc.gen.dttgf.v1 import route_planner_pb2_grpc as pb_grpc

    redis_server_binary()
    metrics_dir = tmp_path / "metrics"
    metrics_dir.mkdir()
    (metrics_dir / "counter_999999.db").write_bytes(b"left over from an earlier run")
    srv = Serve(tmp_path / "state", args=("--api-workers", "2"),
                env={"PROMETHEUS_MULTIPROC_DIR": str(metrics_dir)})
    try:
        srv.wait_line("dttgf: ready after")
        assert "2 API process(es)" in srv.text()
        assert not (metrics_dir / "counter_999999.db").exists()
        (master,) = srv.children("uvicorn")
        deadline = time.monotonic() + 60
        while len(api_processes(master)) < 2:
            assert time.monotonic() < deadline, srv.text()
            time.sleep(0.2)
        apis = api_processes(master)
        assert len(apis) == 2
        sites = [{"x": 123456.789 + i, "y": float((i * 53) % 97)} for i in range(30)]
        req = urllib.request.Request(
            srv.base + "/v1/jobs", method="POST",
            data=json.dumps({"sites": sites, "time_limit_s": 0.3}).encode(),
            headers={"content-type": "application/json", "x-request-id": "serve-req-1"})
        with urllib.request.urlopen(req, timeout=10) as resp:
            job = json.load(resp)["job_id"]
            assert resp.headers["x-request-id"] == "serve-req-1"
        deadline = time.monotonic() + 120
        while _get(f"{srv.base}/v1/jobs/{job}")["status"] != "succeeded":
            assert time.monotonic() < deadline, srv.text()
            time.sleep(0.1)
        assert srv.grpc_port is not None
        with grpc.insecure_channel(f"127.0.0.1:{srv.grpc_port}") as ch:
            pb_grpc.RoutePlannerStub(ch).GetJob(pb.JobRef(job_id=job), timeout=10)
        for _ in range(40):  # new connections: the kernel spreads them over both processes
            _get(f"{srv.base}/v1/jobs/{job}")
        # Both API processes, the worker and the gRPC server wrote their values.
        writers = {int(f.stem.rsplit("_", 1)[1]) for f in metrics_dir.glob("*.db")}
        assert set(apis) <= writers, (apis, writers)
        text = _scrape(srv.base)
        gets = 'dttgf_http_requests_total{method="GET",route="/v1/jobs/{job_id}",status="200"}'
        assert _metric(text, gets) >= 41
        assert _metric(text, 'dttgf_http_requests_total{method="POST",route="/v1/jobs",'
                             'status="202"}') == 1
        assert _metric(text, 'dttgf_jobs_ended_total{status="succeeded"}') == 1
        assert _metric(text, 'dttgf_stage_duration_seconds_count{stage="decode"}') == 1
        assert _metric(text, 'dttgf_cache_lookups_total{cache="triangulation",'
                             'result="miss"}') == 1
        assert _metric(text, 'dttgf_grpc_requests_total{code="OK",'
                             'method="/dttgf.v1.RoutePlanner/GetJob"}') == 1
        assert _metric(text, "dttgf_workers") == 1

        os.kill(apis[0], signal.SIGKILL)
        deadline = time.monotonic() + 60
        while True:
            now = api_processes(master)
            if len(now) == 2 and apis[0] not in now:
                break
            assert time.monotonic() < deadline, f"the API process was not replaced: {now}"
            time.sleep(0.2)
        deadline = time.monotonic() + 30
        while True:
            with contextlib.suppress(OSError):
                again = _scrape(srv.base)
                break
            assert time.monotonic() < deadline
            time.sleep(0.2)
        # The dead process's counts stay: its file is still summed.
        assert _metric(again, gets) >= _metric(text, gets)
        assert srv.children("uvicorn") == [master], "serve restarted the whole API"
    finally:
        srv.stop()
    log = srv.text()
    lines = [json.loads(x) for x in log.splitlines() if x.startswith("{")]
    [submit] = [x for x in lines if x.get("request_id") == "serve-req-1"]
    assert submit["logger"] == "dttgf.access" and submit["job_id"] == job
    assert submit["status"] == 202 and submit["route"] == "/v1/jobs"
    assert "123456.789" not in log


def test_restart_waits_grow_over_fast_exits_and_reset_after_a_healthy_run(
        tmp_path: Path) -> None:
    """A real child that exits at once waits longer each time (a crash loop), up to the
    cap; one that ran ``healthy_s`` waits the first wait again (it was killed, not
    failing), and so does the first fast exit after it."""
    from app.serve import Child

    life = tmp_path / "life_s"
    life.write_text("0")
    script = f"import time; time.sleep(float(open({str(life)!r}).read()))"
    child = Child("probe", [sys.executable, "-c", script], dict(os.environ),
                  backoff=(0.05, 2.0, 0.2), healthy_s=1.0)
    waits: list[float] = []

    def exits(n: int) -> None:
        deadline = time.monotonic() + 60
        while len(waits) < n:
            pending = child.restart_at
            child.check(time.monotonic())
            if pending is None and child.restart_at is not None:
                waits.append(child.wait_s)
            assert time.monotonic() < deadline, waits
            time.sleep(0.01)

    child.start()
    try:
        exits(4)
        assert waits == [0.05, 0.1, 0.2, 0.2]
        # Written while the next start waits (0.2 s): that run lasts longer than healthy_s.
        life.write_text("1.5")
        exits(5)
        assert waits[4] == 0.05, waits
        life.write_text("0")
        exits(7)
        assert waits[5:] == [0.05, 0.1], waits
    finally:
        child.stop()
        child.join(timeout=5)
