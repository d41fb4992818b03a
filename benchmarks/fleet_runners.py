"""One solver run of the fleet benchmarks, in its own process (so peak RSS is its own).

    python -m benchmarks.fleet_runners REQUEST.json   # prints one JSON line

``solver`` is ``dttgf``, ``pyvrp``, ``lkh-mtsp`` (LKH-3 min-max mTSP through elkai) or
``lkh-path`` (LKH-3 on an open path with fixed ends). The OR-Tools anchor has its own
standalone file, :mod:`benchmarks.fleet_ortools`. Every runner returns waypoints per
route (``"routes"``; null when the solver gave no answer); the parent checks them with
:func:`benchmarks.fleet_instances.check_routes`. ``wall_s`` is the solver's own call
from model building to answer (dttgf: the ``solve`` call, after loading kernels on a
small instance outside the clock); ``setup_s`` the part of it spent building the model.
With ``clock`` ``whole`` an anchor's search limit is ``time_s`` less its setup, so its
whole call takes about ``time_s``, as dttgf's ``time_limit`` covers the whole call.

One run per process is also a must for elkai 2.0.1: it keeps LKH-3's global state between
calls, and a TSP after an mTSP in the same process crashes (segfault).
"""

from __future__ import annotations

import itertools
import json
import math
import resource
import sys
import time
from typing import Any

import numpy as np

from benchmarks.fleet_instances import ceil_distance_matrix, max_depot_distance


def _budget(req: dict[str, Any], setup: float) -> float:
    t = float(req["time_s"])
    return max(t - setup, 0.01) if req.get("clock", "whole") == "whole" else t


# --- dttgf -----------------------------------------------------------------------------

def dttgf_fleet(req: dict[str, Any], coords: np.ndarray) -> tuple[Any, int]:
    """The Fleet of a request and its home row."""
    from dttgf_core.routing import Fleet, Vehicle

    mode = req["mode"]
    if mode == "min_total":
        cap = req.get("max_sites")
        v = Vehicle(count=int(req.get("vehicles_ours", 1)), max_distance=float(req["max_distance"]),
                    max_sites=None if cap is None else int(cap))
        return Fleet(vehicles=(v,), objective="min_total"), int(req["depot"])
    if mode == "min_max":
        return (Fleet(vehicles=(Vehicle(count=int(req["vehicles"])),), objective="min_max"),
                int(req["depot"]))
    if mode == "path":
        s, e = int(req["start"]), int(req["end"])
        return Fleet(vehicles=(Vehicle(start=s, end=e),)), s
    raise ValueError(f"unknown mode {mode!r}")


def run_dttgf(req: dict[str, Any], coords: np.ndarray) -> dict[str, Any]:
    from dttgf_core.pipeline import solve

    fleet, home = dttgf_fleet(req, coords)
    # Load the kernels (tour and routing) on a small instance of the same kind first.
    m = min(300, coords.shape[0])
    small = coords[:m]
    wreq = dict(req, depot=0, start=0, end=1, vehicles=min(int(req.get("vehicles", 1)), 3))
    if req["mode"] == "min_total":
        wreq["max_distance"] = 2.5 * max_depot_distance(small, 0)
    wfleet, whome = dttgf_fleet(wreq, small)
    t = time.perf_counter()
    solve(small, time_limit=1.0, fleet=wfleet, home=whome, seed=0)
    load = time.perf_counter() - t
    t = time.perf_counter()
    res = solve(coords, time_limit=float(req["time_s"]), fleet=fleet, home=home,
                seed=int(req.get("seed", 0)), **req.get("solve_kwargs", {}))
    wall = time.perf_counter() - t
    plan = res.plan
    return {"routes": [r.waypoints.tolist() for r in plan.routes], "wall_s": wall,
            "setup_s": 0.0, "load_s": load, "timings": res.timings,
            "reported_total": plan.total_length, "tour_length": res.length,
            "vehicles_of_routes": [int(r.vehicle) for r in plan.routes],
            "time_limit_hit": bool(res.stats.time_limit_hit)}


# --- PyVRP -----------------------------------------------------------------------------

def pyvrp_data(coords: np.ndarray, depot: int, vehicles: int, max_distance: float,
               scale: float) -> tuple[Any, np.ndarray]:
    """ProblemData with location 0 the depot and clients the other sites in row order;
    returns it and the site row of each client index."""
    from pyvrp import Client, Depot, Location, ProblemData, VehicleType

    n = coords.shape[0]
    sites = np.insert(np.delete(np.arange(n), depot), 0, depot)
    pts = coords[sites]
    dist = ceil_distance_matrix(pts, scale)
    locs = [Location(x=round(x * scale), y=round(y * scale)) for x, y in pts.tolist()]
    vt = VehicleType(num_available=vehicles, max_distance=math.floor(max_distance * scale))
    # pyvrp's stubs type the matrices as ndarray[int] (a shape of int): any int64 array.
    distances: list[Any] = [dist]
    durations: list[Any] = [np.zeros_like(dist)]
    data = ProblemData(locations=locs, clients=[Client(location=i) for i in range(1, n)],
                       depots=[Depot(location=0)], vehicle_types=[vt],
                       distance_matrices=distances, duration_matrices=durations)
    return data, sites[1:]


def pyvrp_routes(solution: Any, client_site: np.ndarray) -> list[list[int]]:
    from pyvrp import ActivityType

    return [[int(client_site[a.idx]) for a in r if a.type == ActivityType.CLIENT]
            for r in solution.routes()]


def run_pyvrp(req: dict[str, Any], coords: np.ndarray) -> dict[str, Any]:
    from pyvrp import solve
    from pyvrp.stop import MaxRuntime

    t0 = time.perf_counter()
    data, client_site = pyvrp_data(coords, int(req["depot"]), int(req["vehicles"]),
                                   float(req["max_distance"]), float(req["scale"]))
    setup = time.perf_counter() - t0
    res = solve(data, stop=MaxRuntime(_budget(req, setup)), seed=int(req.get("seed", 0)),
                collect_stats=False, display=False)
    return {"routes": pyvrp_routes(res.best, client_site), "setup_s": setup,
            "wall_s": time.perf_counter() - t0, "feasible": bool(res.is_feasible()),
            "iterations": int(res.num_iterations)}


# --- LKH-3 through elkai -----------------------------------------------------------------

NO_TOUR = "no tour: TOTAL_TIME_LIMIT ended before LKH-3's first tour"


def _euc2d_problem(pts: np.ndarray, extra: str = "") -> str:
    head = (f"TYPE : TSP\nDIMENSION : {pts.shape[0]}\nEDGE_WEIGHT_TYPE : EUC_2D\n"
            "NODE_COORD_SECTION\n")
    return head + "".join(f"{i + 1} {x} {y}\n" for i, (x, y) in enumerate(pts.tolist())) \
        + extra + "EOF\n"


def _lkh_params(n: int, seed: int, time_limit: float, extra: str = "", *,
                total: bool = True, coords: bool = True) -> str:
    # TIME_LIMIT alone leaves out LKH-3's preprocessing (1.0 s -> 3.4 s wall for an mTSP
    # at n = 1000); with TOTAL_TIME_LIMIT too the same run took 1.5 s. A total limit that
    # ends before the first tour makes elkai return an empty tour (no answer).
    p = (f"RUNS = 1\nSEED = {seed + 1}\nTIME_LIMIT = {time_limit:.3f}\n"
         "PROBLEM_FILE = :stdin:\nTRACE_LEVEL = 0\n")
    if total:
        p += f"TOTAL_TIME_LIMIT = {time_limit:.3f}\n"
    if n > 5000:
        # As benchmarks/anchors.py (the reference runs); Delaunay candidates need coordinates.
        p += "INITIAL_PERIOD = 100\nMAX_CANDIDATES = 5\n"
        if coords:
            p += "CANDIDATE_SET_TYPE = DELAUNAY\n"
    return p + extra


def mtsp_routes(tour: list[int], n: int, sites: np.ndarray) -> list[list[int]]:
    """Split LKH-3's mTSP tour (1-based; node 1 the depot, nodes > n its copies) into the
    waypoints of each salesman, as rows of the caller's sites (``sites[node - 1]``)."""
    t = np.asarray(tour, dtype=np.int64) - 1
    t = np.where(t >= n, 0, t)
    at = np.flatnonzero(t == 0)
    t = np.roll(t, -int(at[0]))
    cuts = [*np.flatnonzero(t == 0).tolist(), t.size]
    return [sites[t[a + 1:b]].tolist() for a, b in itertools.pairwise(cuts)]


def run_lkh_mtsp(req: dict[str, Any], coords: np.ndarray) -> dict[str, Any]:
    from elkai import _elkai

    t0 = time.perf_counter()
    n = coords.shape[0]
    depot, k = int(req["depot"]), int(req["vehicles"])
    # The depot is node 1: a DEPOT_SECTION crashes elkai's LKH-3 (segfault, 2.0.1).
    sites = np.insert(np.delete(np.arange(n), depot), 0, depot)
    pts = np.round(coords[sites] * float(req["scale"])).astype(np.int64)
    problem = _euc2d_problem(pts)
    setup = time.perf_counter() - t0
    params = _lkh_params(n, int(req.get("seed", 0)), _budget(req, setup),
                         f"SALESMEN = {k}\nMTSP_OBJECTIVE = MINMAX\n",
                         total=bool(req.get("lkh_total_limit", True)))
    tour = _elkai.solve_problem(params, problem)
    wall = time.perf_counter() - t0
    if not tour:
        return {"routes": None, "setup_s": setup, "wall_s": wall, "note": NO_TOUR}
    return {"routes": mtsp_routes(tour, n, sites), "setup_s": setup, "wall_s": wall}


def path_from_cycle(cycle: np.ndarray, s: int, e: int) -> tuple[list[int], bool]:
    """Waypoints of the path s -> ... -> e read off a cycle that holds the edge (s, e):
    the cycle walked from s away from e. Returns them and whether (s, e) was an edge
    (if not, the waypoints are the cycle from s in its own direction, s and e left out)."""
    c = np.asarray(cycle, dtype=np.int64)
    c = np.roll(c, -int(np.flatnonzero(c == s)[0]))
    if c[1] == e:
        c = np.concatenate([c[:1], c[1:][::-1]])
    adjacent = bool(c[-1] == e)
    return [int(x) for x in c[1:] if x != e], adjacent


def dummy_path_problem(coords: np.ndarray, s: int, e: int, scale: float) -> str:
    """LKH-3 problem text: the n sites plus a dummy node n + 1 at distance 0 from s and e
    and ``4 x`` the largest distance from every other site, as an explicit full integer
    matrix (distances x ``scale``, rounded). elkai 2.0.1 reads no other explicit format,
    and its reader crashes on a FIXED_EDGES_SECTION or DEPOT_SECTION (segfault), so the
    dummy node is the only way to fix the ends. Text of (n + 1)^2 numbers: about 8 bytes
    each (0.8 GB at n = 10,000)."""
    n = coords.shape[0]
    pts = coords * scale
    span = float(np.hypot(*(pts.max(axis=0) - pts.min(axis=0))))
    big = int(4 * math.ceil(span)) + 1
    dummy = np.full(n + 1, big, dtype=np.int64)
    dummy[[s, e, n]] = 0
    parts = [f"TYPE : TSP\nDIMENSION : {n + 1}\nEDGE_WEIGHT_TYPE : EXPLICIT\n"
             "EDGE_WEIGHT_FORMAT : FULL_MATRIX\nEDGE_WEIGHT_SECTION\n"]
    for i in range(n):
        d = pts - pts[i]
        row = np.round(np.sqrt((d * d).sum(axis=1))).astype(np.int64).tolist()
        row.append(int(dummy[i]))
        parts.append(" ".join(map(str, row)) + "\n")
    parts.append(" ".join(map(str, dummy.tolist())) + "\nEOF\n")
    return "".join(parts)


def run_lkh_path(req: dict[str, Any], coords: np.ndarray) -> dict[str, Any]:
    from elkai import _elkai

    t0 = time.perf_counter()
    n = coords.shape[0]
    s, e = int(req["start"]), int(req["end"])
    problem = dummy_path_problem(coords, s, e, float(req["scale"]))
    setup = time.perf_counter() - t0
    params = _lkh_params(n + 1, int(req.get("seed", 0)), _budget(req, setup),
                         total=bool(req.get("lkh_total_limit", True)), coords=False)
    tour = np.asarray(_elkai.solve_problem(params, problem), dtype=np.int64) - 1
    del problem
    if tour.size == 0:
        return {"routes": None, "setup_s": setup, "wall_s": time.perf_counter() - t0,
                "note": NO_TOUR}
    at = int(np.flatnonzero(tour == n)[0])
    ends = {int(tour[at - 1]), int(tour[(at + 1) % tour.size])}
    way, _ = path_from_cycle(np.delete(tour, at), s, e)
    return {"routes": [way], "setup_s": setup, "wall_s": time.perf_counter() - t0,
            "ends_fixed": ends == {s, e}}


RUNNERS = {"dttgf": run_dttgf, "pyvrp": run_pyvrp, "lkh-mtsp": run_lkh_mtsp,
           "lkh-path": run_lkh_path}


def main() -> None:
    with open(sys.argv[1]) as fh:
        req = json.load(fh)
    coords = np.load(req["coords"])
    try:
        out = RUNNERS[req["solver"]](req, coords)
    except Exception as exc:  # reported as the row's status, not a crash of the table
        out = {"routes": None, "error": f"{type(exc).__name__}: {exc}"}
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(out))


if __name__ == "__main__":
    main()
