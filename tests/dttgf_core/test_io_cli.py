import csv as csvmod
import io
import json
import re

import geojson
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink import mavwp

from dttgf_core.cli import main
from dttgf_core.errors import InvalidInputError
from dttgf_core.geo import route_length
from dttgf_core.io import read_instance, read_sites

PTS = np.array([[0.5, 1.0], [2.0, 3.5], [4.0, 0.25], [1.0, 1.0], [3.0, 3.0]])


def write_all(tmp_path):
    tsp = tmp_path / "a.tsp"
    tsp.write_text("NAME : a\nTYPE : TSP\nDIMENSION : 5\nEDGE_WEIGHT_TYPE : EUC_2D\n"
                   "NODE_COORD_SECTION\n" + "".join(f"{i + 1} {x} {y}\n" for i, (x, y) in
                                                    enumerate(PTS)) + "EOF\n")
    csv = tmp_path / "a.csv"
    csv.write_text("id,y,x\n" + "".join(f"s{i},{y},{x}\n" for i, (x, y) in enumerate(PTS)))
    fu = tmp_path / "a.txt"
    line = " ".join(f"{x} {y}" for x, y in PTS) + " output 1 2 3 4 5 1 \n"
    fu.write_text(line + " ".join(f"{x + 1} {y}" for x, y in PTS) + " output 1 2 3 4 5 1 ")
    return tsp, csv, fu


def test_readers_agree(tmp_path):
    tsp, csv, fu = write_all(tmp_path)
    for path in (tsp, csv, fu):
        assert np.allclose(read_instance(path), PTS)
    assert np.allclose(read_instance(fu, "fu", 1), PTS + np.array([1.0, 0.0]))
    with pytest.raises(InvalidInputError, match="out of range"):
        read_instance(fu, "fu", 2)


def test_cli_solve_writes_json(tmp_path, capsys):
    _, csv, _ = write_all(tmp_path)
    out = tmp_path / "r.json"
    assert main(["solve", str(csv), "--out", str(out), "--seed", "3", "-q"]) == 0
    doc = json.loads(out.read_text())
    assert doc["n"] == 5 and sorted(doc["tour"]) == list(range(5))
    # Today's keys, plus the routes every result carries (here the tour, from row 0).
    assert set(doc) == {"n", "tour", "length", "solver", "decoder", "seed", "deterministic",
                        "timings", "startup_s", "kind", "unit", "routes", "totals"}
    assert doc["kind"] == "planar" and doc["unit"] == "input"
    (route,) = doc["routes"]
    assert route["sites"][0] == "s0" and sorted(route["sites"]) == [f"s{i}" for i in range(5)]
    assert route["length"] == pytest.approx(doc["length"]) and route["vehicle"] == "v1"
    assert doc["totals"]["n_routes"] == 1
    assert doc["deterministic"]  # no time limit: no clock decided the tour
    assert doc["seed"] == 3


@pytest.mark.parametrize(
    ("content", "args", "needle"),
    [("x,y\n1,nan\n2,3\n", [], "not finite"),
     ("x,y\n1,2\n", ["--solver", "bogus"], "valid names are"),
     ("x,y\n1,2\n", ["--decoder-params", "{bad"], "not JSON")],
)
def test_cli_bad_input_is_one_line_and_nonzero(tmp_path, capsys, content, args, needle):
    p = tmp_path / "bad.csv"
    p.write_text(content)
    assert main(["solve", str(p), "-q", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "Traceback" not in err and len(err.splitlines()) == 1


def test_cli_missing_file(capsys):
    assert main(["solve", "/nonexistent/x.csv", "-q"]) == 2
    assert "no such file" in capsys.readouterr().err


def test_cli_loads_the_kernels_before_a_time_limit_starts(tmp_path, capsys):
    _, csv, _ = write_all(tmp_path)
    out = tmp_path / "r.json"
    assert main(["solve", str(csv), "--out", str(out), "--time-limit", "0.2"]) == 0
    assert "kernels loaded in" in capsys.readouterr().err
    doc = json.loads(out.read_text())
    assert not doc["deterministic"]
    # What came before planning is reported, outside the limit's planning seconds.
    startup = doc["startup_s"]
    assert 0.0 < startup["kernels"] <= startup["total"]
    # Without a time limit there is nothing to protect: no extra run.
    assert main(["solve", str(csv), "--out", str(out)]) == 0
    assert "kernels loaded in" not in capsys.readouterr().err
    assert json.loads(out.read_text())["startup_s"]["kernels"] == 0.0


# --- sites: lat/lon CSV, GeoJSON points, planar files -----------------------------------

GEO = np.array([[47.3769, 8.5417], [47.38, 8.55], [47.37, 8.53], [47.39, 8.54],
                [47.365, 8.56], [47.385, 8.525]])
GEO_CSV = ("ID,Latitude,Longitude,alt_m,hold_s\n"
           "base,47.3769,8.5417,,\n7,47.38,8.55,40,5\nb,47.37,8.53,,\n"
           "c,47.39,8.54,25,\nd,47.365,8.56,,10\ne,47.385,8.525,,\n")


def write_geojson(path, coords, props):
    feats = [geojson.Feature(geometry=geojson.Point((lon, lat), precision=12), properties=p)
             for (lat, lon), p in zip(coords, props, strict=True)]
    path.write_text(geojson.dumps(geojson.FeatureCollection(feats)))
    return path


def test_read_sites_lat_lon_csv(tmp_path):
    p = tmp_path / "s.csv"
    p.write_text(GEO_CSV)
    s = read_sites(p)
    assert s.kind == "geo" and np.array_equal(s.coords, GEO)
    # An id written as an integer is one, so --vehicles '{"start": 7}' names it.
    assert s.ids == ["base", 7, "b", "c", "d", "e"]
    assert s.alt_m is not None and s.hold_s is not None
    assert np.array_equal(np.isnan(s.alt_m), [True, False, True, False, True, True])
    assert s.altitude(1) == 40 and s.altitude(0) is None and s.hold(4) == 10 and s.hold(0) == 0
    assert np.array_equal(read_instance(p), GEO)


def test_read_sites_planar_files_keep_todays_behaviour(tmp_path):
    tsp, csv, fu = write_all(tmp_path)
    for path in (tsp, fu):
        s = read_sites(path)
        assert s.kind == "planar" and s.ids is None and np.allclose(s.coords, PTS)
    s = read_sites(csv)  # "id,y,x": columns by name
    assert s.kind == "planar" and s.ids == [f"s{i}" for i in range(5)]
    assert np.allclose(s.coords, PTS)
    bare = tmp_path / "bare.csv"
    bare.write_text("".join(f"{x},{y}\n" for x, y in PTS))
    s = read_sites(bare)
    assert s.kind == "planar" and s.ids is None and np.allclose(s.coords, PTS)


def test_read_sites_geojson_points(tmp_path):
    props = [{"id": "base"}, {"id": 2, "alt_m": 40.5}, {"id": "b", "hold_s": 3},
             {"id": "c"}, {"id": "d"}, {"id": "e", "alt_m": None}]
    s = read_sites(write_geojson(tmp_path / "s.geojson", GEO, props))
    assert s.kind == "geo" and np.allclose(s.coords, GEO, rtol=0, atol=1e-12)  # (lat, lon)
    assert s.ids == ["base", 2, "b", "c", "d", "e"]
    assert s.altitude(1) == 40.5 and s.altitude(5) is None and s.hold(2) == 3
    # No ids at all: sites are named by row; the suffix is not needed to detect it.
    s = read_sites(write_geojson(tmp_path / "anon.txt", GEO, [{}] * len(GEO)))
    assert s.kind == "geo" and s.ids is None and s.alt_m is None and s.hold_s is None


@pytest.mark.parametrize(("name", "content", "where", "needle"), [
    ("a.csv", "lat,lon\n47,8\n91,8\n", "a.csv:3", "latitude 91.0 is outside"),
    ("a.csv", "lat,lon\n47,8\n\n47,-181\n", "a.csv:4", "longitude -181.0 is outside"),
    ("a.csv", "lat,lon\n47,nan\n", "a.csv:2", "not finite"),
    ("a.csv", "lat,lon\n47,east\n", "a.csv:2", "not a number"),
    ("a.csv", "id,lat,lon\nx,47,8\ny,47,8\nx,47.1,8\n", "a.csv:4", "duplicate id 'x' "
     "(first at a.csv:2)"),
    ("a.csv", "lat,y\n47,8\n", "a.csv:1", "needs a longitude"),
    ("a.csv", "lat,lon,x,y\n47,8,1,2\n", "a.csv:1", "keep one pair"),
    ("a.csv", "lat,lon,hold_s\n47,8,-1\n", "a.csv:2", "negative"),
    ("a.csv", "lat,lon,id\n47,8\n", "a.csv:2", "at least 3 columns"),
    ("a.geojson", '{"type": "FeatureCollection", "features": [{"type": "Feature", '
     '"geometry": {"type": "LineString", "coordinates": [[8, 47], [8, 48]]}, '
     '"properties": {}}]}', "a.geojson:features[0]", "expected a Point"),
    ("a.geojson", '{"type": "Point", "coordinates": [8, 47]}', "a.geojson", "FeatureCollection"),
    ("a.geojson", '{"type": "FeatureCollection", "features": [{"type": "Feature", '
     '"geometry": {"type": "Point", "coordinates": [8, 95]}, "properties": {}}]}',
     "a.geojson:features[0]", "latitude 95"),
    ("a.geojson", '{"type": "FeatureCollection", "features": [{"type": "Feature", '
     '"geometry": {"type": "Point", "coordinates": [8, 45]}, "properties": {"id": 1}}, '
     '{"type": "Feature", "geometry": {"type": "Point", "coordinates": [8, 46]}, '
     '"properties": {"id": 1}}]}', "a.geojson:features[1]", "duplicate id 1"),
])
def test_read_sites_errors_name_the_place(tmp_path, name, content, where, needle):
    p = tmp_path / name
    p.write_text(content)
    with pytest.raises(InvalidInputError, match=re.escape(needle)) as exc:
        read_sites(p)
    assert exc.value.field == where


geo_points = st.lists(st.tuples(st.floats(-90, 90), st.floats(-180, 180)), min_size=1,
                      max_size=30)


@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(pts=geo_points, with_alt=st.booleans())
def test_geo_sites_round_trip_through_csv_and_geojson(tmp_path, pts, with_alt):
    coords = np.array(pts, dtype=np.float64)
    alt = [float(a) for a in np.linspace(5, 90, len(pts))]
    c = tmp_path / "r.csv"
    c.write_text("lat,lon,id" + (",alt_m" if with_alt else "") + "\n" + "".join(
        f"{la!r},{lo!r},p{i}" + (f",{alt[i]!r}" if with_alt else "") + "\n"
        for i, (la, lo) in enumerate(pts)))
    g = write_geojson(tmp_path / "r.geojson", pts,
                      [{"id": f"p{i}", **({"alt_m": alt[i]} if with_alt else {})}
                       for i in range(len(pts))])
    for path, tol in ((c, 0.0), (g, 1e-12)):
        s = read_sites(path)
        assert s.kind == "geo" and s.ids == [f"p{i}" for i in range(len(pts))]
        assert np.allclose(s.coords, coords, rtol=0, atol=tol)
        if with_alt:
            assert s.alt_m is not None and np.allclose(s.alt_m, alt)
        else:
            assert s.alt_m is None


# --- the CLI with sites, fleets and exports ---------------------------------------------

def geo_csv(tmp_path):
    p = tmp_path / "sites.csv"
    p.write_text(GEO_CSV)
    return p


def test_cli_warns_about_a_swapped_site(tmp_path, capsys):
    p = tmp_path / "sites.csv"
    p.write_text(GEO_CSV.replace("d,47.365,8.56", "d,8.56,47.365"))
    assert main(["solve", str(p), "--out", str(tmp_path / "r.json"), "-q"]) == 0
    err = capsys.readouterr().err
    assert "dttgf: warning: sites[4] (id 'd') at lat 8.56, lon 47.365 is " in err
    assert "with lat and lon swapped it would be" in err
    assert main(["solve", str(geo_csv(tmp_path)), "--out", str(tmp_path / "r.json"),
                 "-q"]) == 0
    assert "warning" not in capsys.readouterr().err


def test_cli_geo_sites_report_geodesic_routes(tmp_path):
    out = tmp_path / "r.json"
    assert main(["solve", str(geo_csv(tmp_path)), "--out", str(out), "-q", "--home", "c"]) == 0
    doc = json.loads(out.read_text())
    assert doc["kind"] == "geo" and doc["unit"] == "m"
    (route,) = doc["routes"]
    ids = ["base", 7, "b", "c", "d", "e"]
    assert route["sites"][0] == "c" and sorted(map(str, route["sites"])) == sorted(map(str, ids))
    rows = np.array([ids.index(i) for i in route["sites"]])
    want = route_length(GEO[:, 0], GEO[:, 1], rows, closed=True)
    assert route["length"] == pytest.approx(want) and route["closed"]
    assert doc["length"] == pytest.approx(want)  # the giant tour is the route
    assert doc["totals"] == {"length": pytest.approx(want), "max_route": pytest.approx(want),
                             "max_vehicle": pytest.approx(want), "n_routes": 1}
    # Metres, not degrees: the sites span about 3.5 km.
    assert 3_000 < want < 20_000


@pytest.mark.parametrize("suffix", [".geojson", ".plan", ".waypoints", ".csv"])
def test_cli_export_writes_a_file_its_reader_loads(tmp_path, suffix):
    dest = tmp_path / f"mission{suffix}"
    out = tmp_path / "r.json"
    assert main(["solve", str(geo_csv(tmp_path)), "-q", "--out", str(out), "--home", "7",
                 "--export", str(dest), "--alt-m", "45"]) == 0
    route = json.loads(out.read_text())["routes"][0]
    ids = ["base", 7, "b", "c", "d", "e"]
    order = [ids.index(i) for i in route["sites"]]
    assert order[0] == 1
    data = dest.read_bytes()
    if suffix == ".geojson":
        assert geojson.loads(data.decode()).is_valid
        line = json.loads(data)["features"][0]["geometry"]["coordinates"]
        assert np.allclose(line, [[GEO[i, 1], GEO[i, 0]] for i in [*order, order[0]]])
    elif suffix == ".plan":
        items = json.loads(data)["mission"]["items"]
        assert [it["command"] for it in items] == [22, *[16] * 5, 20]
        assert [it["params"][6] for it in items[1:-1]] == [
            {0: 45.0, 1: 40.0, 3: 25.0}.get(i, 45.0) for i in order[1:]]
    elif suffix == ".waypoints":
        loader = mavwp.MAVWPLoader()
        assert loader.load(str(dest)) == 8
        assert [loader.wp(i).command for i in range(8)] == [16, 22, *[16] * 5, 20]
        assert np.allclose([[loader.wp(i).x, loader.wp(i).y] for i in range(2, 7)],
                           GEO[order[1:]], atol=1e-6)
    else:
        rows = list(csvmod.DictReader(io.StringIO(data.decode())))
        assert [int(r["row"]) for r in rows] == [*order, order[0]]
        assert float(rows[-1]["cum_m"]) == pytest.approx(route["length"])


@pytest.mark.parametrize(("args", "needle"), [
    (["--home", "nowhere"], "--home: 'nowhere' is not the id of any site"),
    (["--vehicles", "[{bad"], "--vehicles: not JSON"),
    (["--vehicles", '[{"end": "zz"}]'], "vehicles[0].end: 'zz' is not the id of any site"),
    (["--vehicles", '[{"speed": 3}]'], "vehicles[0].speed: unknown field"),
    (["--vehicles", "@/nonexistent/fleet.json"], "--vehicles: cannot read"),
    (["--objective", "min_max"], "--objective: needs --vehicles"),
    (["--export", "x.kml"], "export: no format for the suffix '.kml'"),
])
def test_cli_fleet_and_export_errors_are_one_line(tmp_path, capsys, args, needle):
    assert main(["solve", str(geo_csv(tmp_path)), "-q", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "Traceback" not in err and len(err.splitlines()) == 1


def test_cli_planar_sites_cannot_export_a_mission(tmp_path, capsys):
    _, csv, _ = write_all(tmp_path)
    assert main(["solve", str(csv), "-q", "--export", str(tmp_path / "m.plan")]) == 2
    assert "needs geographic sites" in capsys.readouterr().err
    assert not (tmp_path / "m.plan").exists()
    assert main(["solve", str(csv), "-q", "--export", str(tmp_path / "m.csv")]) == 0
    rows = list(csvmod.DictReader(io.StringIO((tmp_path / "m.csv").read_text())))
    assert {"x", "y"} <= set(rows[0]) and len(rows) == len(PTS) + 1


def test_cli_fleet_open_paths_export_one_mission_per_route(tmp_path):
    dest = tmp_path / "m.waypoints"
    out = tmp_path / "r.json"
    fleet = '[{"id": "uav", "count": 2, "end": null, "speed_m_s": 10}]'
    assert main(["solve", str(geo_csv(tmp_path)), "-q", "--out", str(out), "--vehicles", fleet,
                 "--objective", "min_max", "--export", str(dest)]) == 0
    doc = json.loads(out.read_text())
    ids = ["base", 7, "b", "c", "d", "e"]
    routes = doc["routes"]
    assert doc["totals"]["n_routes"] == len(routes) >= 1
    assert all(r["sites"][0] == "base" and r["end"] is None and not r["closed"]
               for r in routes)
    visited = sorted(str(i) for r in routes for i in r["sites"][1:])
    assert visited == sorted(str(i) for i in ids[1:])  # every waypoint exactly once
    for r in routes:
        rows = np.array([ids.index(i) for i in r["sites"]])
        length = route_length(GEO[:, 0], GEO[:, 1], rows, closed=False)
        assert r["length"] == pytest.approx(length)
        hold = sum({7: 5.0, "d": 10.0}.get(i, 0.0) for i in r["sites"][1:])
        assert r["duration_s"] == pytest.approx(length / 10 + hold)
        # One mission per route beside --export: home, takeoff, waypoints; no RTL.
        loader = mavwp.MAVWPLoader()
        n = loader.load(str(tmp_path / f"m-{r['vehicle']}-{r['sortie']}.waypoints"))
        assert [loader.wp(i).command for i in range(n)] == [16, 22, *[16] * (len(rows) - 1)]
        assert np.allclose([[loader.wp(i).x, loader.wp(i).y] for i in range(2, n)],
                           GEO[rows[1:]], atol=1e-6)
    assert doc["totals"]["max_vehicle"] == pytest.approx(max(r["length"] for r in routes))


def test_cli_fleet_from_a_file_with_a_fixed_end(tmp_path):
    spec = tmp_path / "fleet.json"
    spec.write_text(json.dumps({"vehicles": [{"id": "a", "end": "e", "max_sites": 3}],
                                "objective": "min_total"}))
    dest = tmp_path / "m.geojson"
    out = tmp_path / "r.json"
    assert main(["solve", str(geo_csv(tmp_path)), "-q", "--out", str(out), "--vehicles",
                 f"@{spec}", "--export", str(dest)]) == 0
    routes = json.loads(out.read_text())["routes"]
    assert all(r["sites"][0] == "base" and r["sites"][-1] == "e" and r["end"] == "e"
               and len(r["sites"]) - 2 <= 3 for r in routes)
    obj = geojson.loads(dest.read_text())
    assert obj.is_valid
    ends = [f["properties"]["id"] for f in json.loads(dest.read_text())["features"]
            if f["properties"]["kind"] == "site" and f["properties"]["role"] == "end"]
    assert ends == ["e"] * len(routes)
