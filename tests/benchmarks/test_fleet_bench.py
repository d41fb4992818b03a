"""The fleet benchmarks' helpers: instances, limits, the checker and the anchors' decoding."""

from __future__ import annotations

import importlib.util
import itertools
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from benchmarks import fleet, fleet_runners
from benchmarks.fleet_instances import (
    ceil_distance_matrix,
    central_site,
    check_routes,
    clustered,
    greedy_split_count,
    hilbert_order,
    limit_for_routes,
    make_instance,
    max_depot_distance,
    route_length,
    uniform,
)


def has(mod: str) -> bool:
    return importlib.util.find_spec(mod) is not None


def run_child(req: dict[str, object], coords: np.ndarray, tmp: Path) -> dict[str, object]:
    """One runner in its own process, as the benchmark runs it (elkai keeps LKH-3's
    global state between calls: a TSP after an mTSP in one process crashes)."""
    np.save(tmp / "c.npy", coords)
    (tmp / "req.json").write_text(json.dumps(dict(req, coords=str(tmp / "c.npy"))))
    root = Path(__file__).resolve().parents[2]
    p = subprocess.run([sys.executable, "-m", "benchmarks.fleet_runners",
                        str(tmp / "req.json")], capture_output=True, text=True, cwd=root,
                       env=dict(os.environ, PYTHONPATH=str(root)), check=True)
    out: dict[str, object] = json.loads(p.stdout.strip().splitlines()[-1])
    return out


def tour_len(c: np.ndarray, order: np.ndarray) -> float:
    p = c[order]
    return float(np.hypot(*(np.roll(p, -1, axis=0) - p).T).sum())


# --- instances ---------------------------------------------------------------------------

@pytest.mark.parametrize("dist", ["uniform", "clustered"])
def test_instances_are_deterministic_by_seed(dist: str) -> None:
    a, b, c = make_instance(dist, 500, 3), make_instance(dist, 500, 3), make_instance(dist, 500, 4)
    assert a.shape == (500, 2) and a.dtype == np.float64
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.min() >= 0.0 and a.max() <= 1.0


def test_clustered_is_clustered_and_fills_the_square() -> None:
    from scipy.spatial import cKDTree

    c, u = clustered(2000, 0), uniform(2000, 0)
    assert c.min() == 0.0 and c.max() == 1.0
    nn_c = cKDTree(c).query(c, k=2)[0][:, 1].mean()
    nn_u = cKDTree(u).query(u, k=2)[0][:, 1].mean()
    assert nn_c < 0.7 * nn_u


def test_unknown_distribution() -> None:
    with pytest.raises(ValueError, match="unknown distribution"):
        make_instance("gaussian", 10, 0)


def test_central_site() -> None:
    c = np.array([[0.0, 0.0], [1.0, 1.0], [0.45, 0.55], [0.9, 0.1]])
    assert central_site(c) == 2


def test_hilbert_order_is_a_local_permutation() -> None:
    c = uniform(2000, 1)
    order = hilbert_order(c)
    assert sorted(order.tolist()) == list(range(2000))
    # A space-filling curve is within ~25-40% of an optimal tour; a random order is ~20x.
    assert tour_len(c, order) < 1.5 * 0.7124 * np.sqrt(2000)


# --- greedy split and limits -------------------------------------------------------------

def split_reference(c: np.ndarray, seq: list[int], depot: int, limit: float) -> list[list[int]]:
    """The greedy split built as explicit routes (the checker measures them)."""
    routes: list[list[int]] = [[]]
    for s in seq:
        if s == depot:
            continue
        if routes[-1] and route_length(c, depot, [*routes[-1], s], depot) > limit:
            routes.append([])
        routes[-1].append(s)
    return routes


def test_greedy_split_count_matches_explicit_routes() -> None:
    c = uniform(300, 2)
    depot = central_site(c)
    order = hilbert_order(c)
    reach = 2 * max_depot_distance(c, depot)
    counts = []
    for f in (1.01, 1.2, 2.0, 4.0, 15.0):
        ref = split_reference(c, order.tolist(), depot, f * reach)
        assert check_routes(c, ref, start=depot, max_distance=f * reach).ok
        counts.append(greedy_split_count(c, order, depot, f * reach))
        assert counts[-1] == len(ref)
    assert counts == sorted(counts, reverse=True) and counts[0] > counts[-1]
    with pytest.raises(ValueError, match="out of reach"):
        greedy_split_count(c, order, depot, 0.99 * reach)


def test_limit_for_routes_is_the_smallest_limit_for_the_target() -> None:
    c = clustered(1000, 5)
    depot = central_site(c)
    order = hilbert_order(c)
    lim = limit_for_routes(c, depot, 4)
    assert not lim.at_floor
    assert greedy_split_count(c, order, depot, lim.limit) <= 4
    assert greedy_split_count(c, order, depot, lim.limit * (1 - 1e-5)) > 4
    assert lim.factor == pytest.approx(lim.limit / (2 * max_depot_distance(c, depot)))
    floor = limit_for_routes(c, depot, 10_000)
    assert floor.at_floor and floor.factor == pytest.approx(1.02)


# --- the checker -------------------------------------------------------------------------

def square() -> np.ndarray:
    # 0: depot at the origin; 1..4 the corners of a square of side 2 around it.
    return np.array([[0, 0], [1, 1], [1, -1], [-1, -1], [-1, 1]], dtype=np.float64)


def test_check_accepts_a_valid_plan_and_measures_it() -> None:
    c = square()
    r = check_routes(c, [[1, 2], [3, 4], []], start=0, max_distance=2 + 2 * np.sqrt(2))
    assert r.ok, r.errors
    assert r.n_routes == 2
    assert r.lengths == pytest.approx([2 + 2 * np.sqrt(2)] * 2)
    assert r.total == pytest.approx(4 + 4 * np.sqrt(2))


@pytest.mark.parametrize(("routes", "kw", "msg"), [
    ([[1, 2], [3]], {}, "not visited"),
    ([[1, 2], [2, 3, 4]], {}, "visited twice"),
    ([[1, 2, 0], [3, 4]], {}, "depot as a waypoint"),
    ([[1, 2], [3, 5]], {}, "outside"),
    ([[1, 2, 3, 4]], {"max_distance": 8.0}, "> limit"),
    ([[1], [2], [3, 4]], {"max_routes": 2}, "3 routes > 2"),
    ([[1], [2, 3, 4]], {"max_sites": 2}, "3 waypoints > max_sites 2"),
])
def test_check_rejects(routes: list[list[int]], kw: dict[str, Any], msg: str) -> None:
    r = check_routes(square(), routes, start=0, **kw)
    assert not r.ok
    assert any(msg in e for e in r.errors), r.errors


def test_check_open_path() -> None:
    c = square()
    ok = check_routes(c, [[0, 2, 3]], start=1, end=4)
    assert ok.ok, ok.errors
    assert ok.total == pytest.approx(np.sqrt(2) + np.sqrt(2) + 2 + 2)
    assert not check_routes(c, [[0, 2, 3, 4]], start=1, end=4).ok
    # An empty open route flies from start to end.
    two = np.array([[0.0, 0.0], [3.0, 4.0]])
    assert check_routes(two, [[]], start=0, end=1).total == pytest.approx(5.0)


def test_ceil_distance_matrix_rounds_up() -> None:
    c = uniform(50, 0)
    d = ceil_distance_matrix(c, 1e6, block=7)
    exact = np.hypot(*(c[:, None, :] - c[None, :, :]).transpose(2, 0, 1)) * 1e6
    assert (d >= exact).all() and (d < exact + 1).all()


# --- decoding the anchors' answers -------------------------------------------------------

def test_mtsp_routes_splits_at_the_depot_and_its_copies() -> None:
    sites = np.array([7, 3, 5, 1, 0])  # node k is sites[k - 1]; node 1 the depot
    # n = 5, 3 salesmen: nodes 6 and 7 are copies of the depot.
    assert fleet_runners.mtsp_routes([2, 6, 3, 4, 1, 5, 7], 5, sites) == [[5, 1], [0], [3]]


def test_path_from_cycle_walks_away_from_the_end() -> None:
    assert fleet_runners.path_from_cycle(np.array([4, 0, 9, 2, 7]), 0, 4) == ([9, 2, 7], True)
    assert fleet_runners.path_from_cycle(np.array([4, 0, 9, 2, 7]), 0, 9) == ([4, 7, 2], True)
    assert fleet_runners.path_from_cycle(np.array([4, 0, 9, 2, 7]), 0, 2) == ([9, 7, 4], False)


def test_dummy_path_matrix() -> None:
    c = uniform(6, 0)
    text = fleet_runners.dummy_path_problem(c, 1, 4, 1e3)
    body = text.split("EDGE_WEIGHT_SECTION\n")[1].replace("EOF", "").split()
    m = np.array(body, dtype=np.int64).reshape(7, 7)
    assert (m == m.T).all() and (np.diag(m) == 0).all()
    assert m[6, 1] == m[6, 4] == 0 and (m[6, [0, 2, 3, 5]] > 4 * m[:6, :6].max()).all()
    assert m[0, 3] == round(1e3 * float(np.hypot(*(c[0] - c[3]))))


@pytest.mark.parametrize(("mode", "n_types", "objective"), [
    ("min_total", 1, "min_total"), ("min_max", 1, "min_max"), ("path", 1, "min_total")])
def test_dttgf_fleet(mode: str, n_types: int, objective: str) -> None:
    req = {"mode": mode, "depot": 3, "max_distance": 2.5, "vehicles": 4, "start": 1, "end": 2}
    f, home = fleet_runners.dttgf_fleet(req, uniform(10, 0))
    v = f.vehicles[0]
    assert len(f.vehicles) == n_types and f.objective == objective
    if mode == "min_total":
        assert (home, v.max_distance, v.count, v.sortie_cap, v.max_sites) == (
            3, 2.5, 1, None, None)
        capped, _ = fleet_runners.dttgf_fleet(dict(req, max_sites=7), uniform(10, 0))
        assert capped.vehicles[0].max_sites == 7
    elif mode == "min_max":
        assert (home, v.count, v.max_distance, v.sortie_cap) == (3, 4, None, 1)
    else:
        assert (home, v.start, v.end, v.count) == (1, 1, 2, 1)


@pytest.mark.skipif(not has("pyvrp"), reason="pyvrp (bench extra) not installed")
def test_pyvrp_answer_decodes_to_a_valid_plan() -> None:
    from pyvrp import solve
    from pyvrp.stop import MaxIterations

    c = uniform(40, 1)
    depot = central_site(c)
    limit = 1.3 * 2 * max_depot_distance(c, depot)
    data, client_site = fleet_runners.pyvrp_data(c, depot, 20, limit, 1e6)
    assert sorted([depot, *client_site.tolist()]) == list(range(40))
    res = solve(data, stop=MaxIterations(300), seed=1, display=False)
    assert res.is_feasible()
    routes = fleet_runners.pyvrp_routes(res.best, client_site)
    chk = check_routes(c, routes, start=depot, max_distance=limit)
    assert chk.ok, chk.errors
    # PyVRP's integer distances are ours x 1e6 rounded up: at most one unit per arc above.
    assert chk.total * 1e6 <= res.best.distance() <= chk.total * 1e6 + 40 + chk.n_routes


def ortools_python() -> str | None:
    """An interpreter that can import OR-Tools: ``$DTTGF_ORTOOLS_PYTHON`` (its own venv, see
    ``benchmarks/fleet_ortools.py``) or this one. OR-Tools is only ever run in a child
    process: beside the service's protobuf 7 in one process it can abort the interpreter."""
    py = os.environ.get("DTTGF_ORTOOLS_PYTHON", sys.executable)
    try:
        ok = subprocess.run([py, "-c", "import ortools.constraint_solver.pywrapcp"],
                            capture_output=True, timeout=60).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        ok = False
    return py if ok else None


ORTOOLS_PY = ortools_python()


@pytest.mark.skipif(ORTOOLS_PY is None, reason="no interpreter with ortools (bench-ortools)")
@pytest.mark.parametrize("mode", ["min_total", "min_max"])
def test_ortools_answer_decodes_to_a_valid_plan(mode: str, tmp_path: Path) -> None:
    assert ORTOOLS_PY is not None
    c = uniform(25, 2)
    depot = central_site(c)
    limit = 1.5 * 2 * max_depot_distance(c, depot)
    np.save(tmp_path / "c.npy", c)
    req = {"mode": mode, "depot": depot, "vehicles": 4, "max_distance": limit,
           "scale": 1e6, "time_s": 0.5, "clock": "search", "coords": str(tmp_path / "c.npy")}
    (tmp_path / "req.json").write_text(json.dumps(req))
    script = Path(__file__).resolve().parents[2] / "benchmarks" / "fleet_ortools.py"
    p = subprocess.run([ORTOOLS_PY, str(script), str(tmp_path / "req.json")],
                       capture_output=True, text=True, check=True, timeout=120)
    out = json.loads(p.stdout.strip().splitlines()[-1])
    assert out["routes"] is not None and len(out["routes"]) == 4
    kw = {"max_distance": limit} if mode == "min_total" else {"max_routes": 4}
    chk = check_routes(c, out["routes"], start=depot, **kw)
    assert chk.ok, chk.errors
    if mode == "min_max":
        assert chk.n_routes >= 2  # the span cost spreads the sites over vehicles


@pytest.mark.skipif(not has("elkai"), reason="elkai (bench extra) not installed")
def test_lkh_mtsp_answer_decodes_to_k_routes(tmp_path: Path) -> None:
    c = uniform(60, 3)
    depot = central_site(c)
    req = {"solver": "lkh-mtsp", "depot": depot, "vehicles": 3, "scale": 1e6, "time_s": 0.5}
    out: Any = run_child(req, c, tmp_path)
    chk = check_routes(c, out["routes"], start=depot, max_routes=3)
    assert chk.ok, chk.errors
    assert chk.n_routes == 3
    # Min-max: the longest route is well under the single tour's length.
    assert chk.longest < 0.75 * chk.total


@pytest.mark.skipif(not has("elkai"), reason="elkai (bench extra) not installed")
def test_lkh_path_is_the_optimal_path_on_a_tiny_instance(tmp_path: Path) -> None:
    c = uniform(9, 4)
    s, e = 2, 7
    mid = [i for i in range(9) if i not in (s, e)]
    best = min(route_length(c, s, list(p), e) for p in itertools.permutations(mid))
    out: Any = run_child({"solver": "lkh-path", "start": s, "end": e, "scale": 1e6,
                          "time_s": 0.5}, c, tmp_path)
    assert out["ends_fixed"]
    chk = check_routes(c, out["routes"], start=s, end=e, max_routes=1)
    assert chk.ok, chk.errors
    assert chk.total == pytest.approx(best, rel=1e-5)


@pytest.mark.skipif(not has("elkai"), reason="elkai (bench extra) not installed")
def test_open_path_table_end_to_end(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fleet.main(["open-path", "--sizes", "12", "--time", "0.2", "--dists", "uniform",
                "--solvers", "lkh-path", "--results", str(tmp_path)])
    rec = json.loads((tmp_path / "fleet_open_path.jsonl").read_text().splitlines()[-1])
    assert rec["status"] == "ok" and rec["routes"] == 1 and rec["check_errors"] == []
    assert rec["commit"] and rec["machine"]["cpus"]
    assert "| uniform | 12 |" in capsys.readouterr().out


def test_budget_for_picks_the_nearest_size() -> None:
    assert fleet.budget_for(200, None) == fleet.DEFAULT_TIME[200]
    assert fleet.budget_for(900, None) == fleet.DEFAULT_TIME[1000]
    assert fleet.budget_for(900, 3.0) == 3.0


def test_summary_says_where_each_solver_stops_answering(tmp_path: Path) -> None:
    import argparse

    R = fleet.Runner(argparse.Namespace(results=str(tmp_path)), "t")
    for sv, n, st in [("dttgf", 200, "ok"), ("dttgf", 5000, "ok"), ("pyvrp", 200, "ok"),
                      ("pyvrp", 5000, "ok"), ("pyvrp", 5000, "late"),
                      ("pyvrp", 20000, "skipped")]:
        R.emit({"solver": sv, "n": n, "status": st})
    assert R.summary().splitlines() == [
        "- dttgf: answered in time at n = 200, 5000",
        "- PyVRP: answered in time at n = 200; not always at n = 5000 (late); "
        "20000 (skipped)"]
    assert len((tmp_path / "fleet_t.jsonl").read_text().splitlines()) == 6


def test_a_missing_anchor_interpreter_is_an_error_row(tmp_path: Path) -> None:
    import argparse

    args = argparse.Namespace(results=str(tmp_path), ortools_python=str(tmp_path / "nope"),
                              clock="whole", kill_factor=1.0, late_factor=1.5,
                              lkh_no_total_limit=False)
    R = fleet.Runner(args, "t")
    c = uniform(10, 0)
    rec = R.run("ortools", {"coords": str(R.coords_file(c, "c")), "mode": "min_max",
                            "depot": 0, "vehicles": 2, "time_s": 0.1}, c, {"start": 0},
                {"n": 10})
    assert rec["status"] == "error" and "nope" in rec["note"]


def test_ratio_is_shown_for_valid_answers_only() -> None:
    ok = {"status": "ok", "total": 101.0}
    late = {"status": "late", "total": 100.0}
    assert fleet.ratio(ok, late) == "+1.00% (late)"
    assert fleet.ratio(ok, {"status": "infeasible", "total": 90.0}) == "-"
    assert fleet.ratio(ok, None) == "-"
