"""Operations (issue 19, part B): metrics, request ids and logs, gzip, worker liveness and
the admission totals, against the real Redis (multiprocess metrics and several API
processes are in test_serve.py)."""

from __future__ import annotations

import contextlib
import json
import logging
import re
import signal
import socket
import sys
import threading
import time
from pathlib import Path

import grpc
import pytest
import redis
import yaml
from fastapi.testclient import TestClient
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from prometheus_client import REGISTRY
from prometheus_client.metrics import MetricWrapperBase

from app.api.main import create_app
from app.core.logging import configure_logging
from app.grpc.gen.dttgf.v1 import route_planner_pb2 as pb
from app.grpc.gen.dttgf.v1 import route_planner_pb2_grpc as pb_grpc
from app.grpc.server import build_server
from app.service import metrics
from app.service.access import KeyLimits, KeyRegistry
from app.service.admission import Admission
from app.service.store import (
    API_KEY_NAMES,
    API_KEYS,
    RELEASE_QUEUED_LUA,
    as_text,
    beat,
    forget_worker,
    queued_keys,
    workers_alive,
)
from tests.app.conftest import WorkerPool, make_settings

SITES = [{"x": 0.0, "y": 0.0}, {"x": 900.0, "y": 0.0}, {"x": 900.0, "y": 700.0}]


def sample(name: str, **labels: str) -> float:
    """This process's value of one series (0 when it has none yet)."""
    return REGISTRY.get_sample_value(name, labels) or 0.0


def scraped(text: str, name: str, **labels: str) -> float:
    """The value of one series in a /metrics exposition."""
    want = ",".join(f'{k}="{v}"' for k, v in sorted(labels.items()))
    for line in text.splitlines():
        if line.startswith("#") or " " not in line:
            continue
        series, value = line.rsplit(" ", 1)
        m = re.fullmatch(r"([^{]+)(?:\{(.*)\})?", series)
        if m is None or m.group(1) != name:
            continue
        got = ",".join(sorted((m.group(2) or "").split(","))) if m.group(2) else ""
        if got == want:
            return float(value)
    raise AssertionError(f"no {name}{{{want}}} in /metrics")


def scraped_delta(before: str, after: str, name: str, **labels: str) -> float:
    """How much one series grew between two /metrics expositions (a series absent from
    one counts as 0 there)."""
    values = []
    for text in (before, after):
        try:
            values.append(scraped(text, name, **labels))
        except AssertionError:
            values.append(0.0)
    return values[1] - values[0]


# ------------------------------------------------------------------ metrics
def test_metrics_count_requests_by_route_template_and_status(redis_client: redis.Redis
                                                             ) -> None:
    s = make_settings(queue_name="dttgf-test-ops-metrics")
    with TestClient(create_app(s)) as c:
        before = c.get("/metrics").text
        job = c.post("/v1/jobs", json={"sites": SITES}).json()["job_id"]
        assert c.get(f"/v1/jobs/{job}").status_code == 200
        assert c.get(f"/v1/jobs/{'0' * 32}").status_code == 404
        assert c.get("/no/such/route").status_code == 404
        assert c.get("/console/console.js").status_code == 200
        resp = c.get("/metrics")
        assert resp.status_code == 200
        assert resp.headers["content-type"].startswith("text/plain")
        after = resp.text

    def delta(name: str, **labels: str) -> float:
        return scraped_delta(before, after, name, **labels)

    assert delta("dttgf_http_requests_total", method="POST", route="/v1/jobs",
                 status="202") == 1
    # Templates, not paths: one series for every job id, one for paths no route matches.
    assert delta("dttgf_http_requests_total", method="GET", route="/v1/jobs/{job_id}",
                 status="200") == 1
    assert delta("dttgf_http_requests_total", method="GET", route="/v1/jobs/{job_id}",
                 status="404") == 1
    assert delta("dttgf_http_requests_total", method="GET", route="unmatched",
                 status="404") == 1
    assert delta("dttgf_http_requests_total", method="GET", route="/console/{path}",
                 status="200") == 1
    assert job not in after
    assert delta("dttgf_submit_duration_seconds_count", outcome="ok") == 1
    assert delta("dttgf_http_request_duration_seconds_count", method="POST",
                 route="/v1/jobs") == 1
    # Read from Redis at scrape time: the job just queued is counted.
    assert scraped(after, "dttgf_jobs", status="queued") >= 1
    assert scraped(after, "dttgf_queue_depth", queue="dttgf-test-ops-metrics") >= 1
    assert scraped(after, "dttgf_redis_up") == 1
    assert scraped(after, "dttgf_workers") == len(workers_alive(redis_client))


def test_a_refused_submit_counts_as_a_limit_hit(redis_client: redis.Redis) -> None:
    redis_client.delete(*queued_keys())
    s = make_settings(queue_name="dttgf-test-ops-limits", max_queued_jobs=1)
    hits = sample("dttgf_limits_hit_total", limit="queued_jobs")
    refused = sample("dttgf_submit_duration_seconds_count", outcome="QueueFullError")
    try:
        with TestClient(create_app(s)) as c:
            assert c.post("/v1/jobs", json={"sites": SITES}).status_code == 202
            assert c.post("/v1/jobs", json={"sites": SITES}).status_code == 503
            assert c.post("/v1/jobs", json={"sites": SITES}).status_code == 503
    finally:
        redis_client.delete(*queued_keys())
    assert sample("dttgf_limits_hit_total", limit="queued_jobs") == hits + 2
    assert sample("dttgf_submit_duration_seconds_count",
                  outcome="QueueFullError") == refused + 2


def test_grpc_calls_are_counted_with_their_code_and_answer_a_request_id(
        redis_client: redis.Redis) -> None:
    server, port, reporter = build_server(make_settings(queue_name="dttgf-test-ops-grpc"),
                                          port=0, host="127.0.0.1")
    ok = sample("dttgf_grpc_requests_total", method="/dttgf.v1.RoutePlanner/SubmitJob",
                code="OK")
    missing = sample("dttgf_grpc_requests_total", method="/dttgf.v1.RoutePlanner/GetJob",
                     code="NOT_FOUND")
    try:
        with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:
            stub = pb_grpc.RoutePlannerStub(ch)
            req = pb.PlanRequest(sites=[pb.Site(x=s["x"], y=s["y"]) for s in SITES])
            _, call = stub.SubmitJob.with_call(req, metadata=(("x-request-id", "grpc-req-1"),))
            assert ("x-request-id", "grpc-req-1") in tuple(call.initial_metadata())
            with pytest.raises(grpc.RpcError) as err:
                stub.GetJob(pb.JobRef(job_id="0" * 32))
            assert err.value.code() == grpc.StatusCode.NOT_FOUND
    finally:
        reporter.stop_event.set()
        server.stop(grace=None)
    assert sample("dttgf_grpc_requests_total", method="/dttgf.v1.RoutePlanner/SubmitJob",
                  code="OK") == ok + 1
    assert sample("dttgf_grpc_requests_total", method="/dttgf.v1.RoutePlanner/GetJob",
                  code="NOT_FOUND") == missing + 1
    assert sample("dttgf_grpc_request_duration_seconds_count",
                  method="/dttgf.v1.RoutePlanner/SubmitJob") >= 1


# ------------------------------------------------------------------ request ids and logs
def test_request_ids_are_kept_when_tame_and_made_otherwise(client: TestClient) -> None:
    assert client.get("/healthz", headers={"X-Request-ID": "abc-123"}).headers[
        "x-request-id"] == "abc-123"
    made = client.get("/healthz").headers["x-request-id"]
    assert re.fullmatch(r"[0-9a-f]{32}", made)
    # Anything that could forge a log line or a header is replaced.
    bad = client.get("/healthz", headers={"X-Request-ID": 'x" {"level": "ERROR"'})
    assert re.fullmatch(r"[0-9a-f]{32}", bad.headers["x-request-id"])
    assert client.get("/healthz").headers["x-request-id"] != made


def test_json_log_lines_carry_the_request_and_job_ids_and_no_coordinates_or_keys(
        redis_client: redis.Redis, capfd: pytest.CaptureFixture[str]) -> None:
    s = make_settings(queue_name="dttgf-test-ops-logs", log_format="json")
    # A real key (the service is then closed): its value must never reach a log line.
    key = KeyRegistry(redis_client).add("ops-logs")
    secret = f"Bearer {key}"
    sites = [{"x": 123456.789, "y": 4321.5}, {"x": 1.25, "y": 98765.4321},
             {"x": 5.5, "y": 6.5}]
    try:
        with TestClient(create_app(s)) as c:
            capfd.readouterr()
            resp = c.post("/v1/jobs", json={"sites": sites},
                          headers={"X-Request-ID": "req-logs-1", "Authorization": secret})
            assert resp.status_code == 202
            job = resp.json()["job_id"]
            bad = c.post("/v1/jobs", json={"sites": [*sites, {"x": 1e300, "y": 2}]},
                         headers={"X-Request-ID": "req-logs-2", "Authorization": secret})
            assert bad.status_code == 422
            err = capfd.readouterr().err
    finally:
        # The suite shares one Redis DB: the rest of it runs open (no key).
        redis_client.delete(API_KEYS, API_KEY_NAMES)
    lines = [json.loads(x) for x in err.splitlines() if x.startswith("{")]
    access = [x for x in lines if x["logger"] == "dttgf.access"]
    [submit] = [x for x in access if x["request_id"] == "req-logs-1"]
    assert submit["job_id"] == job and submit["status"] == 202
    assert submit["method"] == "POST" and submit["route"] == "/v1/jobs"
    assert submit["duration_ms"] > 0 and submit["level"] == "INFO"
    [refused] = [x for x in access if x["request_id"] == "req-logs-2"]
    assert refused["status"] == 422 and refused["job_id"] is None
    for text in ("123456.789", "98765.4321", "4321.5", key, "Bearer", "1e+300"):
        assert text not in err


def test_text_logs_name_the_ids_too(redis_client: redis.Redis,
                                    capfd: pytest.CaptureFixture[str]) -> None:
    with TestClient(create_app(make_settings(log_format="text"))) as c:
        capfd.readouterr()
        c.get(f"/v1/jobs/{'0' * 32}", headers={"X-Request-ID": "req-text-1"})
        err = capfd.readouterr().err
    [line] = [x for x in err.splitlines() if "req-text-1" in x]
    assert "dttgf.access GET /v1/jobs/{job_id} 404" in line
    assert f"[request_id=req-text-1 job_id={'0' * 32}]" in line


# ------------------------------------------------------------------ gzip
def test_large_responses_are_gzipped_small_ones_are_not(client: TestClient) -> None:
    big = client.get("/v1/solvers", headers={"Accept-Encoding": "gzip"})
    assert big.status_code == 200 and big.headers.get("content-encoding") == "gzip"
    assert int(big.headers["content-length"]) < len(big.content)  # decoded by httpx
    assert big.json()["solvers"]
    small = client.get("/healthz", headers={"Accept-Encoding": "gzip"})
    assert "content-encoding" not in small.headers and small.json() == {"status": "ok"}
    # Only for clients that ask.
    plain = client.get("/v1/solvers", headers={"Accept-Encoding": "identity"})
    assert "content-encoding" not in plain.headers
    assert plain.json() == big.json()


def test_gzip_can_be_turned_off(redis_client: redis.Redis) -> None:
    with TestClient(create_app(make_settings(gzip_min_bytes=0))) as c:
        resp = c.get("/v1/solvers", headers={"Accept-Encoding": "gzip"})
        assert "content-encoding" not in resp.headers


# ------------------------------------------------------------------ worker liveness
def test_a_worker_drops_out_of_the_live_set_after_its_ttl(redis_client: redis.Redis) -> None:
    beat(redis_client, "ops-test-short", 0.5)
    beat(redis_client, "ops-test-long", 60)
    assert {"ops-test-short", "ops-test-long"} <= set(workers_alive(redis_client))
    time.sleep(0.8)
    alive = set(workers_alive(redis_client))
    assert "ops-test-short" not in alive and "ops-test-long" in alive
    # Pruned, not only hidden: the set holds live workers only.
    assert redis_client.zscore("dttgf:workers", "ops-test-short") is None
    forget_worker(redis_client, "ops-test-long")
    assert "ops-test-long" not in workers_alive(redis_client)


def test_a_killed_worker_drops_out_after_its_ttl(redis_client: redis.Redis) -> None:
    pool = WorkerPool(redis_client)
    before = set(workers_alive(redis_client))
    proc = pool.start()
    try:
        [name] = set(workers_alive(redis_client)) - before
        assert f"-{proc.pid}-" in name
        proc.send_signal(signal.SIGKILL)  # no clean stop: its beats just end
        proc.wait(timeout=10)
        killed = time.monotonic()
        # Still listed until its last beat lapses (its deadline is in the future).
        expires = redis_client.zscore("dttgf:workers", name)
        assert expires is not None and expires > float(redis_client.time()[0]) - 1
        while name in workers_alive(redis_client):
            # Heartbeat TTL: max(3 s, lease_ttl_s = 2 s in the tests), plus a margin.
            assert time.monotonic() - killed < 6, "a dead worker stayed in the live set"
            time.sleep(0.1)
    finally:
        pool.stop()


# ------------------------------------------------------------------ admission totals
_SIZES = st.tuples(st.integers(1, 100_000), st.sampled_from([0.5, 1.0, 2.0, 10.0, 3600.0]))


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ops=st.lists(st.tuples(st.booleans(), st.integers(0, 7), _SIZES), max_size=30))
def test_the_queued_totals_match_the_members(redis_client: redis.Redis,
                                             ops: list[tuple[bool, int, tuple[int, float]]]
                                             ) -> None:
    """Admitting (forced) and releasing jobs in any order, re-admitting one already
    queued or releasing one that is not: the O(1) totals equal the sums over the members."""
    redis_client.delete(*queued_keys())
    s = make_settings(max_queued_jobs=1_000_000)
    adm = Admission(redis_client, s)
    release = redis_client.register_script(RELEASE_QUEUED_LUA)
    for add, k, (n, tl) in ops:
        job = f"{k:032x}"
        if add:
            adm.admit(job, n, tl, force=True)
        else:
            release(keys=list(queued_keys()), args=[job])
    zset, sizes, totals = queued_keys()
    members = {as_text(k): as_text(v).split() for k, v in redis_client.hgetall(sizes).items()}
    assert set(members) == {as_text(m) for m in redis_client.zrange(zset, 0, -1)}  # type: ignore[arg-type]
    got = {as_text(k): float(v) for k, v in redis_client.hgetall(totals).items()}
    want_n = sum(int(a) for a, _ in members.values())
    want_tl = sum(float(b) for _, b in members.values())
    want_work = sum(int(a) * float(b) for a, b in members.values())
    if ops:
        assert got["count"] == len(members)
        assert got["n"] == want_n
        assert got["tl"] == pytest.approx(want_tl)
        assert got["work"] == pytest.approx(want_work)
    redis_client.delete(*queued_keys())


def test_a_key_refused_before_routing_is_counted_under_its_route(
        redis_client: redis.Redis, capfd: pytest.CaptureFixture[str]) -> None:
    s = make_settings(queue_name="dttgf-test-ops-refused", log_format="json")
    keys = KeyRegistry(redis_client)
    name = f"ops-refused-{time.time_ns()}"
    key = keys.add(name, KeyLimits(rate="2/minute"))
    h = {"Authorization": f"Bearer {key}"}
    try:
        with TestClient(create_app(s)) as c:
            before = c.get("/metrics").text
            job = c.post("/v1/jobs", json={"sites": SITES}, headers=h).json()["job_id"]
            assert c.get(f"/v1/jobs/{job}", headers=h).status_code == 200
            # The window is full: refused by the rate in Redis, which this process then
            # remembers. Revoked, the key would get a 401 from anything but the
            # middleware that refuses it before routing: the 429s are that middleware's.
            assert c.post("/v1/jobs", json={"sites": SITES}, headers=h).status_code == 429
            keys.revoke(name)
            capfd.readouterr()
            assert c.post("/v1/jobs", json={"sites": SITES}, headers=h).status_code == 429
            assert c.get(f"/v1/jobs/{job}", headers={**h, "X-Request-ID": "refused-get"}
                         ).status_code == 429
            err = capfd.readouterr().err
            after = c.get("/metrics").text
    finally:
        redis_client.delete(API_KEYS, API_KEY_NAMES)
        for h_ in logging.getLogger().handlers:
            if getattr(h_, "_dttgf", False) and isinstance(h_, logging.StreamHandler):
                h_.setStream(sys.__stderr__)

    def delta(name: str, **labels: str) -> float:
        return scraped_delta(before, after, name, **labels)

    assert delta("dttgf_http_requests_total", method="POST", route="/v1/jobs",
                 status="429") == 2
    assert delta("dttgf_http_requests_total", method="GET", route="/v1/jobs/{job_id}",
                 status="429") == 1
    assert delta("dttgf_http_requests_total", method="POST", route="unmatched",
                 status="429") == 0
    lines = [json.loads(x) for x in err.splitlines() if x.startswith("{")]
    (line,) = [x for x in lines if x.get("request_id") == "refused-get"
               and x["logger"] == "dttgf.access"]
    assert line["route"] == "/v1/jobs/{job_id}" and line["job_id"] == job
    assert line["status"] == 429


# ------------------------------------------------------------------ gRPC: logs and gzip
def test_grpc_access_lines_carry_the_ids_and_no_coordinates_or_keys(
        redis_client: redis.Redis, capfd: pytest.CaptureFixture[str]) -> None:
    configure_logging("json", "INFO")
    key = KeyRegistry(redis_client).add("ops-grpc-logs")
    server, port, reporter = build_server(make_settings(queue_name="dttgf-test-ops-glogs"),
                                          port=0, host="127.0.0.1")
    sites = [pb.Site(x=123456.789, y=4321.5), pb.Site(x=1.25, y=98765.4321),
             pb.Site(x=5.5, y=6.5)]
    try:
        with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:
            stub = pb_grpc.RoutePlannerStub(ch)
            auth = ("authorization", f"Bearer {key}")
            capfd.readouterr()
            job = stub.SubmitJob(pb.PlanRequest(sites=sites), metadata=(
                auth, ("x-request-id", "greq-logs-1")))
            stub.GetJob(pb.JobRef(job_id=job.job_id), metadata=(
                auth, ("x-request-id", "greq-logs-2")))
            with pytest.raises(grpc.RpcError):
                stub.SubmitJob(pb.PlanRequest(sites=[*sites, pb.Site(x=1e300, y=2)]),
                               metadata=(auth, ("x-request-id", "greq-logs-3")))
            err = capfd.readouterr().err
    finally:
        reporter.stop_event.set()
        server.stop(grace=None)
        redis_client.delete(API_KEYS, API_KEY_NAMES)
        # The handler writes to the capture's stream, which closes with this test.
        for h in logging.getLogger().handlers:
            if getattr(h, "_dttgf", False) and isinstance(h, logging.StreamHandler):
                h.setStream(sys.__stderr__)
    lines = [json.loads(x) for x in err.splitlines() if x.startswith("{")]
    access = {x["request_id"]: x for x in lines if x["logger"] == "dttgf.access"}
    assert access["greq-logs-1"]["job_id"] == job.job_id
    assert access["greq-logs-1"]["route"] == "/dttgf.v1.RoutePlanner/SubmitJob"
    assert access["greq-logs-1"]["status"] == "OK"
    assert access["greq-logs-2"]["job_id"] == job.job_id
    assert access["greq-logs-3"]["status"] == "INVALID_ARGUMENT"
    assert access["greq-logs-3"]["job_id"] is None
    for text in ("123456.789", "98765.4321", "4321.5", key, "Bearer", "1e+300"):
        assert text not in err


class ByteCounter:
    """A TCP relay to ``port`` on loopback that counts the bytes the server sends back:
    what gRPC put on the wire, framing included (the client decompresses what it gets)."""

    def __init__(self, port: int) -> None:
        self.upstream = port
        self.down = 0
        self.lock = threading.Lock()
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self.sock.accept()
            except OSError:
                return
            server = socket.create_connection(("127.0.0.1", self.upstream))
            threading.Thread(target=self._pump, args=(client, server, False),
                             daemon=True).start()
            threading.Thread(target=self._pump, args=(server, client, True),
                             daemon=True).start()

    def _pump(self, src: socket.socket, dst: socket.socket, count: bool) -> None:
        try:
            while data := src.recv(65536):
                if count:
                    with self.lock:
                        self.down += len(data)
                dst.sendall(data)
        except OSError:
            pass
        finally:
            for s in (src, dst):
                with contextlib.suppress(OSError):
                    s.shutdown(socket.SHUT_RDWR)

    def close(self) -> None:
        self.sock.close()


def grpc_bytes_down(min_bytes: int, options: tuple = ()) -> tuple[int, int]:
    """(bytes the server sent for one ListSolvers call on a fresh channel, the answer's
    serialized size), with ``gzip_min_bytes`` = ``min_bytes``."""
    server, port, reporter = build_server(
        make_settings(queue_name="dttgf-test-ops-ggzip", gzip_min_bytes=min_bytes),
        port=0, host="127.0.0.1")
    relay = ByteCounter(port)
    try:
        with grpc.insecure_channel(f"127.0.0.1:{relay.port}", options=options) as ch:
            answer = pb_grpc.RoutePlannerStub(ch).ListSolvers(pb.ListSolversRequest(),
                                                              timeout=10)
            assert answer.solvers and answer.decoders  # decompressed by the client
    finally:
        reporter.stop_event.set()
        server.stop(grace=None)
        relay.close()
    with relay.lock:
        return relay.down, answer.ByteSize()


def test_large_grpc_answers_are_gzipped_small_ones_are_not() -> None:
    plain, size = grpc_bytes_down(0)  # off: the answer goes whole
    assert size >= 1024 and plain > size
    framing = plain - size  # HTTP/2 settings, headers, trailers
    sent, _ = grpc_bytes_down(1024)
    assert sent - framing < 0.6 * size
    # From the threshold on only: one byte short of it, the answer goes whole.
    sent, _ = grpc_bytes_down(size + 1)
    assert sent > size
    # A client that accepts no compression (bit 0 alone: identity) gets it whole, and
    # no error.
    sent, _ = grpc_bytes_down(1024, (("grpc.compression_enabled_algorithms_bitset", 1),))
    assert sent > size


# ------------------------------------------------------------------ dashboard
ROOT = Path(__file__).resolve().parents[2]


def exported_series(r: redis.Redis) -> dict[str, set[str]]:
    """Label names by series name, of what ``/metrics`` serves in one process: the
    metrics :func:`app.service.metrics.registry` forwards (a counter as ``_total``, a
    histogram as ``_bucket`` with ``le``, ``_count`` and ``_sum``) and the gauges the Redis
    collector reads at scrape time."""
    out: dict[str, set[str]] = {}
    for c in metrics.registry(r, make_settings())._collector_to_names:
        m = getattr(c, "metric", None)
        if isinstance(m, MetricWrapperBase):
            names = set(m._labelnames)
            if m._type == "counter":
                out[f"{m._name}_total"] = names
            elif m._type == "histogram":
                out[f"{m._name}_bucket"] = names | {"le"}
                out[f"{m._name}_count"] = out[f"{m._name}_sum"] = names
            else:
                out[m._name] = names
        else:
            for fam in c.collect():
                out[fam.name] = {k for smp in fam.samples for k in smp.labels}
    return out


_GROUPING = re.compile(r"\b(?:by|without|on|ignoring|group_left|group_right)\s*\(([^)]*)\)")
_MATCHER = re.compile(r"(\w+)\s*(?:=~|!~|!=|=)\s*\"")
_SELECTOR = re.compile(r"\b(dttgf_\w+)\s*(\{[^}]*\})?")


def dashboard_problems(dash: dict, series: dict[str, set[str]]) -> list[str]:
    """What in the Grafana dashboard ``dash`` queries nothing the service exports: a
    ``dttgf_`` series it does not serve, a label matcher, grouping or legend label that
    series lacks (a query that would draw an empty or unlabelled panel)."""
    problems = []
    targets = [(p.get("title"), t) for p in dash.get("panels", ())
               for t in p.get("targets", ())]
    if not targets:
        problems.append("no panel has a query")
    for title, t in targets:
        expr = t.get("expr", "")
        found = _SELECTOR.findall(expr)
        if not found:
            problems.append(f"{title}: {expr!r} queries no dttgf_ series")
        known: set[str] = set()
        for name, braces in found:
            if name not in series:
                problems.append(f"{title}: {name} is no series of the service")
                continue
            known |= series[name]
            for label in _MATCHER.findall(braces or ""):
                if label not in series[name]:
                    problems.append(f"{title}: {name} has no label {label!r}")
        groups = [x.strip() for g in _GROUPING.findall(expr) for x in g.split(",")]
        for label in groups:
            if label and label not in known:
                problems.append(f"{title}: {expr!r} groups by {label!r}, which no series "
                                "in it has")
        # A legend can name only what the outermost aggregation kept.
        shown = {x for x in groups if x and x != "le"} if groups else known
        for label in re.findall(r"\{\{\s*(\w+)\s*\}\}", t.get("legendFormat", "")):
            if label not in shown:
                problems.append(f"{title}: legend {label!r} is not a label of {expr!r}")
    return problems


def test_the_dashboard_queries_series_and_labels_the_service_exports(
        redis_client: redis.Redis) -> None:
    series = exported_series(redis_client)
    assert {"dttgf_redis_up", "dttgf_workers", "dttgf_jobs",
            "dttgf_http_requests_total"} <= series.keys()
    dash = json.loads((ROOT / "docker" / "grafana" / "dttgf.json").read_text())
    assert len([t for p in dash["panels"] for t in p.get("targets", ())]) >= 10
    assert dashboard_problems(dash, series) == []


@pytest.mark.parametrize(("old", "new"), [
    ("dttgf_http_requests_total", "dttgf_http_request_total"),        # a misspelt name
    ("dttgf_jobs_ended_total", "dttgf_jobs_ended_bucket"),            # no such suffix
    ('{outcome="ok"}', '{result!="ok"}'),                              # matcher label
    ("sum by (method, code)", "sum by (method, status)"),              # grouping label
    ("sum by (cache)", "sum by (cache, le)"),                          # le of a counter
])
def test_the_dashboard_check_finds_a_broken_query(redis_client: redis.Redis, old: str,
                                                  new: str) -> None:
    series = exported_series(redis_client)
    dash = json.loads((ROOT / "docker" / "grafana" / "dttgf.json").read_text())
    target = next(t for p in dash["panels"] for t in p.get("targets", ())
                  if old in t["expr"])
    target["expr"] = target["expr"].replace(old, new)
    assert dashboard_problems(dash, series)


def test_the_dashboard_check_finds_a_legend_label_the_query_dropped(
        redis_client: redis.Redis) -> None:
    series = exported_series(redis_client)
    dash = json.loads((ROOT / "docker" / "grafana" / "dttgf.json").read_text())
    target = next(t for p in dash["panels"] for t in p.get("targets", ())
                  if t["expr"].startswith("sum by (outcome)"))
    target["legendFormat"] = "{{outcome}} {{le}}"
    assert dashboard_problems(dash, series)


def test_prometheus_scrapes_the_compose_api_service() -> None:
    prom = yaml.safe_load((ROOT / "docker" / "prometheus.yml").read_text())
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    job = next(j for j in prom["scrape_configs"] if j["job_name"] == "dttgf")
    assert job["metrics_path"] == "/metrics"
    (target,) = [t for sc in job["static_configs"] for t in sc["targets"]]
    host, port = target.split(":")
    command = compose["services"][host]["command"]
    assert command[command.index("--port") + 1] == port
