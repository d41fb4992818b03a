"""Redis Sentinel: ``redis+sentinel://`` URLs, and a real failover under the service
layer and a real worker (a master, a replica and one sentinel, all real processes)."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import grpc
import pytest
import redis
from fastapi.testclient import TestClient

from app.api.main import create_app
from app.grpc.gen.dttgf.v1 import route_planner_pb2 as pb
from app.grpc.gen.dttgf.v1 import route_planner_pb2_grpc as pb_grpc
from app.grpc.server import build_server
from app.service.jobs import PlannerService
from app.service.schemas import PlanRequest
from app.service.store import SentinelURL, connect, parse_sentinel_url, workers_alive
from tests.app.conftest import ENV, free_port, make_settings, redis_server_binary


@pytest.mark.parametrize(("url", "expected"), [
    ("redis+sentinel://127.0.0.1:26380/m",
     SentinelURL(sentinels=(("127.0.0.1", 26380),), master="m")),
    ("redis+sentinel://:s%40cret@h1,h2:5000,[::1]:26381/cache/3",
     SentinelURL(sentinels=(("h1", 26379), ("h2", 5000), ("::1", 26381)), master="cache",
                 db=3, password="s@cret")),
    ("redis+sentinel://app:pw@h1/m/0?sentinel_password=sp&sentinel_username=su",
     SentinelURL(sentinels=(("h1", 26379),), master="m", username="app", password="pw",
                 sentinel_username="su", sentinel_password="sp")),
])
def test_sentinel_urls(url: str, expected: SentinelURL) -> None:
    assert parse_sentinel_url(url) == expected


@pytest.mark.parametrize(("url", "needle"), [
    ("redis+sentinel://h1:26379", "the path must be /master"),
    ("redis+sentinel://h1/m/0/extra", "the path must be /master"),
    ("redis+sentinel://h1/m/zero", "database 'zero' is not a number"),
    ("redis+sentinel://h1:port/m", "sentinel port 'port' is not a number"),
    ("redis+sentinel://h1:70000/m", "out of range"),
    ("redis+sentinel://h1,/m", "a sentinel without a host"),
    ("redis+sentinel://[::1/m", "malformed IPv6"),
    ("redis+sentinel://h1/m?db=2", "unknown option(s) db"),
])
def test_malformed_sentinel_urls_say_what_is_wrong(url: str, needle: str) -> None:
    with pytest.raises(ValueError, match="DTTGF_REDIS_URL") as err:
        connect(make_settings(redis_url=url))
    assert needle in str(err.value)


def _wait(what: str, ok: Callable[[], bool], timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while True:
        try:
            if ok():
                return
        except redis.RedisError:
            pass
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.1)


@dataclass
class Sentinelled:
    master: subprocess.Popen
    master_port: int
    replica_port: int
    sentinel_port: int
    sentinel: redis.Redis

    @property
    def url(self) -> str:
        return f"redis+sentinel://127.0.0.1:{self.sentinel_port}/m/0"

    def failed_over(self) -> bool:
        """The sentinel names the replica as the master, and its state of that master is
        clean: redis-py's discovery refuses a master the sentinel flags as down, which it
        still does for a moment after get-master-addr-by-name has switched."""
        addr: Any = self.sentinel.sentinel_get_master_addr_by_name("m")
        state: Any = self.sentinel.sentinel_master("m")
        _host, port = addr
        return int(port) == int(state["port"]) == self.replica_port and \
            not (state["is_sdown"] or state["is_odown"])


@pytest.fixture()
def sentinelled(tmp_path: Path) -> Iterator[Sentinelled]:
    exe = redis_server_binary()
    ports: set[int] = set()
    while len(ports) < 3:
        ports.add(free_port())
    mport, rport, sport = sorted(ports)
    procs: list[subprocess.Popen] = []

    def server(name: str, *args: str) -> subprocess.Popen:
        d = tmp_path / name
        d.mkdir()
        p = subprocess.Popen([exe, *args, "--dir", str(d), "--logfile", str(d / "log")],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        procs.append(p)
        return p

    common = ["--bind", "127.0.0.1", "--save", "", "--appendonly", "no"]
    try:
        master = server("master", "--port", str(mport), *common)
        _wait("the master", redis.Redis(port=mport).ping, 10)
        server("replica", "--port", str(rport), *common, "--replicaof", "127.0.0.1", str(mport))
        _wait("the replica's sync", lambda: redis.Redis(port=rport).info("replication")
              ["master_link_status"] == "up", 20)
        # The sentinel finds the replica in the master's INFO when it first connects.
        conf = tmp_path / "sentinel.conf"
        conf.write_text(f"port {sport}\nbind 127.0.0.1\ndir {tmp_path}\n"
                        f"sentinel monitor m 127.0.0.1 {mport} 1\n"
                        "sentinel down-after-milliseconds m 500\n"
                        "sentinel failover-timeout m 2000\n")
        procs.append(subprocess.Popen([exe, str(conf), "--sentinel", "--logfile",
                                       str(tmp_path / "sentinel.log")],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        s = redis.Redis(port=sport, decode_responses=True)
        _wait("the sentinel to see the replica", lambda: any(
            int(r["port"]) == rport and "disconnected" not in r["flags"]
            for r in _replicas(s)), 20)
        yield Sentinelled(master, mport, rport, sport, s)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
            p.wait()


def _replicas(s: redis.Redis) -> list[dict[str, Any]]:
    found: Any = s.sentinel_slaves("m")
    return list(found)


def _plan(svc: PlannerService, n: int, timeout: float = 30) -> str:
    sites = [{"id": f"s{i}", "x": float(i * 37 % 101), "y": float(i * 53 % 97)}
             for i in range(n)]
    job_id = svc.submit(PlanRequest.model_validate({"sites": sites, "time_limit_s": 0.3})).job_id
    _wait(f"job {job_id}", lambda: svc.view(job_id).status in ("succeeded", "failed"), timeout)
    view = svc.view(job_id)
    assert view.status == "succeeded", view
    assert svc.result(job_id).n_sites == n
    return job_id


def test_the_service_and_a_worker_follow_a_failover(sentinelled: Sentinelled) -> None:
    """Jobs through a sentinel URL: one before the master is killed, one after the
    sentinel promoted the replica, run by the same worker process and read through the
    REST API and the gRPC server that were connected before the failover."""
    url = sentinelled.url
    settings = make_settings(redis_url=url, redis_socket_timeout_s=2)
    svc = PlannerService(connect(settings), settings)
    api = TestClient(create_app(settings))
    server, port, reporter = build_server(settings, port=0, host="127.0.0.1")
    channel = grpc.insecure_channel(f"127.0.0.1:{port}")
    grpc_stub = pb_grpc.RoutePlannerStub(channel)
    worker = subprocess.Popen([sys.executable, "-m", "workers"],
                              env={**os.environ, **ENV, "DTTGF_REDIS_URL": url},
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        _wait("the worker", lambda: bool(workers_alive(svc.r)), 60)
        first = _plan(svc, 40)
        assert redis.Redis(port=sentinelled.master_port).exists(f"dttgf:job:{first}")
        # The API and the gRPC server connect the same way: each holds a connection to
        # the old master now.
        assert api.get(f"/v1/jobs/{first}").json()["status"] == "succeeded"
        assert grpc_stub.GetJob(pb.JobRef(job_id=first), timeout=5).status == \
            pb.JOB_STATUS_SUCCEEDED
        sentinelled.master.kill()
        sentinelled.master.wait()
        _wait("the failover", sentinelled.failed_over, 30)
        # The new job lands on the promoted replica and the same worker runs it.
        job_id = _plan(svc, 60)
        assert redis.Redis(port=sentinelled.replica_port).exists(f"dttgf:job:{job_id}")
        assert worker.poll() is None, "the worker exited instead of reconnecting"
        assert api.get(f"/v1/jobs/{job_id}").json()["status"] == "succeeded"
        assert grpc_stub.GetJob(pb.JobRef(job_id=job_id), timeout=5).status == \
            pb.JOB_STATUS_SUCCEEDED
    finally:
        worker.kill()
        worker.communicate(timeout=10)
        api.close()
        channel.close()
        reporter.stop_event.set()
        server.stop(grace=None)
