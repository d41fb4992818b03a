"""gRPC end to end: an in-process server, a real client, real Redis and workers."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import grpc
import numpy as np
import pytest
import redis
from fastapi.testclient import TestClient
from grpc_health.v1 import health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha import reflection_pb2, reflection_pb2_grpc

from app.grpc.gen.dttgf.v1 import route_planner_pb2 as pb
from app.grpc.gen.dttgf.v1 import route_planner_pb2_grpc as pb_grpc
from app.grpc.server import SERVICE_NAME, build_server
from app.service.store import beat
from tests.app.conftest import (
    ENV,
    WorkerPool,
    free_port,
    listening_addresses,
    make_settings,
    redis_server_binary,
    refuses,
)
from tests.naive import is_permutation


def request(n: int, seed: int, **kw: object) -> pb.PlanRequest:
    pts = np.random.default_rng(seed).random((n, 2)) * 1000
    sites = [pb.Site(id=f"g{i}", x=float(x), y=float(y)) for i, (x, y) in enumerate(pts)]
    msg = pb.PlanRequest(sites=sites)
    for name, value in kw.items():  # scalar fields; protobuf type-checks each assignment
        setattr(msg, name, value)
    return msg


@pytest.fixture(scope="module")
def channel(redis_client: redis.Redis) -> Iterator[grpc.Channel]:
    server, port, reporter = build_server(make_settings(), port=0, host="127.0.0.1")
    ch = grpc.insecure_channel(f"127.0.0.1:{port}")
    yield ch
    ch.close()
    reporter.stop_event.set()
    server.stop(grace=None)


@pytest.fixture()
def stub(channel: grpc.Channel) -> pb_grpc.RoutePlannerStub:
    return pb_grpc.RoutePlannerStub(channel)


def test_submit_watch_result(stub: pb_grpc.RoutePlannerStub, pool: WorkerPool) -> None:
    job = stub.SubmitJob(request(300, 1, home_id="g5", time_limit_s=1.0))
    assert job.status == pb.JOB_STATUS_QUEUED
    updates = list(stub.WatchJob(pb.JobRef(job_id=job.job_id), timeout=60))
    assert updates[-1].job.status == pb.JOB_STATUS_SUCCEEDED
    assert len(updates) >= 2
    res = stub.GetResult(pb.ResultRequest(job_id=job.job_id))
    assert res.tour_ids[0] == "g5"
    assert is_permutation(np.array(res.tour_indices), 300) and res.length_m > 0


def test_cancel_during_watch(stub: pb_grpc.RoutePlannerStub, pool: WorkerPool) -> None:
    job = stub.SubmitJob(request(3000, 2, time_limit_s=60))
    statuses = []
    for upd in stub.WatchJob(pb.JobRef(job_id=job.job_id), timeout=90):
        statuses.append(upd.job.status)
        if upd.job.status == pb.JOB_STATUS_RUNNING and upd.job.progress.stage == "decode":
            stub.CancelJob(pb.JobRef(job_id=job.job_id))
    assert statuses[-1] == pb.JOB_STATUS_CANCELLED
    res = stub.GetResult(pb.ResultRequest(job_id=job.job_id))
    assert res.status == pb.JOB_STATUS_CANCELLED and len(res.tour_indices) == 3000


@pytest.mark.parametrize(
    ("msg", "needle"),
    [(pb.PlanRequest(), "sites"),
     (pb.PlanRequest(sites=[pb.Site(lat=91, lon=0)]), "sites[0].lat"),
     (pb.PlanRequest(sites=[pb.Site(x=1, y=2)], solver="nope"), "solver"),
     (pb.PlanRequest(sites=[pb.Site(x=1, y=2)], decoder_params_json="{oops"),
      "decoder_params_json"),
     # 3,000 levels: Python's parser would raise RecursionError (UNKNOWN, before).
     (pb.PlanRequest(sites=[pb.Site(x=1, y=2)],
                     solver_params_json='{"a":' * 3000 + "1" + "}" * 3000),
      "solver_params_json: JSON nested deeper than 16 levels"),
     (pb.PlanRequest(sites=[pb.Site(x=1, y=2)], decoder_params_json="[" * 3000 + "]" * 3000),
      "decoder_params_json: JSON nested deeper"),
     # Deep enough to be refused, shallow enough to parse.
     (pb.PlanRequest(sites=[pb.Site(x=1, y=2)],
                     solver_params_json='{"a":' * 17 + "1" + "}" * 17),
      "solver_params_json: JSON nested deeper than 16 levels"),
     (pb.PlanRequest(sites=[pb.Site(x=1, y=2)],
                     solver_params_json='{"a": "' + "x" * 70_000 + '"}'),
      "solver_params_json: 70009 bytes of JSON exceed the limit of 65536")],
)
def test_invalid_argument_names_the_field(stub: pb_grpc.RoutePlannerStub, msg: pb.PlanRequest,
                                          needle: str) -> None:
    with pytest.raises(grpc.RpcError) as err:
        stub.SubmitJob(msg)
    assert err.value.code() == grpc.StatusCode.INVALID_ARGUMENT
    assert needle in err.value.details()


def test_not_found_and_not_ready(stub: pb_grpc.RoutePlannerStub, redis_client: redis.Redis) -> None:
    for call in (stub.GetJob, stub.GetResult, stub.CancelJob):
        with pytest.raises(grpc.RpcError) as err:
            call(pb.JobRef(job_id="nope"))
        assert err.value.code() == grpc.StatusCode.NOT_FOUND
    with pytest.raises(grpc.RpcError) as err:
        list(stub.WatchJob(pb.JobRef(job_id="nope")))
    assert err.value.code() == grpc.StatusCode.NOT_FOUND
    # A parked job's result is not ready.
    server, port, rep = build_server(make_settings(queue_name="dttgf-test-grpc-parked"), port=0,
                                     host="127.0.0.1")
    try:
        with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:
            s = pb_grpc.RoutePlannerStub(ch)
            job = s.SubmitJob(request(10, 3))
            with pytest.raises(grpc.RpcError) as err:
                s.GetResult(pb.ResultRequest(job_id=job.job_id))
            assert err.value.code() == grpc.StatusCode.FAILED_PRECONDITION
    finally:
        rep.stop_event.set()
        server.stop(grace=None)


@pytest.mark.parametrize(("n", "needle"), [
    (21, "sites: 21 sites exceed the limit of 20 for a job"),
    # Over the receive limit derived from max_sites (20 x 128 B + 1 MiB): refused by
    # gRPC before the message is parsed.
    (60_000, "Received message larger than max"),
])
def test_too_many_sites_is_resource_exhausted(redis_client: redis.Redis, n: int,
                                              needle: str) -> None:
    settings = make_settings(max_sites=20)
    assert settings.grpc_receive_limit() == 20 * 128 + 1024 * 1024
    server, port, rep = build_server(settings, port=0, host="127.0.0.1")
    try:
        with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:
            with pytest.raises(grpc.RpcError) as err:
                pb_grpc.RoutePlannerStub(ch).SubmitJob(request(n, 4))
            assert err.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
            assert needle in (err.value.details() or "")
    finally:
        rep.stop_event.set()
        server.stop(grace=None)


@pytest.mark.parametrize(("method", "streaming", "message"), [
    ("SubmitJob", False, "dttgf.v1.PlanRequest"),
    ("GetJob", False, "dttgf.v1.JobRef"),
    ("Plan", False, "dttgf.v1.PlanRequest"),
    ("WatchJob", True, "dttgf.v1.JobRef"),
])
def test_undecodable_bytes_are_invalid_argument(channel: grpc.Channel, method: str,
                                                streaming: bool, message: str) -> None:
    path = f"/{SERVICE_NAME}/{method}"
    # No serializers: the bytes go out as they are (a truncated length-delimited field).
    call = channel.unary_stream(path) if streaming else channel.unary_unary(path)
    with pytest.raises(grpc.RpcError) as err:
        out = call(b"\x0a\xff\xff", timeout=10)
        list(out) if streaming else None
    assert err.value.code() == grpc.StatusCode.INVALID_ARGUMENT, err.value
    assert f"request: not a valid {message} message" in (err.value.details() or "")


class Parked:
    """An in-process server whose jobs go to a queue no worker serves (they stay queued)."""

    def __init__(self, host: str = "127.0.0.1", **settings: object) -> None:
        self.settings = make_settings(queue_name="dttgf-test-grpc-parked", **settings)
        self.server, self.port, self.rep = build_server(self.settings, port=0, host=host)
        self.calls: list[grpc.Future] = []

    def stub(self, host: str = "127.0.0.1") -> pb_grpc.RoutePlannerStub:
        return pb_grpc.RoutePlannerStub(grpc.insecure_channel(f"{host}:{self.port}"))

    def watch(self, stub: pb_grpc.RoutePlannerStub, job_id: str) -> grpc.Future:
        """A WatchJob stream, open once its first update has come."""
        call = stub.WatchJob(pb.JobRef(job_id=job_id), timeout=60)
        self.calls.append(call)
        assert next(call).job.status == pb.JOB_STATUS_QUEUED
        return call

    def close(self) -> None:
        for c in self.calls:
            c.cancel()
        self.rep.stop_event.set()
        self.server.stop(grace=None)


def _refused(call: Iterator[pb.JobUpdate]) -> grpc.RpcError:
    with pytest.raises(grpc.RpcError) as err:
        next(call)
    assert err.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED, err.value
    return err.value


def test_streams_are_capped_and_unary_calls_keep_answering(redis_client: redis.Redis) -> None:
    # 8 threads: at most 8 // 2 = 4 long calls; one client may hold them all here.
    srv = Parked(grpc_threads=8, grpc_max_streams_per_peer=100)
    assert srv.settings.grpc_stream_limit() == 4
    try:
        stub = srv.stub()
        health = health_pb2_grpc.HealthStub(grpc.insecure_channel(f"127.0.0.1:{srv.port}"))
        stub.ListSolvers(pb.ListSolversRequest(), timeout=60)  # its imports, once
        jobs = [stub.SubmitJob(request(10, 20 + k)).job_id for k in range(5)]
        held = [srv.watch(stub, j) for j in jobs[:4]]
        t0 = time.monotonic()
        assert stub.GetJob(pb.JobRef(job_id=jobs[4]), timeout=2).status == \
            pb.JOB_STATUS_QUEUED
        assert stub.ListSolvers(pb.ListSolversRequest(), timeout=2).decoders
        assert health.Check(health_pb2.HealthCheckRequest(service=""), timeout=2)
        assert time.monotonic() - t0 < 2
        # The fifth long call is refused at once: a stream, and a synchronous Plan.
        t0 = time.monotonic()
        call = stub.WatchJob(pb.JobRef(job_id=jobs[4]), timeout=10)
        err = _refused(call)
        assert time.monotonic() - t0 < 2
        assert "grpc_max_streams = 4" in (err.details() or "")
        assert ("retry-after", "5") in tuple(call.trailing_metadata() or ())
        with pytest.raises(grpc.RpcError) as plan_err:
            stub.Plan(request(10, 30), timeout=10)
        assert plan_err.value.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
        # A stream the client gives up frees its slot, and so does one whose job ends.
        held[0].cancel()
        stub.CancelJob(pb.JobRef(job_id=jobs[1]))
        assert [u.job.status for u in held[1]][-1] == pb.JOB_STATUS_CANCELLED
        deadline = time.monotonic() + 5
        opened = 0
        while opened < 2:
            call = stub.WatchJob(pb.JobRef(job_id=jobs[4]), timeout=60)
            try:
                next(call)
            except grpc.RpcError as exc:
                assert exc.code() == grpc.StatusCode.RESOURCE_EXHAUSTED
                assert time.monotonic() < deadline, "a finished stream kept its slot"
                time.sleep(0.05)
                continue
            srv.calls.append(call)
            opened += 1
        _refused(stub.WatchJob(pb.JobRef(job_id=jobs[4]), timeout=10))
    finally:
        srv.close()


def test_one_client_gets_at_most_its_share_of_streams(redis_client: redis.Redis) -> None:
    # "localhost" binds 127.0.0.1 and ::1: two client addresses on one machine.
    srv = Parked(host="localhost", grpc_threads=8, grpc_max_streams_per_peer=2)
    try:
        v4, v6 = srv.stub("127.0.0.1"), srv.stub("[::1]")
        job = v4.SubmitJob(request(10, 40)).job_id
        srv.watch(v4, job)
        srv.watch(v4, job)
        err = _refused(v4.WatchJob(pb.JobRef(job_id=job), timeout=10))
        assert "grpc_max_streams_per_peer = 2" in (err.details() or "")
        assert "127.0.0.1" in (err.details() or "")
        # Another address has its own share, and unary calls are never counted.
        srv.watch(v6, job)
        assert v4.GetJob(pb.JobRef(job_id=job), timeout=2).job_id == job
    finally:
        srv.close()


def test_health_and_unavailable_when_redis_down(tmp_path: Path) -> None:
    port = free_port()
    proc = subprocess.Popen([redis_server_binary(), "--port", str(port), "--bind", "127.0.0.1",
                             "--save", "", "--appendonly", "no", "--dir", str(tmp_path)],
                            stdout=subprocess.DEVNULL)
    r = redis.Redis(port=port)
    for _ in range(100):
        try:
            r.ping()
            break
        except redis.ConnectionError:
            time.sleep(0.05)
    # Pretend a worker is alive on this private Redis.
    beat(r, "fake", 300)
    settings = make_settings(redis_url=f"redis://127.0.0.1:{port}/0", redis_socket_timeout_s=1)
    server, gport, rep = build_server(settings, port=0, host="127.0.0.1")
    rep.interval = 0.2
    try:
        with grpc.insecure_channel(f"127.0.0.1:{gport}") as ch:
            h = health_pb2_grpc.HealthStub(ch)
            resp = h.Check(health_pb2.HealthCheckRequest(service=SERVICE_NAME))
            assert resp.status == health_pb2.HealthCheckResponse.SERVING
            proc.terminate()
            proc.wait()
            deadline = time.monotonic() + 10
            while h.Check(health_pb2.HealthCheckRequest(service="")).status != \
                    health_pb2.HealthCheckResponse.NOT_SERVING:
                assert time.monotonic() < deadline
                time.sleep(0.1)
            with pytest.raises(grpc.RpcError) as err:
                pb_grpc.RoutePlannerStub(ch).SubmitJob(request(10, 5))
            assert err.value.code() == grpc.StatusCode.UNAVAILABLE
    finally:
        rep.stop_event.set()
        server.stop(grace=None)
        if proc.poll() is None:
            proc.terminate()


def test_reflection_lists_the_service(channel: grpc.Channel) -> None:
    stub = reflection_pb2_grpc.ServerReflectionStub(channel)
    reqs = iter([reflection_pb2.ServerReflectionRequest(list_services="")])
    names = {s.name for resp in stub.ServerReflectionInfo(reqs)
             for s in resp.list_services_response.service}
    assert SERVICE_NAME in names and "grpc.health.v1.Health" in names


def test_rest_and_grpc_share_jobs(stub: pb_grpc.RoutePlannerStub, client: TestClient,
                                  pool: WorkerPool) -> None:
    job = stub.SubmitJob(request(100, 6, time_limit_s=0.5))
    rest_view = client.get(f"/v1/jobs/{job.job_id}")
    assert rest_view.status_code == 200
    sites = [{"id": f"r{i}", "x": float(i % 10), "y": float(i // 10)} for i in range(50)]
    rest_job = client.post("/v1/jobs", json={"sites": sites, "time_limit_s": 0.5}).json()
    done = list(stub.WatchJob(pb.JobRef(job_id=rest_job["job_id"]), timeout=60))
    assert done[-1].job.status == pb.JOB_STATUS_SUCCEEDED
    assert stub.GetResult(pb.ResultRequest(job_id=rest_job["job_id"])).tour_ids[0] == "r0"
    list(stub.WatchJob(pb.JobRef(job_id=job.job_id), timeout=60))
    assert client.get(f"/v1/jobs/{job.job_id}/result").json()["n_sites"] == 100


def test_plan_and_list_solvers(stub: pb_grpc.RoutePlannerStub, pool: WorkerPool) -> None:
    res = stub.Plan(request(200, 7, time_limit_s=0.5), timeout=60)
    assert is_permutation(np.array(res.tour_indices), 200)
    from dttgf_core.decoders import DECODERS

    listed = stub.ListSolvers(pb.ListSolversRequest()).decoders
    assert [d.name for d in listed] == DECODERS.names()
    assert [d.stops for d in listed] == [DECODERS.stops(n) for n in DECODERS.names()]


def test_watch_notices_a_client_that_goes_away(stub: pb_grpc.RoutePlannerStub,
                                               pool: WorkerPool) -> None:
    job = stub.SubmitJob(request(2000, 8, time_limit_s=5))
    call = stub.WatchJob(pb.JobRef(job_id=job.job_id))
    first = next(call)
    assert first.job.job_id == job.job_id
    done = threading.Event()
    call.add_done_callback(lambda _: done.set())
    call.cancel()
    assert done.wait(5)
    assert call.code() == grpc.StatusCode.CANCELLED


def test_messages_carry_the_deterministic_mode() -> None:
    from app.grpc.server import result_msg, to_plan_request
    from app.service.schemas import PlanResult

    assert to_plan_request(request(5, 1, deterministic=True)).deterministic
    assert not to_plan_request(request(5, 1)).deterministic
    res = PlanResult(job_id="j", status="succeeded", tour=[0, 1, 2], tour_indices=[0, 1, 2],
                     length_m=3.0, n_sites=3, solver="softdist", decoder="ls", seed=0,
                     warmup=False, deterministic=True, timings={}, cache={})
    assert result_msg(res).deterministic


def _listening_addresses(port: int) -> set[str]:
    """Local addresses (hex, as the kernel lists them) of listening TCP sockets on ``port``."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        with open(table) as fh:
            for line in fh.readlines()[1:]:
                local, state = line.split()[1], line.split()[3]
                addr, hexport = local.split(":")
                if state == "0A" and int(hexport, 16) == port:
                    found.add(addr)
    return found


def test_grpc_listens_on_the_configured_host_only(redis_client: redis.Redis) -> None:
    server, port, rep = build_server(make_settings(grpc_host="127.0.0.1"), port=0)
    try:
        # 127.0.0.1 as /proc/net/tcp writes it (little-endian), plain or IPv4-mapped in
        # tcp6 (gRPC may open a dual-stack socket), and nothing else: no 0.0.0.0 or [::]
        # socket that every interface would reach.
        found = _listening_addresses(port)
        assert found and found <= {"0100007F", "0000000000000000FFFF00000100007F"}, found
    finally:
        rep.stop_event.set()
        server.stop(grace=0)


@pytest.mark.parametrize(("host", "other"), [("127.0.0.1", "127.0.0.2"), ("::1", "127.0.0.1")])
def test_a_server_process_listens_on_grpc_host_only(redis_client: redis.Redis, host: str,
                                                     other: str) -> None:
    """``python -m app.grpc`` (as ``dttgf serve`` and the image run it) with
    DTTGF_GRPC_HOST: its one listening socket is on that address, and another local
    address of the machine is refused (a [::] or 0.0.0.0 socket would answer it)."""
    port = free_port()
    env = {**os.environ, **ENV, "DTTGF_GRPC_HOST": host, "DTTGF_GRPC_PORT": str(port)}
    p = subprocess.Popen([sys.executable, "-m", "app.grpc"], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        target = f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
        with grpc.insecure_channel(target) as ch:
            grpc.channel_ready_future(ch).result(timeout=60)
        assert listening_addresses(p.pid) == {(host, port)}
        assert refuses(other, port)
    finally:
        p.terminate()
        p.wait(timeout=10)


def test_results_warn_about_a_swapped_site(stub: pb_grpc.RoutePlannerStub, client: TestClient,
                                           pool: WorkerPool) -> None:
    """The issue's case: one site with lat and lon swapped is planned (a tour of
    thousands of km) and the result says which site and why, over gRPC and REST."""
    rng = np.random.default_rng(9)
    sites = [pb.Site(id=f"t{i}", lat=59.33 + float(a), lon=18.06 + float(b))
             for i, (a, b) in enumerate(rng.normal(0, 0.02, (30, 2)))]
    sites[4].lat, sites[4].lon = sites[4].lon, sites[4].lat
    res = stub.Plan(pb.PlanRequest(sites=sites, time_limit_s=0.5), timeout=60)
    assert res.length_m > 10_000_000
    [w] = res.warnings
    assert (w.code, w.site, w.row) == ("lat_lon_swapped", "t4", 4)
    assert w.detail.startswith("sites[4] (id 't4') at lat 18.")
    body = client.get(f"/v1/jobs/{res.job_id}/result").json()
    assert body["warnings"] == [{"code": "lat_lon_swapped", "site": "t4", "row": 4,
                                 "detail": w.detail}]
    # A compact request has none.
    clean = stub.Plan(request(30, 10, time_limit_s=0.3), timeout=60)
    assert list(clean.warnings) == []
