"""Fleets, sorties, open paths and exports through the service: real Redis, real workers.

Every export is read back with a real reader (the geojson package, pymavlink's
waypoint loader, the csv module, json and zipfile), never by string matching.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import math
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import geojson
import grpc
import numpy as np
import pytest
import redis
from fastapi.testclient import TestClient
from pyproj import Geod

from app.api.main import create_app
from app.grpc.gen.dttgf.v1 import route_planner_pb2 as pb
from app.grpc.gen.dttgf.v1 import route_planner_pb2_grpc as pb_grpc
from app.grpc.server import build_server, result_msg, to_plan_request
from tests.app.conftest import WorkerPool, make_settings, wait_status

TERMINAL = {"succeeded", "failed", "cancelled"}
GEOD = Geod(ellps="WGS84")
# Routes are planned on an azimuthal equidistant plane, whose distances are never shorter
# than the geodesic ones (app/service/plans.py): a planned range holds on the ellipsoid up
# to rounding, which is all this relative slack allows.
RANGE_SLACK = 1e-9


def geo_sites(n: int, seed: int) -> list[dict[str, Any]]:
    """A base and n - 1 sites in a box of about 11 x 11 km around it; every third site
    has an altitude and every fourth a hold time."""
    rng = np.random.default_rng(seed)
    out: list[dict[str, Any]] = [{"id": "base", "lat": 59.33, "lon": 18.06}]
    for i in range(1, n):
        s: dict[str, Any] = {"id": f"s{i}", "lat": 59.33 + (rng.random() - 0.5) * 0.1,
                             "lon": 18.06 + (rng.random() - 0.5) * 0.2}
        if i % 3 == 0:
            s["alt_m"] = 40.0 + i
        if i % 4 == 0:
            s["hold_s"] = 5.0 + i % 7
        out.append(s)
    return out


def planar_sites(n: int, seed: int, scale: float = 1000.0) -> list[dict[str, Any]]:
    pts = np.random.default_rng(seed).random((n, 2)) * scale
    return [{"id": f"p{i}", "x": float(x), "y": float(y)} for i, (x, y) in enumerate(pts)]


def geodesic(sites: list[dict[str, Any]], ids: list[Any], closed: bool) -> float:
    by_id = {s["id"]: s for s in sites}
    path = [*ids, ids[0]] if closed else list(ids)
    lat = [by_id[i]["lat"] for i in path]
    lon = [by_id[i]["lon"] for i in path]
    return float(GEOD.line_length(lon, lat)) if len(path) > 1 else 0.0


def planar(sites: list[dict[str, Any]], ids: list[Any], closed: bool) -> float:
    by_id = {s["id"]: s for s in sites}
    path = [*ids, ids[0]] if closed else list(ids)
    return sum(math.hypot(by_id[a]["x"] - by_id[b]["x"], by_id[a]["y"] - by_id[b]["y"])
               for a, b in itertools.pairwise(path))


def run_job(client: TestClient, body: dict[str, Any]) -> dict[str, Any]:
    resp = client.post("/v1/jobs", json=body)
    assert resp.status_code == 202, resp.text
    job_id = resp.json()["job_id"]
    view = wait_status(client, job_id, TERMINAL, timeout=120)
    assert view["status"] == "succeeded", view
    res = client.get(f"/v1/jobs/{job_id}/result")
    assert res.status_code == 200 and res.headers["content-type"] == "application/json"
    return dict(res.json())


def waypoints(route: dict[str, Any]) -> list[Any]:
    return route["sites"][1:] if route["closed"] or route["open_path"] else route["sites"][1:-1]


def assert_covers(res: dict[str, Any], sites: list[dict[str, Any]], depots: set[Any]) -> None:
    """Every non-depot site exactly once over all routes; no depot as a waypoint."""
    flown = [w for r in res["routes"] for w in waypoints(r)]
    assert len(flown) == len(set(flown)), "a site is visited twice"
    assert set(flown) == {s["id"] for s in sites} - depots


# ---------------------------------------------------------------- fixtures

@pytest.fixture(scope="module")
def stub(redis_client: redis.Redis) -> Iterator[pb_grpc.RoutePlannerStub]:
    server, port, reporter = build_server(make_settings(), port=0, host="127.0.0.1")
    ch = grpc.insecure_channel(f"127.0.0.1:{port}")
    yield pb_grpc.RoutePlannerStub(ch)
    ch.close()
    reporter.stop_event.set()
    server.stop(grace=None)


@pytest.fixture(scope="module")
def fleet_job(client: TestClient, workers: WorkerPool) -> tuple[str, dict[str, Any], dict]:
    """One geographic fleet job whose range forces several sorties: (job id, body, result)."""
    workers.ensure(2)
    sites = geo_sites(80, 31)
    body = {"sites": sites, "home": "base", "time_limit_s": 2, "seed": 5,
            "vehicles": [{"id": "drone", "count": 2, "max_distance_m": 20_000,
                          "speed_m_s": 12.5}],
            "objective": "min_max"}
    resp = client.post("/v1/jobs", json=body)
    assert resp.status_code == 202, resp.text
    job_id = resp.json()["job_id"]
    assert wait_status(client, job_id, TERMINAL, timeout=120)["status"] == "succeeded"
    return job_id, body, client.get(f"/v1/jobs/{job_id}/result").json()


# ---------------------------------------------------------------- planning

def test_range_forces_sorties_and_every_site_is_flown_once(
        fleet_job: tuple[str, dict[str, Any], dict]) -> None:
    _, body, res = fleet_job
    sites = body["sites"]
    hold = {s["id"]: s.get("hold_s", 0.0) for s in sites}
    coords = {s["id"]: [s["lat"], s["lon"]] for s in sites}
    routes = res["routes"]
    # About 70 km of tour over an 11 km box cannot fit in 20 km routes: several sorties.
    assert len(routes) >= 3
    assert_covers(res, sites, {"base"})
    assert res["objective"] == "min_max"
    for r in routes:
        assert r["sites"][0] == "base" and r["closed"]
        assert r["vehicle"] in {"drone-1", "drone-2"} and r["vehicle_type"] == 0
        assert r["site_indices"] == [next(i for i, s in enumerate(sites) if s["id"] == x)
                                     for x in r["sites"]]
        assert r["coordinates"] == [coords[x] for x in r["sites"]]
        length = geodesic(sites, r["sites"], closed=True)
        assert math.isclose(r["length_m"], length, rel_tol=1e-9)
        assert r["length_m"] <= 20_000 * (1 + RANGE_SLACK), r
        holds = sum(hold[w] for w in waypoints(r))
        assert math.isclose(r["duration_s"], length / 12.5 + holds, rel_tol=1e-9)
    # Sorties of one vehicle are numbered 0, 1, ... in order.
    for v in {r["vehicle"] for r in routes}:
        assert [r["sortie"] for r in routes if r["vehicle"] == v] == list(
            range(sum(r["vehicle"] == v for r in routes)))
    t = res["totals"]
    lengths = [r["length_m"] for r in routes]
    per_vehicle: dict[str, float] = {}
    for r in routes:
        per_vehicle[r["vehicle"]] = per_vehicle.get(r["vehicle"], 0.0) + r["length_m"]
    assert math.isclose(t["length_m"], sum(lengths), rel_tol=1e-12)
    assert t["max_route_m"] == max(lengths) and t["n_routes"] == len(routes)
    assert math.isclose(t["max_vehicle_m"], max(per_vehicle.values()), rel_tol=1e-12)
    assert t["n_vehicles_used"] == len(per_vehicle)
    # The giant tour the routes were cut from is still there, from home.
    assert res["tour"][0] == "base" and sorted(res["tour_indices"]) == list(range(80))


def test_grpc_result_equals_rest(fleet_job: tuple[str, dict[str, Any], dict],
                                 stub: pb_grpc.RoutePlannerStub) -> None:
    job_id, _, res = fleet_job
    msg = stub.GetResult(pb.ResultRequest(job_id=job_id))
    assert len(msg.routes) == len(res["routes"])
    for m, r in zip(msg.routes, res["routes"], strict=True):
        assert m.vehicle == r["vehicle"] and m.sortie == r["sortie"] and m.closed
        assert not m.open_path
        assert list(m.site_ids) == [str(x) for x in r["sites"]]
        assert list(m.site_indices) == r["site_indices"]
        assert m.length_m == r["length_m"] and m.duration_s == r["duration_s"]
        assert list(m.coordinates) == [c for pair in r["coordinates"] for c in pair]
    assert msg.totals.length_m == res["totals"]["length_m"]
    assert msg.totals.n_routes == res["totals"]["n_routes"]
    assert msg.objective == "min_max" and not msg.HasField("file")
    # The routes are REST's, message for message.
    from app.service.schemas import PlanResult

    assert result_msg(PlanResult(**res)).routes == msg.routes


def test_old_clients_sending_jobref_still_get_results(
        fleet_job: tuple[str, dict[str, Any], dict], redis_client: redis.Redis) -> None:
    job_id, _, res = fleet_job
    server, port, rep = build_server(make_settings(), port=0, host="127.0.0.1")
    try:
        with grpc.insecure_channel(f"127.0.0.1:{port}") as ch:
            # What the stubs generated from the previous proto send: GetResult(JobRef).
            call = ch.unary_unary("/dttgf.v1.RoutePlanner/GetResult",
                                  request_serializer=pb.JobRef.SerializeToString,
                                  response_deserializer=pb.PlanResult.FromString)
            msg = call(pb.JobRef(job_id=job_id))
            assert list(msg.tour_indices) == res["tour_indices"]
            assert len(msg.routes) == len(res["routes"])
    finally:
        rep.stop_event.set()
        server.stop(grace=None)


def test_open_paths_from_another_start_with_a_site_cap(client: TestClient,
                                                       pool: WorkerPool) -> None:
    sites = planar_sites(60, 32)
    body = {"sites": sites, "time_limit_s": 1.5,
            "vehicles": [{"id": "rover", "start": "p7", "end": None, "max_sites": 12}]}
    res = run_job(client, body)
    # Home (p0) is no vehicle's start here: it is a waypoint like any other site.
    assert_covers(res, sites, {"p7"})
    assert len(res["routes"]) >= 5  # 59 sites, at most 12 per route
    for r in res["routes"]:
        assert r["sites"][0] == "p7" and not r["closed"] and r["open_path"]
        assert 1 <= len(r["sites"]) - 1 <= 12  # an open path: no end depot
        assert math.isclose(r["length_m"], planar(sites, r["sites"], closed=False),
                            rel_tol=1e-9)
        assert r["duration_s"] is None


def test_fixed_end_depot(client: TestClient, pool: WorkerPool) -> None:
    sites = planar_sites(40, 33)
    body = {"sites": sites, "home": "p3", "time_limit_s": 1.0,
            "vehicles": [{"end": "p9", "speed_m_s": 2.0}]}
    res = run_job(client, body)
    assert_covers(res, sites, {"p3", "p9"})
    (r,) = res["routes"]
    assert r["vehicle"] == "v1" and r["sites"][0] == "p3" and r["sites"][-1] == "p9"
    assert not r["closed"] and not r["open_path"]
    length = planar(sites, r["sites"], closed=False)
    assert math.isclose(r["length_m"], length, rel_tol=1e-9)
    assert math.isclose(r["duration_s"], length / 2.0, rel_tol=1e-9)


def test_without_vehicles_the_plan_is_the_tour(client: TestClient, pool: WorkerPool) -> None:
    sites = geo_sites(50, 34)
    res = run_job(client, {"sites": sites, "home": "s5", "time_limit_s": 0.5})
    (r,) = res["routes"]
    assert r["sites"] == res["tour"] and r["site_indices"] == res["tour_indices"]
    assert r["vehicle"] == "v1" and r["sortie"] == 0 and r["closed"]
    assert r["length_m"] == res["length_m"] == res["totals"]["length_m"]
    assert math.isclose(res["length_m"], geodesic(sites, res["tour"], closed=True),
                        rel_tol=1e-9)
    assert res["objective"] == "min_total" and res["totals"]["n_routes"] == 1


def test_without_vehicles_the_tour_is_the_library_s(client: TestClient,
                                                    pool: WorkerPool) -> None:
    """A request without vehicles plans exactly what dttgf_core.solve plans (from home)."""
    import dttgf_core

    sites = planar_sites(300, 35)
    body = {"sites": sites, "home": "p11", "time_limit_s": 0.3, "deterministic": True,
            "seed": 2}
    res = run_job(client, body)
    direct = dttgf_core.solve(np.array([(s["x"], s["y"]) for s in sites]), time_limit=0.3,
                              deterministic=True, seed=2)
    tour = direct.tour.tolist()
    at = tour.index(11)
    assert res["tour_indices"] == tour[at:] + tour[:at]
    assert res["length_m"] == direct.length


def test_infeasible_while_planning_fails_the_job_with_the_reason(client: TestClient,
                                                                  pool: WorkerPool) -> None:
    # Every site is in range of the centre, but one 2 km route cannot hold a 4.6 km tour:
    # only planning finds that out (the split), so the job is accepted and then fails.
    sites = planar_sites(30, 50)
    sites[0] = {"id": "p0", "x": 500.0, "y": 500.0}
    resp = client.post("/v1/jobs", json={"sites": sites, "time_limit_s": 0.5,
                                         "vehicles": [{"max_distance_m": 2000, "sorties": 1}]})
    assert resp.status_code == 202, resp.text
    job_id = resp.json()["job_id"]
    view = wait_status(client, job_id, TERMINAL)
    assert view["status"] == "failed"
    assert view["error"]["type"] == "InvalidInputError"
    assert view["error"]["message"].startswith("vehicles") and "at most 1" in view["error"][
        "message"]
    r = client.get(f"/v1/jobs/{job_id}/result")
    assert r.status_code == 409 and view["error"]["message"] in r.json()["detail"]


def test_a_worker_names_the_site_it_cannot_reach_by_id(redis_client: redis.Redis,
                                                       pool: WorkerPool) -> None:
    from app.service.jobs import PlannerService
    from app.service.schemas import PlanRequest

    class OlderAPI(PlannerService):
        """An API process that queued fleet jobs before the submit-time checks existed:
        the worker must still refuse the plan and name the site."""

        @staticmethod
        def check_feasible(req: PlanRequest, fleet: Any, ids: list[Any] | None) -> None:
            return None

    svc = OlderAPI(redis_client, make_settings())
    sites = [*planar_sites(20, 38), {"id": "far", "x": 9000.0, "y": 500.0}]
    req = PlanRequest(sites=sites, time_limit_s=0.5, vehicles=[{"max_distance_m": 5000}])
    job_id = svc.submit(req).job_id
    deadline = time.monotonic() + 60
    while (view := svc.view(job_id)).status not in TERMINAL:
        assert time.monotonic() < deadline, view
        time.sleep(0.05)
    assert view.status == "failed" and view.error is not None
    assert view.error.type == "InvalidInputError"
    assert view.error.message.startswith("sites[20]") and "'far'" in view.error.message


# ---------------------------------------------------------------- exports

def export(client: TestClient, job_id: str, fmt: str, route: int | None = None) -> Any:
    q = f"?format={fmt}" + ("" if route is None else f"&route={route}")
    resp = client.get(f"/v1/jobs/{job_id}/result{q}")
    assert resp.status_code == 200, resp.text
    assert "attachment; filename=" in resp.headers["content-disposition"]
    return resp


def test_a_single_tour_exports_single_files(client: TestClient, tmp_path: Path,
                                            pool: WorkerPool) -> None:
    from pymavlink import mavwp

    sites = geo_sites(30, 42)
    res = run_job(client, {"sites": sites, "home": "base", "time_limit_s": 0.3})
    job_id = res["job_id"]
    wpl = export(client, job_id, "wpl")
    assert wpl.headers["content-type"].startswith("text/plain")
    path = tmp_path / "tour.waypoints"
    path.write_bytes(wpl.content)
    loader = mavwp.MAVWPLoader()
    count = loader.load(str(path))
    nav = [loader.wp(i) for i in range(1, count) if loader.wp(i).command == 16]
    by_id = {s["id"]: s for s in sites}
    assert len(nav) >= 29
    assert np.allclose([(w.x, w.y) for w in nav[:29]],
                       [(by_id[i]["lat"], by_id[i]["lon"]) for i in res["tour"][1:]], atol=1e-6)
    plan = export(client, job_id, "qgc-plan")
    assert plan.headers["content-type"].startswith("application/json")
    assert json.loads(plan.content)["fileType"] == "Plan"
    doc = geojson.loads(export(client, job_id, "geojson").text)
    assert doc.is_valid
    rows = list(csv.DictReader(io.StringIO(export(client, job_id, "csv").text)))
    assert [r["id"] for r in rows if r["role"] == "waypoint"] == res["tour"][1:]


def test_geojson_export(client: TestClient, fleet_job: tuple[str, dict[str, Any], dict]) -> None:
    job_id, body, res = fleet_job
    resp = export(client, job_id, "geojson")
    assert resp.headers["content-type"].startswith("application/geo+json")
    doc = geojson.loads(resp.text)
    assert doc.is_valid and doc["type"] == "FeatureCollection"
    lines = [f for f in doc["features"] if f["geometry"]["type"] == "LineString"]
    assert len(lines) == len(res["routes"])
    for line, r in zip(lines, res["routes"], strict=True):
        # GeoJSON positions are [lon, lat]; a closed route's line ends at its start again.
        pts = [[lat, lon] for lon, lat, *_ in line["geometry"]["coordinates"]]
        expect = r["coordinates"] + r["coordinates"][:1]
        assert np.allclose(pts, expect, atol=1e-6)
    points = {f["properties"].get("id") for f in doc["features"]
              if f["geometry"]["type"] == "Point"}
    assert points >= {s["id"] for s in body["sites"]} - {"base"}
    one = geojson.loads(export(client, job_id, "geojson", route=1).text)
    assert sum(f["geometry"]["type"] == "LineString" for f in one["features"]) == 1


def test_qgc_plan_export_is_a_zip_of_missions(
        client: TestClient, fleet_job: tuple[str, dict[str, Any], dict]) -> None:
    job_id, _, res = fleet_job
    resp = export(client, job_id, "qgc-plan")
    assert resp.headers["content-type"] == "application/zip"
    with zipfile.ZipFile(io.BytesIO(resp.content)) as z:
        names = z.namelist()
        assert len(names) == len(res["routes"]) and all(n.endswith(".plan") for n in names)
        plans = [json.loads(z.read(n)) for n in names]
    n_waypoints = sorted(len(waypoints(r)) for r in res["routes"])
    for p in plans:
        assert p["fileType"] == "Plan"
        assert p["mission"]["plannedHomePosition"][:2] == pytest.approx([59.33, 18.06])
    sites_per_mission = sorted(
        sum(1 for item in p["mission"]["items"] if item.get("command") == 16) for p in plans)
    # Each waypoint is one NAV_WAYPOINT (16) item; nothing else in these missions uses 16
    # but the flight back to the start (one per closed route) when the exporter adds it.
    assert all(a - b in (0, 1) for a, b in zip(sites_per_mission, n_waypoints, strict=True))
    single = export(client, job_id, "qgc-plan", route=0)
    assert single.headers["content-type"].startswith("application/json")
    assert json.loads(single.content)["fileType"] == "Plan"
    assert single.headers["content-disposition"].endswith('.plan"')


def test_wpl_export_loads_in_pymavlink(client: TestClient, tmp_path: Path,
                                       fleet_job: tuple[str, dict[str, Any], dict]) -> None:
    from pymavlink import mavwp

    job_id, body, res = fleet_job
    alt = {s["id"]: s.get("alt_m") for s in body["sites"]}
    resp = export(client, job_id, "wpl")
    assert resp.headers["content-type"] == "application/zip"
    with zipfile.ZipFile(io.BytesIO(resp.content)) as z:
        assert len(z.namelist()) == len(res["routes"])
    k = 1
    one = export(client, job_id, "wpl", route=k)
    assert one.headers["content-type"].startswith("text/plain")
    assert one.text.startswith("QGC WPL 110")
    path = tmp_path / "route.waypoints"
    path.write_bytes(one.content)
    loader = mavwp.MAVWPLoader()
    count = loader.load(str(path))
    r = res["routes"][k]
    items = [loader.wp(i) for i in range(count)]
    # Item 0 is the home position; the route's waypoints follow in flying order.
    assert items[0].x == pytest.approx(59.33) and items[0].y == pytest.approx(18.06)
    nav = [w for w in items[1:] if w.command == 16]
    flown = waypoints(r)
    assert len(nav) >= len(flown)
    assert np.allclose([(w.x, w.y) for w in nav[:len(flown)]], r["coordinates"][1:], atol=1e-6)
    for w, sid in zip(nav, flown, strict=False):
        if alt[sid] is not None:
            assert w.z == pytest.approx(alt[sid])


def test_csv_export(client: TestClient, fleet_job: tuple[str, dict[str, Any], dict]) -> None:
    job_id, _, res = fleet_job
    resp = export(client, job_id, "csv")
    assert resp.headers["content-type"].startswith("text/csv")
    rows = list(csv.DictReader(io.StringIO(resp.text)))
    for k, r in enumerate(res["routes"]):
        mine = [row for row in rows if int(row["route"]) == k]
        ids = [row["id"] for row in mine if row["role"] == "waypoint"]
        assert ids == [str(x) for x in waypoints(r)]
        assert float(mine[-1]["cum_m"]) == pytest.approx(r["length_m"], rel=1e-9)
    one = list(csv.DictReader(io.StringIO(export(client, job_id, "csv", route=2).text)))
    assert {row["route"] for row in one} == {"2"}


def test_grpc_get_result_with_a_format(stub: pb_grpc.RoutePlannerStub,
                                       fleet_job: tuple[str, dict[str, Any], dict],
                                       client: TestClient) -> None:
    job_id, _, _ = fleet_job
    msg = stub.GetResult(pb.ResultRequest(job_id=job_id, format="wpl", route=0))
    rest = export(client, job_id, "wpl", route=0)
    assert msg.file.data == rest.content and msg.file.media_type == "text/plain"
    assert msg.file.filename in rest.headers["content-disposition"]
    zipped = stub.GetResult(pb.ResultRequest(job_id=job_id, format="qgc-plan"))
    assert zipped.file.media_type == "application/zip"
    for bad, needle in ((pb.ResultRequest(job_id=job_id, format="kml"), "format"),
                        (pb.ResultRequest(job_id=job_id, format="csv", route=99), "route"),
                        (pb.ResultRequest(job_id=job_id, route=0), "route")):
        with pytest.raises(grpc.RpcError) as err:
            stub.GetResult(bad)
        assert err.value.code() == grpc.StatusCode.INVALID_ARGUMENT
        assert needle in err.value.details()


def test_export_errors(client: TestClient, fleet_job: tuple[str, dict[str, Any], dict],
                       pool: WorkerPool) -> None:
    job_id, _, res = fleet_job
    for q, field in ((f"format=csv&route={len(res['routes'])}", "route"),
                     ("format=kml", "format"), ("route=0", "route"),
                     ("format=csv&route=-1", "route")):
        r = client.get(f"/v1/jobs/{job_id}/result?{q}")
        assert r.status_code == 422, (q, r.text)
        assert r.headers["content-type"].startswith("application/problem+json")
        assert field in r.json()["detail"] or r.json().get("field") == field, r.json()
    assert client.get("/v1/jobs/nope/result?format=csv").status_code == 404
    # Planar sites have no geographic mission: 422 naming the format; CSV works.
    planar_job = run_job(client, {"sites": planar_sites(20, 36), "time_limit_s": 0.3})
    jid = planar_job["job_id"]
    bad = client.get(f"/v1/jobs/{jid}/result?format=geojson")
    assert bad.status_code == 422 and "format" in bad.json()["detail"]
    rows = list(csv.DictReader(io.StringIO(export(client, jid, "csv").text)))
    assert {"x", "y"} <= set(rows[0])


# ---------------------------------------------------------------- refused at submit

@pytest.fixture(scope="module")
def parked(redis_client: redis.Redis) -> Iterator[TestClient]:
    # Nothing here is meant to run: a queue no worker serves.
    with TestClient(create_app(make_settings(queue_name="dttgf-test-fleet-parked"))) as c:
        yield c


def refused(c: TestClient, body: dict[str, Any]) -> dict[str, Any]:
    r = c.post("/v1/jobs", json=body)
    assert r.status_code == 422, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    return dict(r.json())


def test_unknown_start_and_end_ids(parked: TestClient) -> None:
    sites = planar_sites(10, 37)
    doc = refused(parked, {"sites": sites, "vehicles": [{"start": "depot-9"}]})
    assert doc["field"] == "vehicles[0].start" and "depot-9" in doc["detail"]
    doc = refused(parked, {"sites": sites, "vehicles": [{}, {"end": "nowhere"}]})
    assert doc["field"] == "vehicles[1].end" and "nowhere" in doc["detail"]
    doc = refused(parked, {"sites": [{"x": 0, "y": 0}, {"x": 1, "y": 1}],
                           "vehicles": [{"start": 5}]})
    assert doc["field"] == "vehicles[0].start"


def test_a_site_out_of_range_is_named(parked: TestClient) -> None:
    sites = [*planar_sites(20, 38, scale=1000), {"id": "far", "x": 9000.0, "y": 500.0}]
    doc = refused(parked, {"sites": sites, "vehicles": [{"max_distance_m": 5000}]})
    assert "far" in doc["detail"] and doc["field"] == "sites[20]"
    # Geographic: about 8.9 km north of the base, a 15 km range cannot go and come back.
    geo = [{"id": "base", "lat": 59.33, "lon": 18.06}, {"id": "near", "lat": 59.34, "lon": 18.06},
           {"id": "north", "lat": 59.41, "lon": 18.06}]
    doc = refused(parked, {"sites": geo, "vehicles": [{"max_distance_m": 15_000}]})
    assert "'north'" in doc["detail"] and doc["field"] == "sites[2]"


def test_too_many_sites_for_the_fleet(parked: TestClient) -> None:
    sites = planar_sites(12, 39)
    doc = refused(parked, {"sites": sites,
                           "vehicles": [{"count": 2, "max_sites": 2, "sorties": 2}]})
    # 11 waypoints, 2 vehicles x 2 sorties x 2 sites = 8.
    assert "11" in doc["detail"] and "8" in doc["detail"]
    # One sortie more each: 12 places for the 11 waypoints.
    ok = parked.post("/v1/jobs", json={"sites": sites, "vehicles": [
        {"count": 2, "max_sites": 2, "sorties": 3}]})
    assert ok.status_code == 202, ok.text


BAD_VEHICLES = [
    ({"count": 0}, "vehicles[0].count"),
    ({"count": 2.5}, "vehicles[0].count"),
    ({"count": "2"}, "vehicles[0].count"),
    ({"count": 5000}, "vehicles[0].count"),
    ({"max_distance_m": -1}, "vehicles[0].max_distance_m"),
    ({"max_distance_m": "NaN"}, "vehicles[0].max_distance_m"),
    ({"max_distance_m": 1e12}, "vehicles[0].max_distance_m"),
    ({"max_sites": 0}, "vehicles[0].max_sites"),
    ({"speed_m_s": 0}, "vehicles[0].speed_m_s"),
    ({"sorties": 0}, "vehicles[0].sorties"),
    ({"sorties": "many"}, "vehicles[0].sorties"),
    ({"sorties": 10**6}, "vehicles[0].sorties"),
    ({"id": ""}, "vehicles[0].id"),
    ({"colour": "red"}, "vehicles[0].colour"),
    ({"end": 3.5}, "vehicles[0].end"),
    ({"start": ""}, "vehicles[0].start"),
    ({"start": True}, "vehicles[0].start"),
]


@pytest.mark.parametrize(("vehicle", "field"), BAD_VEHICLES)
def test_bad_vehicle_fields_are_named(parked: TestClient, vehicle: dict[str, Any],
                                      field: str) -> None:
    doc = refused(parked, {"sites": planar_sites(5, 40), "vehicles": [vehicle]})
    assert doc["field"] == field, doc


@pytest.mark.parametrize(("body", "field"), [
    ({"vehicles": []}, "vehicles"),
    ({"vehicles": [{"count": 600}, {"count": 600}]}, "vehicles"),
    ({"vehicles": [{}], "objective": "fastest"}, "objective"),
    ({"sites": [{"x": 0, "y": 0, "alt_m": 1e6}], "vehicles": None}, "sites[0].alt_m"),
    ({"sites": [{"x": 0, "y": 0, "hold_s": -1}]}, "sites[0].hold_s"),
    ({"sites": [{"x": 0, "y": 0, "hold_s": "Infinity"}]}, "sites[0].hold_s"),
])
def test_bad_fleet_requests_are_named(parked: TestClient, body: dict[str, Any],
                                      field: str) -> None:
    doc = refused(parked, {"sites": planar_sites(5, 41), **body})
    assert doc["field"] == field, doc


# ---------------------------------------------------------------- gRPC messages

def test_grpc_plans_a_fleet(stub: pb_grpc.RoutePlannerStub, pool: WorkerPool) -> None:
    pts = np.random.default_rng(43).random((40, 2)) * 1000
    msg = pb.PlanRequest(sites=[pb.Site(id=f"g{i}", x=float(x), y=float(y))
                                for i, (x, y) in enumerate(pts)], time_limit_s=0.5)
    msg.vehicles.add(id="quad", count=3, start_id="g4", open=True, max_sites=8)
    res = stub.Plan(msg, timeout=60)
    flown = [w for r in res.routes for w in r.site_ids[1:]]
    assert sorted(flown) == sorted(f"g{i}" for i in range(40) if i != 4)
    assert all(r.site_ids[0] == "g4" and r.open_path and not r.closed and
               len(r.site_ids) <= 9 for r in res.routes)
    assert {r.vehicle for r in res.routes} <= {"quad-1", "quad-2", "quad-3"}
    assert res.totals.n_routes == len(res.routes) >= 5
    assert res.totals.length_m == pytest.approx(sum(r.length_m for r in res.routes), rel=1e-12)


def test_grpc_vehicles_map_to_the_rest_schema() -> None:
    msg = pb.PlanRequest(sites=[pb.Site(id=f"g{i}", x=float(i), y=float(i % 2), alt_m=30.0,
                                        hold_s=2.0) for i in range(6)], home_id="g1",
                         objective="min_max")
    msg.vehicles.add(id="a", count=2, start_id="g2", open=True, max_distance_m=100.0,
                     sorties=3)
    msg.vehicles.add(start_index=4, end_id="g5", max_sites=2, speed_m_s=3.0)
    msg.vehicles.add()
    req = to_plan_request(msg)
    assert req.objective == "min_max"
    assert req.sites[0].alt_m == 30.0 and req.sites[0].hold_s == 2.0
    a, b, c = (v.spec() for v in req.vehicles or [])
    assert a == {"id": "a", "count": 2, "start": "g2", "end": None, "max_distance_m": 100.0,
                 "max_sites": None, "speed_m_s": None, "sorties": 3}
    assert (b["start"], b["end"], b["max_sites"], b["speed_m_s"], b["sorties"]) == (
        4, "g5", 2, 3.0, "auto")
    assert (c["start"], c["end"], c["count"]) == (None, "start", 1)
    assert to_plan_request(pb.PlanRequest(sites=[pb.Site(x=0, y=0)])).vehicles is None
