"""The API features of the web console, end to end over REST and gRPC (real Redis, real
workers): the best tour so far, the recent-jobs list, and site files parsed by the
planner's readers."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator

import grpc
import numpy as np
import pytest
import redis
from fastapi.testclient import TestClient

from app.api.main import create_app
from app.grpc.gen.dttgf.v1 import route_planner_pb2 as pb
from app.grpc.gen.dttgf.v1 import route_planner_pb2_grpc as pb_grpc
from app.grpc.server import build_server
from app.service.listing import encode_cursor, list_jobs
from app.service.store import JOBS, best_key, job_key, sites_key
from tests.app.conftest import WorkerPool, make_settings, wait_status
from tests.naive import is_permutation

TERMINAL = {"succeeded", "failed", "cancelled"}


def planar_sites(n: int, seed: int) -> tuple[np.ndarray, list[dict]]:
    pts = np.random.default_rng(seed).random((n, 2)) * 5000.0
    return pts, [{"id": f"p{i}", "x": float(x), "y": float(y)} for i, (x, y) in enumerate(pts)]


def closed_length(pts: np.ndarray, tour: list[int]) -> float:
    p = pts[tour + tour[:1]]
    return float(np.hypot(*np.diff(p, axis=0).T).sum())


def is_problem(resp, status: int) -> dict:
    assert resp.status_code == status, resp.text
    assert resp.headers["content-type"].startswith("application/problem+json")
    return resp.json()


@pytest.fixture(scope="module")
def parked(redis_client: redis.Redis) -> Iterator[TestClient]:
    # A queue no worker serves: these jobs stay queued, which is all a list needs.
    s = make_settings(queue_name="dttgf-test-console", max_sites=500,
                      max_body_bytes=200_000)
    with TestClient(create_app(s)) as c:
        yield c


# ----------------------------------------------------------------- best tour so far
def test_best_tour_while_running_then_the_result(client: TestClient, pool: WorkerPool) -> None:
    pts, sites = planar_sites(2000, 11)
    resp = client.post("/v1/jobs", json={"sites": sites, "home": "p5", "time_limit_s": 4,
                                         "seed": 1})
    job_id = resp.json()["job_id"]
    deadline = time.monotonic() + 60
    seen = None
    while time.monotonic() < deadline:
        view = client.get(f"/v1/jobs/{job_id}").json()
        if view["progress"]["tour_version"] > 0 and view["status"] == "running":
            best = client.get(f"/v1/jobs/{job_id}/best")
            after = client.get(f"/v1/jobs/{job_id}").json()
            assert best.status_code == 200, best.text
            seen = best.json()
            if seen["status"] != "running":
                continue  # it finished in between: try again on a fresh view
            # Its version is the one progress announced (or a later one published since).
            assert view["progress"]["tour_version"] <= seen["version"] \
                <= after["progress"]["tour_version"]
            break
        assert view["status"] not in TERMINAL, f"finished before a tour was seen: {view}"
        time.sleep(0.05)
    assert seen is not None and seen["status"] == "running", "no best tour while running"
    tour = seen["tour_indices"]
    assert is_permutation(tour, 2000) and tour[0] == 5  # from home, like the result
    assert seen["stage"] in ("warmup", "decode")
    # Planar sites are metres: the published length is the tour's own.
    assert seen["length_m"] == pytest.approx(closed_length(pts, tour), rel=1e-6)

    final = wait_status(client, job_id, TERMINAL, timeout=60)
    assert final["status"] == "succeeded"
    res = client.get(f"/v1/jobs/{job_id}/result").json()
    best = client.get(f"/v1/jobs/{job_id}/best").json()
    assert best["tour_indices"] == res["tour_indices"]
    assert best["length_m"] == res["length_m"] and best["stage"] == "done"
    version = final["progress"]["tour_version"]
    assert best["version"] == version >= seen["version"]
    # Throttled: at most one tour a second (DTTGF_BEST_TOUR_INTERVAL_S, default 1), plus
    # the one at the end of the decode stage; unthrottled, ls reports dozens.
    assert version <= 4 / 1.0 + 2


def test_best_tour_errors(parked: TestClient, client: TestClient) -> None:
    _, sites = planar_sites(20, 1)
    job_id = parked.post("/v1/jobs", json={"sites": sites}).json()["job_id"]
    body = is_problem(parked.get(f"/v1/jobs/{job_id}/best"), 409)
    assert "no best tour has been published yet" in body["detail"]
    assert "tour_version" in body["detail"]
    body = is_problem(parked.get(f"/v1/jobs/{'0' * 32}/best"), 404)
    assert "no job" in body["detail"]


def test_a_finished_job_without_published_tours_has_version_one(
        client: TestClient, redis_client: redis.Redis, pool: WorkerPool) -> None:
    # Three sites: the pipeline's trivial path, which reports no tour.
    sites = [{"x": 0.0, "y": 0.0}, {"x": 5.0, "y": 0.0}, {"x": 5.0, "y": 5.0}]
    job_id = client.post("/v1/jobs", json={"sites": sites, "time_limit_s": 1}).json()["job_id"]
    wait_status(client, job_id, TERMINAL)
    assert not redis_client.exists(best_key(job_id))
    best = client.get(f"/v1/jobs/{job_id}/best").json()
    res = client.get(f"/v1/jobs/{job_id}/result").json()
    assert best["version"] == 1 and best["tour_indices"] == res["tour_indices"]


# ----------------------------------------------------------------- recent jobs
def _page(c: TestClient, limit: int, cursor: str | None) -> dict:
    params: dict[str, object] = {"limit": limit}
    if cursor is not None:
        params["cursor"] = cursor
    resp = c.get("/v1/jobs", params=params)
    assert resp.status_code == 200, resp.text
    return resp.json()


def test_pages_are_stable_while_new_jobs_arrive(parked: TestClient) -> None:
    _, sites = planar_sites(10, 2)
    originals = [parked.post("/v1/jobs", json={"sites": sites}).json()["job_id"]
                 for _ in range(9)]
    listed: list[dict] = []
    cursor = None
    newer: list[str] = []
    for page in range(3):
        body = _page(parked, 4, cursor)
        assert len(body["jobs"]) <= 4
        listed += body["jobs"]
        cursor = body["next_cursor"]
        # New jobs between the pages: newer than every original.
        newer += [parked.post("/v1/jobs", json={"sites": sites}).json()["job_id"]
                  for _ in range(2)]
        if page < 2:
            assert cursor is not None
    ids = [j["job_id"] for j in listed]
    assert len(ids) == len(set(ids)), "a job listed twice"
    assert [i for i in ids if i in originals] == originals[::-1], "a gap or a wrong order"
    assert not set(ids) & set(newer), "a job submitted after the first page came in a page"
    # Newest first, and the first page is the originals' newest four.
    times = [j["created_at"] for j in listed]
    assert times == sorted(times, reverse=True)
    assert ids[:4] == originals[::-1][:4]
    # The newest page now starts with the jobs submitted since.
    assert [j["job_id"] for j in _page(parked, 6, None)["jobs"]] == newer[::-1]


def test_a_summary_says_what_the_job_is(parked: TestClient, client: TestClient,
                                        pool: WorkerPool) -> None:
    _, sites = planar_sites(30, 3)
    fleet = {"sites": sites, "vehicles": [{"count": 2}, {"count": 3, "max_sites": 20}],
             "objective": "min_max", "decoder": "greedy", "solver": "heuristic"}
    job_id = parked.post("/v1/jobs", json=fleet).json()["job_id"]
    geo = [{"lat": 47.0 + i / 100, "lon": 8.0 + (i % 7) / 100} for i in range(25)]
    run_id = client.post("/v1/jobs", json={"sites": geo, "time_limit_s": 1}).json()["job_id"]
    wait_status(client, run_id, TERMINAL)
    res = client.get(f"/v1/jobs/{run_id}/result").json()
    jobs = {j["job_id"]: j for j in _page(client, 100, None)["jobs"]}
    queued, done = jobs[job_id], jobs[run_id]
    assert queued == {"job_id": job_id, "status": "queued", "n_sites": 30, "kind": "planar",
                      "solver": "heuristic", "decoder": "greedy", "objective": "min_max",
                      "n_vehicles": 5, "created_at": queued["created_at"],
                      "finished_at": None, "length_m": None}
    assert done["status"] == "succeeded" and done["kind"] == "geo"
    assert done["n_vehicles"] is None and done["finished_at"] >= done["created_at"]
    assert done["length_m"] == pytest.approx(res["totals"]["length_m"])


def test_expired_jobs_leave_the_list(parked: TestClient, redis_client: redis.Redis) -> None:
    _, sites = planar_sites(10, 4)
    a, b, c = (parked.post("/v1/jobs", json={"sites": sites}).json()["job_id"]
               for _ in range(3))
    redis_client.delete(job_key(b))  # as when its TTL ran out
    body = _page(parked, 2, None)
    assert [j["job_id"] for j in body["jobs"]] == [c, a]
    assert redis_client.zscore(JOBS, b) is None and redis_client.zscore(JOBS, a) is not None
    # The page is full although a member was skipped, and the next one goes on after a.
    nxt = _page(parked, 100, body["next_cursor"])["jobs"]
    assert a not in {j["job_id"] for j in nxt} and c not in {j["job_id"] for j in nxt}


def test_jobs_created_at_the_same_instant_are_paged_by_id(redis_client: redis.Redis) -> None:
    # Equal scores are possible (one clock tick): the cursor's id orders them.
    index = "dttgf:test:ties"
    ids = [f"{k:032x}" for k in range(7)]
    scores = [5.0, 5.0, 5.0, 4.0, 4.0, 3.0, 5.0]
    redis_client.delete(index)
    for i, sc in zip(ids, scores, strict=True):
        redis_client.hset(job_key(i), mapping={"status": "queued", "n": "1", "kind": "planar",
                                               "params": "{}", "created_at": repr(sc)})
        redis_client.zadd(index, {i: sc})
    try:
        walked: list[str] = []
        cursor = None
        for _ in range(10):
            page = list_jobs(redis_client, index, 2, cursor)
            walked += [j.job_id for j in page.jobs]
            cursor = page.next_cursor
            if cursor is None:
                break
        want = sorted(ids, key=lambda i: (scores[ids.index(i)], i), reverse=True)
        assert walked == want
    finally:
        redis_client.delete(index, *(job_key(i) for i in ids))


@pytest.mark.parametrize("params, field", [
    ({"cursor": "not a cursor"}, "cursor"), ({"cursor": "eA"}, "cursor"),
    ({"cursor": encode_cursor(1.0, "../../etc")}, "cursor"),
    ({"cursor": encode_cursor(float("nan"), "0" * 32)}, "cursor"),
    ({"limit": 0}, "limit"), ({"limit": 101}, "limit"), ({"limit": "x"}, "limit"),
])
def test_bad_list_parameters_are_422_naming_them(parked: TestClient, params: dict,
                                                 field: str) -> None:
    body = is_problem(parked.get("/v1/jobs", params=params), 422)
    assert body["field"] == field


def test_list_jobs_over_grpc(parked: TestClient, redis_client: redis.Redis) -> None:
    _, sites = planar_sites(10, 5)
    ids = [parked.post("/v1/jobs", json={"sites": sites}).json()["job_id"] for _ in range(3)]
    server, port, reporter = build_server(make_settings(), port=0, host="127.0.0.1")
    try:
        with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:
            stub = pb_grpc.RoutePlannerStub(ch)
            first = stub.ListJobs(pb.ListJobsRequest(limit=2))
            assert [j.job_id for j in first.jobs] == ids[::-1][:2] and first.next_cursor
            assert first.jobs[0].status == pb.JOB_STATUS_QUEUED
            assert first.jobs[0].kind == "planar" and first.jobs[0].n_sites == 10
            assert not first.jobs[0].HasField("n_vehicles")
            rest = stub.ListJobs(pb.ListJobsRequest(limit=1, cursor=first.next_cursor))
            assert [j.job_id for j in rest.jobs] == [ids[0]]
            rest = _page(parked, 1, first.next_cursor)
            assert [j["job_id"] for j in rest["jobs"]] == [ids[0]]
            with pytest.raises(grpc.RpcError) as err:
                stub.ListJobs(pb.ListJobsRequest(cursor="garbage"))
            assert err.value.code() == grpc.StatusCode.INVALID_ARGUMENT
            assert "cursor" in (err.value.details() or "")
            # GetBestTour: not published yet, then unknown.
            with pytest.raises(grpc.RpcError) as err:
                stub.GetBestTour(pb.JobRef(job_id=ids[0]))
            assert err.value.code() == grpc.StatusCode.FAILED_PRECONDITION
            with pytest.raises(grpc.RpcError) as err:
                stub.GetBestTour(pb.JobRef(job_id="0" * 32))
            assert err.value.code() == grpc.StatusCode.NOT_FOUND
    finally:
        reporter.stop_event.set()
        server.stop(grace=None)


def test_best_tour_over_grpc(client: TestClient, pool: WorkerPool) -> None:
    _, sites = planar_sites(300, 6)
    job_id = client.post("/v1/jobs", json={"sites": sites, "time_limit_s": 1}).json()["job_id"]
    wait_status(client, job_id, TERMINAL)
    rest = client.get(f"/v1/jobs/{job_id}/best").json()
    server, port, reporter = build_server(make_settings(), port=0, host="127.0.0.1")
    try:
        with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:
            stub = pb_grpc.RoutePlannerStub(ch)
            msg = stub.GetBestTour(pb.JobRef(job_id=job_id))
            job = stub.GetJob(pb.JobRef(job_id=job_id))
    finally:
        reporter.stop_event.set()
        server.stop(grace=None)
    assert list(msg.tour_indices) == rest["tour_indices"] and msg.version == rest["version"]
    assert msg.length_m == rest["length_m"] and msg.stage == "done"
    assert msg.status == pb.JOB_STATUS_SUCCEEDED
    assert job.progress.tour_version == rest["version"] >= 1


# ----------------------------------------------------------------- site files
def _parse(c: TestClient, body: str | bytes, ctype: str = "text/csv", **params: str):
    return c.post("/v1/sites/parse", params=params, content=body,
                  headers={"content-type": ctype})


def test_a_jobs_sites_come_back_as_submitted(parked: TestClient,
                                             redis_client: redis.Redis) -> None:
    pts, sites = planar_sites(40, seed=5)
    jid = parked.post("/v1/jobs", json={"sites": sites}).json()["job_id"]
    got = parked.get(f"/v1/jobs/{jid}/sites").json()
    assert got["kind"] == "planar" and got["n_sites"] == 40
    assert got["ids"] == [s["id"] for s in sites]
    assert np.array_equal(np.array(got["coordinates"]), pts)
    geo = [{"id": f"g{i}", "lat": 47.0 + i / 100, "lon": 8.0 - i / 50} for i in range(5)]
    gid = parked.post("/v1/jobs", json={"sites": geo}).json()["job_id"]
    got = parked.get(f"/v1/jobs/{gid}/sites").json()
    assert got["kind"] == "geo" and got["ids"] == [s["id"] for s in geo]
    assert got["coordinates"] == [[s["lat"], s["lon"]] for s in geo]
    is_problem(parked.get("/v1/jobs/" + "0" * 32 + "/sites"), 404)
    redis_client.delete(sites_key(gid))  # the state half gone: lost, not a 500
    assert "lost" in is_problem(parked.get(f"/v1/jobs/{gid}/sites"), 404)["detail"]


def test_parse_a_csv_with_bad_rows(parked: TestClient) -> None:
    text = ("id,lat,lon,alt_m,hold_s\n"
            "base,47.398,8.544,,\n"
            "n1,47.406,8.546,40,5\n"
            "n2,95,8.552,,\n"          # latitude out of range (the reader)
            "n3,47.403,abc,,\n"        # not a number
            "n1,47.400,8.550,,\n"      # duplicate id
            "n4,47.395,8.562,20000,\n"  # alt_m above the request's maximum (the schema)
            "n5,47.389\n"              # missing columns
            "n6,47.390,8.538,,30\n")
    resp = _parse(parked, text)
    assert resp.status_code == 200, resp.text
    body = resp.json()
    assert body["kind"] == "geo" and body["n"] == 3 and body["n_rejected"] == 5
    assert [s["id"] for s in body["sites"]] == ["base", "n1", "n6"]
    assert body["sites"][1] == {"id": "n1", "lat": 47.406, "lon": 8.546, "x": None,
                                "y": None, "alt_m": 40.0, "hold_s": 5.0}
    rej = body["rejected"]
    assert [(r["field"], r["row"]) for r in rej] == [
        ("upload:4", 2), ("upload:5", 3), ("upload:6", 4), ("upload:7", 5), ("upload:8", 6)]
    assert "outside [-90, 90]" in rej[0]["detail"] and "not a number" in rej[1]["detail"]
    assert "duplicate id 'n1'" in rej[2]["detail"]
    assert rej[3]["detail"] == "alt_m: Input should be less than or equal to 10000"
    assert "expected at least" in rej[4]["detail"]
    # What comes back is a valid request as it is, and the request refuses what was
    # rejected with the same words.
    sub = parked.post("/v1/jobs", json={"sites": body["sites"], "home": "base"})
    assert sub.status_code == 202, sub.text
    bad = parked.post("/v1/jobs", json={"sites": [{"lat": 47.395, "lon": 8.562,
                                                   "alt_m": 20000}]})
    assert is_problem(bad, 422)["detail"].endswith(rej[3]["detail"])


def test_parse_geojson_and_sniffing(parked: TestClient) -> None:
    doc = {"type": "FeatureCollection", "features": [
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [8.5, 47.4]},
         "properties": {"id": 7, "hold_s": 10}},
        {"type": "Feature", "geometry": {"type": "LineString",
                                         "coordinates": [[8.5, 47.4], [8.6, 47.5]]},
         "properties": {"id": 8}},
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [8.6, 47.41]},
         "properties": {"id": "x", "hold_s": -1}},
        {"type": "Feature", "geometry": {"type": "Point", "coordinates": [8.7, 47.42]},
         "properties": {"id": "y"}}]}
    for ctype, fmt in (("application/geo+json", "auto"), ("application/json", "geojson"),
                       ("text/plain", "auto")):
        body = _parse(parked, "\n  " + json.dumps(doc), ctype, format=fmt).json()
        assert body["kind"] == "geo" and [s["id"] for s in body["sites"]] == [7, "y"]
        assert body["sites"][0]["hold_s"] == 10.0 and body["sites"][1]["hold_s"] is None
        assert [(r["field"], r["row"]) for r in body["rejected"]] == [
            ("upload:features[1]", 1), ("upload:features[2]", 2)]
        assert "expected a Point geometry, got 'LineString'" in body["rejected"][0]["detail"]
    planar = _parse(parked, "3,4\n5,6\n", "text/plain").json()
    assert planar["kind"] == "planar" and planar["sites"][1]["x"] == 5.0
    assert planar["sites"][1]["id"] is None and planar["rejected"] == []
    # format=csv reads a GeoJSON text as CSV: nothing valid in it.
    assert is_problem(_parse(parked, json.dumps(doc), format="csv"), 422)


def test_parse_errors(parked: TestClient) -> None:
    body = is_problem(_parse(parked, "id,lat,lon\nn1,95,0\nn2,x,0\n"), 422)
    assert body["field"] == "upload:2" and "no valid site in upload (2 rejected" in \
        body["detail"]
    body = is_problem(_parse(parked, ""), 422)
    assert body["field"] == "upload" and "empty" in body["detail"]
    body = is_problem(_parse(parked, "{nope", "application/json"), 422)
    assert body["field"] == "upload" and "not JSON" in body["detail"]
    assert is_problem(_parse(parked, "x,y\n1,2\n", format="tsplib"), 422)["field"] == "format"
    assert is_problem(_parse(parked, b"\xff\xfe1,2", "text/csv"), 400)
    body = is_problem(_parse(parked, "x,y\n1,2\n", "multipart/form-data; boundary=x"), 415)
    assert "not a form upload" in body["detail"]
    # More sites than a job may have (this app's max_sites is 500).
    big = "x,y\n" + "".join(f"{i},{i % 7}\n" for i in range(501))
    assert "exceed the limit of 500" in is_problem(_parse(parked, big), 413)["detail"]
    # The body limit applies (200,000 bytes here).
    huge = "x,y\n" + "1.0000000,2.0000000\n" * 12_000
    assert is_problem(_parse(parked, huge), 413)


def test_rejections_listed_are_capped(parked: TestClient) -> None:
    text = "x,y\n1,1\n" + "a,b\n" * 150
    body = _parse(parked, text).json()
    assert body["n"] == 1 and body["n_rejected"] == 150 and len(body["rejected"]) == 100
    assert body["rejected"][-1]["row"] == 100


def test_the_openapi_schema_documents_the_console_endpoints(parked: TestClient) -> None:
    doc = parked.get("/openapi.json").json()
    for path, method, codes in (("/v1/jobs", "get", {"422", "503"}),
                                ("/v1/jobs/{job_id}/best", "get", {"404", "409", "503"}),
                                ("/v1/sites/parse", "post", {"400", "413", "415", "422"})):
        op = doc["paths"][path][method]
        assert op["description"], path
        for code in codes:
            assert op["responses"][code]["content"] == {"application/problem+json": {
                "schema": {"$ref": "#/components/schemas/Problem"}}}
    body = doc["paths"]["/v1/sites/parse"]["post"]["requestBody"]["content"]
    assert set(body) == {"text/csv", "text/plain", "application/json", "application/geo+json"}
    progress = doc["components"]["schemas"]["Progress"]["properties"]["tour_version"]
    assert "/best" in progress["description"]
    assert set(doc["components"]["schemas"]["BestTour"]["properties"]) == {
        "job_id", "status", "version", "stage", "length_m", "tour_indices"}
    assert set(doc["components"]["schemas"]["JobSummary"]["properties"]) == {
        "job_id", "status", "n_sites", "kind", "solver", "decoder", "objective",
        "n_vehicles", "created_at", "finished_at", "length_m"}
    assert set(doc["components"]["schemas"]["ParsedSites"]["properties"]) == {
        "kind", "n", "sites", "rejected", "n_rejected"}
