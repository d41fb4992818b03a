"""Exporters: every file is read back with a real reader (geojson, pymavlink's waypoint
loader, json for the QGC plan's documented keys, csv) and checked against the plan."""

from __future__ import annotations

import csv
import io
import json
import math
import zipfile
from pathlib import Path
from typing import Any

import geojson
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from pymavlink import mavutil, mavwp

from dttgf_core.errors import InvalidInputError
from dttgf_core.export import DEFAULT_ALT_M, FORMATS, Export, SiteTable, export
from dttgf_core.export._common import route_views
from dttgf_core.geo import route_length
from dttgf_core.routing.model import End, Fleet, Plan, Route, Vehicle

MAV = mavutil.mavlink
ENDS = ("closed", "open", "fixed")


def geo_sites(n: int, rng: np.random.Generator, *, ids: bool = True,
              alt: bool = True) -> SiteTable:
    coords = np.column_stack([47.3 + rng.uniform(-0.05, 0.05, n),
                              8.5 + rng.uniform(-0.05, 0.05, n)])
    alt_m = np.where(rng.random(n) < 0.5, rng.uniform(10, 80, n), np.nan) if alt else None
    hold_s = np.where(rng.random(n) < 0.5, rng.uniform(0, 30, n), np.nan) if alt else None
    return SiteTable(coords=coords, kind="geo", ids=[f"s{i}" for i in range(n)] if ids
                     else None, alt_m=alt_m, hold_s=hold_s)


def make_plan(sites: SiteTable, end: str, n_routes: int, rng: np.random.Generator,
              *, speed: float | None = 12.0) -> Plan:
    """Routes from depot row 0 (and back, or to depot row 1, or open) over a random
    partition of the other rows; lengths measured as the service measures them."""
    depots = [0, 1] if end == "fixed" else [0]
    rest = rng.permutation(np.arange(len(depots), sites.n))
    parts = np.array_split(rest, n_routes)
    vend: End = "start" if end == "closed" else (1 if end == "fixed" else None)
    fleet = Fleet(vehicles=(Vehicle(id="uav", count=n_routes, start=0, end=vend,
                                    speed=speed),))
    routes = []
    for k, part in enumerate(parts):
        rows = np.concatenate([[0], part, [1] if end == "fixed" else []]).astype(np.int32)
        closed = end == "closed"
        if sites.kind == "geo":
            length = route_length(sites.lat, sites.lon, rows, closed=closed)
        else:
            path = np.concatenate([rows, rows[:1]]) if closed else rows
            length = float(np.hypot(*np.diff(sites.coords[path], axis=0).T).sum())
        hold = float(sum(sites.hold(int(r)) for r in part))
        duration = None if speed is None else length / speed + hold
        routes.append(Route(vehicle=k, vehicle_type=0, sortie=0, sites=rows, closed=closed,
                            length=length, duration=duration, open_path=end == "open"))
    return Plan(routes=tuple(routes), fleet=fleet)


def expected_alt(sites: SiteTable, row: int) -> float:
    a = sites.altitude(row)
    return DEFAULT_ALT_M if a is None else a


def members(out: Export, plan: Plan, fmt: str) -> list[bytes]:
    """The mission files of a mission export, in route order."""
    if len(plan.routes) == 1:
        assert out.media_type != "application/zip"
        return [out.data]
    assert out.media_type == "application/zip" and out.filename == "plan.zip"
    with zipfile.ZipFile(io.BytesIO(out.data)) as zf:
        names = zf.namelist()
        ext = ".plan" if fmt == "qgc-plan" else ".waypoints"
        assert names == [f"plan-{plan.label(r)}-{r.sortie}{ext}" for r in plan.routes]
        return [zf.read(n) for n in names]


# --- readers: each format back into (command, frame, param1, lat, lon, alt) items ------

def read_wpl(data: bytes, tmp_path: Path) -> list[Any]:
    path = tmp_path / "m.waypoints"
    path.write_bytes(data)
    assert data.startswith(b"QGC WPL 110\n")
    loader = mavwp.MAVWPLoader()
    n = loader.load(str(path))
    return [loader.wp(i) for i in range(n)]


def read_qgc(data: bytes) -> dict[str, Any]:
    doc = json.loads(data)
    assert doc["fileType"] == "Plan" and doc["version"] == 1
    assert doc["groundStation"] == "QGroundControl"
    assert doc["geoFence"] == {"circles": [], "polygons": [], "version": 2}
    assert doc["rallyPoints"] == {"points": [], "version": 2}
    m = doc["mission"]
    assert m["version"] == 2 and m["vehicleType"] == 2 and m["firmwareType"] == 3
    assert {"cruiseSpeed", "hoverSpeed", "plannedHomePosition", "items"} <= set(m)
    for k, it in enumerate(m["items"]):
        assert it["type"] == "SimpleItem" and it["autoContinue"] is True
        assert it["doJumpId"] == k + 1 and len(it["params"]) == 7
    return dict(m)


def check_mission(items: list[tuple[int, int, float, float, float, float]], view: Any,
                  sites: SiteTable, tol: float) -> None:
    """``items`` (command, frame, param1, lat, lon, alt) after home, against ``view``."""
    rel = MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT
    s = view.start
    cmd, frame, _, lat, lon, alt = items[0]
    assert (cmd, frame) == (MAV.MAV_CMD_NAV_TAKEOFF, rel)
    assert lat == pytest.approx(sites.lat[s], abs=tol)
    assert lon == pytest.approx(sites.lon[s], abs=tol)
    first = [int(w) for w in view.waypoints] or ([view.end] if view.end is not None else [])
    assert alt == pytest.approx(expected_alt(sites, first[0]) if first else DEFAULT_ALT_M,
                                abs=1e-5)
    wps = items[1:1 + len(view.waypoints)]
    assert len(wps) == len(view.waypoints)
    for (cmd, frame, hold, lat, lon, alt), row in zip(wps, view.waypoints, strict=True):
        row = int(row)
        assert (cmd, frame) == (MAV.MAV_CMD_NAV_WAYPOINT, rel)
        assert lat == pytest.approx(sites.lat[row], abs=tol)
        assert lon == pytest.approx(sites.lon[row], abs=tol)
        assert alt == pytest.approx(expected_alt(sites, row), abs=1e-5)
        assert hold == pytest.approx(sites.hold(row), abs=1e-5)
    tail = [it[:2] for it in items[1 + len(view.waypoints):]]
    if view.end_kind == "closed":
        assert tail == [(MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV.MAV_FRAME_MISSION)]
    elif view.end_kind == "fixed":
        assert tail == [(MAV.MAV_CMD_NAV_WAYPOINT, rel), (MAV.MAV_CMD_NAV_LAND, rel)]
        for it in items[-2:]:
            assert it[3] == pytest.approx(sites.lat[view.end], abs=tol)
            assert it[4] == pytest.approx(sites.lon[view.end], abs=tol)
    else:
        assert tail == []


def check_wpl(data: bytes, view: Any, sites: SiteTable, tmp_path: Path) -> None:
    wps = read_wpl(data, tmp_path)
    home = wps[0]
    assert home.seq == 0 and home.current == 1 and home.command == MAV.MAV_CMD_NAV_WAYPOINT
    assert home.x == pytest.approx(sites.lat[view.start], abs=1e-6)
    assert home.y == pytest.approx(sites.lon[view.start], abs=1e-6)
    assert [w.seq for w in wps] == list(range(len(wps)))
    assert all(w.current == 0 and w.autocontinue == 1 for w in wps[1:])
    # The text format keeps 6 decimals of a degree (about 0.1 m).
    check_mission([(w.command, w.frame, w.param1, w.x, w.y, w.z) for w in wps[1:]], view,
                  sites, tol=1e-6)


def check_qgc(data: bytes, view: Any, sites: SiteTable) -> None:
    m = read_qgc(data)
    assert m["plannedHomePosition"][:2] == pytest.approx(
        [sites.lat[view.start], sites.lon[view.start]])
    if view.speed is not None:
        assert m["cruiseSpeed"] == m["hoverSpeed"] == view.speed
    items = m["items"]
    for it in items:
        if it["frame"] == MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT:
            assert it["AltitudeMode"] == 1 and it["Altitude"] == it["params"][6]
    check_mission([(it["command"], it["frame"], it["params"][0], it["params"][4],
                    it["params"][5], it["params"][6]) for it in items], view, sites, tol=1e-12)


def check_geojson(data: bytes, plan: Plan, sites: SiteTable, selected: list[int]) -> None:
    text = data.decode("utf-8")
    obj = geojson.loads(text)
    assert obj.is_valid, obj.errors()
    assert obj["type"] == "FeatureCollection"
    # The values from json itself: geojson's reader rounds positions to 6 decimals.
    obj = json.loads(text)
    feats = obj["features"]
    lines = [f for f in feats if f["geometry"]["type"] == "LineString"]
    points = [f for f in feats if f["geometry"]["type"] == "Point"]
    assert len(lines) + len(points) == len(feats)
    assert [f["properties"]["route"] for f in lines] == selected
    views = {v.index: v for v in route_views(plan, sites, None)}
    for f in lines:
        p = f["properties"]
        v = views[p["route"]]
        r = plan.routes[p["route"]]
        flown = [row for row, _ in v.flown()]
        want = [[sites.lon[i], sites.lat[i]] for i in flown]
        if len(want) == 1:
            want = want * 2
        assert np.allclose(f["geometry"]["coordinates"], want, rtol=0, atol=1e-9)  # [lon, lat]
        if r.closed:
            assert f["geometry"]["coordinates"][0] == f["geometry"]["coordinates"][-1]
        assert p["vehicle"] == plan.label(r) and p["sortie"] == r.sortie
        assert p["length_m"] == pytest.approx(r.length)
        assert p["duration_s"] == (None if r.duration is None else pytest.approx(r.duration))
        assert p["n_sites"] == len(v.waypoints) and p["kind"] == "route"
        assert p["end"] == {"closed": "start", "open": None}.get(
            v.end_kind, sites.label(v.end) if v.end is not None else None)
    want_points = [(k, order, row, role) for k in selected
                   for order, (row, role) in enumerate(views[k].stops())]
    got_points = [(f["properties"]["route"], f["properties"]["order"], f["properties"]["row"],
                   f["properties"]["role"]) for f in points]
    assert got_points == want_points
    for f in points:
        p = f["properties"]
        row = p["row"]
        assert f["geometry"]["coordinates"] == pytest.approx([sites.lon[row], sites.lat[row]],
                                                             abs=1e-9)
        assert p["id"] == (None if sites.ids is None else sites.ids[row])
        if p["role"] == "waypoint":
            assert p["alt_m"] == pytest.approx(expected_alt(sites, row))
            assert p["hold_s"] == pytest.approx(sites.hold(row))
        else:
            assert p["alt_m"] == sites.altitude(row) and p["hold_s"] is None


def check_csv(data: bytes, plan: Plan, sites: SiteTable, selected: list[int]) -> None:
    rows = list(csv.DictReader(io.StringIO(data.decode("utf-8"))))
    a, b = ("lat", "lon") if sites.kind == "geo" else ("x", "y")
    views = {v.index: v for v in route_views(plan, sites, None)}
    want = [(k, order, row, role) for k in selected
            for order, (row, role) in enumerate(views[k].flown())]
    got = [(int(r["route"]), int(r["order"]), int(r["row"]), r["role"]) for r in rows]
    assert got == want
    for r in rows:
        row = int(r["row"])
        assert (float(r[a]), float(r[b])) == tuple(sites.coords[row])
        assert r["vehicle"] == plan.label(plan.routes[int(r["route"])])
        assert r["id"] == ("" if sites.ids is None else str(sites.ids[row]))
    for k in selected:
        mine = [r for r in rows if int(r["route"]) == k]
        legs = [float(r["leg_m"]) for r in mine]
        assert legs[0] == 0.0
        assert float(mine[-1]["cum_m"]) == pytest.approx(sum(legs))
        # The plan's lengths were measured the same way (geodesic or planar).
        assert float(mine[-1]["cum_m"]) == pytest.approx(plan.routes[k].length, rel=1e-9)


def check_export(fmt: str, out: Export, plan: Plan, sites: SiteTable, route: int | None,
                 tmp_path: Path) -> None:
    selected = list(range(len(plan.routes))) if route is None else [route]
    if fmt == "geojson":
        assert out.media_type == "application/geo+json"
        check_geojson(out.data, plan, sites, selected)
    elif fmt == "csv":
        assert out.media_type == "text/csv"
        check_csv(out.data, plan, sites, selected)
    else:
        views = route_views(plan, sites, route)
        if route is None:
            files = members(out, plan, fmt)
        else:
            assert out.media_type != "application/zip"
            files = [out.data]
        for data, view in zip(files, views, strict=True):
            if fmt == "wpl":
                check_wpl(data, view, sites, tmp_path)
            else:
                check_qgc(data, view, sites)
        if len(files) == 1:
            assert out.media_type == ("text/plain" if fmt == "wpl" else "application/json")
            ext = ".waypoints" if fmt == "wpl" else ".plan"
            assert out.filename.endswith(ext)


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("end", ENDS)
@pytest.mark.parametrize("n_routes", [1, 3])
def test_every_format_reads_back_as_the_plan(tmp_path: Path, fmt: str, end: str,
                                             n_routes: int) -> None:
    rng = np.random.default_rng(7 + n_routes)
    sites = geo_sites(14, rng)
    plan = make_plan(sites, end, n_routes, rng)
    out = export(fmt, plan, sites)
    check_export(fmt, out, plan, sites, None, tmp_path)
    ext = {"geojson": ".geojson", "qgc-plan": ".plan", "wpl": ".waypoints", "csv": ".csv"}[fmt]
    mission = fmt in ("qgc-plan", "wpl")
    assert out.filename == ("plan.zip" if mission and n_routes > 1 else f"plan{ext}")
    # route=K: that route only, in one file named after its vehicle and sortie.
    k = n_routes - 1
    one = export(fmt, plan, sites, route=k, name="job1")
    check_export(fmt, one, plan, sites, k, tmp_path)
    assert one.filename == f"job1-{plan.label(plan.routes[k])}-0{ext}"


def test_the_fleetless_plan_is_one_closed_mission(tmp_path: Path) -> None:
    # The plan of a request without a fleet: the default single vehicle, label "v1".
    rng = np.random.default_rng(3)
    sites = geo_sites(6, rng, ids=False, alt=False)
    rows = np.array([2, 0, 5, 1, 4, 3], dtype=np.int32)
    plan = Plan(routes=(Route(vehicle=0, vehicle_type=0, sortie=0, sites=rows, closed=True,
                              length=route_length(sites.lat, sites.lon, rows, closed=True)),))
    out = export("wpl", plan, sites)
    assert out.filename == "plan.waypoints"
    wps = read_wpl(out.data, tmp_path)
    # home, takeoff, 5 waypoints, RTL; every waypoint at the default altitude, no hold.
    assert [w.command for w in wps] == [16, 22, *[16] * 5, 20]
    assert all(w.z == DEFAULT_ALT_M and w.param1 == 0 for w in wps[1:-1])
    check_export("geojson", export("geojson", plan, sites), plan, sites, None, tmp_path)
    check_export("csv", export("csv", plan, sites), plan, sites, None, tmp_path)


def test_planar_sites_export_csv_only(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    sites = SiteTable(coords=rng.uniform(0, 1000, (9, 2)), kind="planar")
    plan = make_plan(sites, "open", 2, rng, speed=None)
    check_export("csv", export("csv", plan, sites), plan, sites, None, tmp_path)
    header = export("csv", plan, sites).data.decode().splitlines()[0].split(",")
    assert "x" in header and "lat" not in header
    for fmt in ("geojson", "qgc-plan", "wpl"):
        with pytest.raises(InvalidInputError, match="needs geographic sites") as exc:
            export(fmt, plan, sites)
        assert exc.value.field == "format"


@pytest.mark.parametrize(("kwargs", "field", "needle"), [
    ({"fmt": "kml"}, "format", "geojson, qgc-plan, wpl, csv"),
    ({"route": 3}, "route", "0..2"),
    ({"route": -1}, "route", "not a route index"),
    ({"default_alt_m": float("nan")}, "default_alt_m", "> 0"),
    ({"default_alt_m": 0.0}, "default_alt_m", "> 0"),
])
def test_bad_requests_name_their_field(kwargs: dict[str, Any], field: str,
                                       needle: str) -> None:
    rng = np.random.default_rng(1)
    sites = geo_sites(8, rng)
    plan = make_plan(sites, "closed", 3, rng)
    args = {"fmt": "geojson", **kwargs}
    fmt = args.pop("fmt")
    with pytest.raises(InvalidInputError, match=needle) as exc:
        export(fmt, plan, sites, **args)
    assert exc.value.field == field


def test_routes_that_do_not_fit_the_sites_are_refused() -> None:
    rng = np.random.default_rng(2)
    sites = geo_sites(8, rng)
    plan = make_plan(sites, "closed", 1, rng)
    with pytest.raises(InvalidInputError, match="there are 5 sites"):
        export("csv", plan, SiteTable(coords=sites.coords[:5], kind="geo"))


def test_exports_are_deterministic_bytes() -> None:
    rng = np.random.default_rng(4)
    sites = geo_sites(12, rng)
    plan = make_plan(sites, "fixed", 3, rng)
    for fmt in FORMATS:
        assert export(fmt, plan, sites).data == export(fmt, plan, sites).data


def test_zip_member_names_stay_distinct_and_safe() -> None:
    # Labels that sanitise to the same name ("a/b" and "a b" -> "a_b") keep two files.
    rng = np.random.default_rng(6)
    sites = geo_sites(7, rng)
    base = make_plan(sites, "closed", 2, rng)
    fleet = Fleet(vehicles=(Vehicle(id="a/b"), Vehicle(id="a b")))
    routes = tuple(Route(vehicle=k, vehicle_type=k, sortie=0, sites=r.sites, closed=True,
                         length=r.length) for k, r in enumerate(base.routes))
    out = export("qgc-plan", Plan(routes=routes, fleet=fleet), sites, name="../x")
    with zipfile.ZipFile(io.BytesIO(out.data)) as zf:
        names = zf.namelist()
    assert len(set(names)) == 2 and all("/" not in n and " " not in n for n in names)


@st.composite
def random_plans(draw: st.DrawFn) -> tuple[SiteTable, Plan]:
    n = draw(st.integers(2, 25))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    end = draw(st.sampled_from(ENDS))
    n_depots = 2 if end == "fixed" else 1
    assume(n > n_depots or end != "fixed")
    n_routes = draw(st.integers(1, max(1, n - n_depots)))
    # Far from Zurich too: any latitude short of the poles, any longitude.
    lat0 = draw(st.floats(-80, 80))
    lon0 = draw(st.floats(-179, 179))
    coords = np.column_stack([lat0 + rng.uniform(-0.5, 0.5, n),
                              lon0 + rng.uniform(-0.5, 0.5, n)])
    alt = np.where(rng.random(n) < 0.5, rng.uniform(-5, 120, n), np.nan)
    hold = np.where(rng.random(n) < 0.5, rng.uniform(0, 60, n), np.nan)
    ids = draw(st.sampled_from([None, "int", "str"]))
    id_list: list[int | str] | None = (
        None if ids is None else
        [i * 3 for i in range(n)] if ids == "int" else [f"p{i}" for i in range(n)])
    sites = SiteTable(coords=coords, kind="geo", ids=id_list, alt_m=alt, hold_s=hold)
    speed = draw(st.sampled_from([None, 8.0]))
    return sites, make_plan(sites, end, n_routes, rng, speed=speed)


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=random_plans(), fmt=st.sampled_from(FORMATS))
def test_random_plans_read_back(tmp_path: Path, data: tuple[SiteTable, Plan],
                                fmt: str) -> None:
    sites, plan = data
    check_export(fmt, export(fmt, plan, sites), plan, sites, None, tmp_path)


def test_wpl_is_written_by_pymavlink_and_loads_in_mavwp(tmp_path: Path) -> None:
    # A hold on a waypoint and a site altitude reach the loader's items unchanged.
    sites = SiteTable(coords=np.array([[47.0, 8.0], [47.001, 8.002], [47.002, 8.0]]),
                      kind="geo", ids=["home", "a", "b"], alt_m=np.array([np.nan, 55.5, 12]),
                      hold_s=np.array([np.nan, 7.25, np.nan]))
    rows = np.array([0, 1, 2], dtype=np.int32)
    plan = Plan(routes=(Route(0, 0, 0, rows, True,
                              route_length(sites.lat, sites.lon, rows, closed=True)),))
    wps = read_wpl(export("wpl", plan, sites).data, tmp_path)
    assert [(w.command, w.param1, w.z) for w in wps[2:4]] == [(16, 7.25, 55.5), (16, 0, 12)]
    assert wps[1].z == 55.5  # take off to the first waypoint's altitude
    assert not any(math.isnan(v) for w in wps for v in (w.param1, w.param4, w.x, w.y, w.z))
