"""The OR-Tools anchor of the fleet benchmarks, standalone (numpy + ortools only).

OR-Tools 9.15 needs protobuf < 6.34 and the service extra's grpcio 1.85.1 needs
protobuf >= 7.35, so pip cannot put both in one environment. Give OR-Tools its own
(outside the repository, so that git ignores it):

    python3 -m venv ~/.venvs/ortools && ~/.venvs/ortools/bin/pip install numpy 'ortools>=9.15'

(the ``bench-ortools`` extra lists the same two) and pass ``--ortools-python
~/.venvs/ortools/bin/python`` to ``python -m benchmarks.fleet``, which runs this file in a
subprocess of that interpreter:

    PY benchmarks/fleet_ortools.py REQUEST.json   # prints one JSON line

The request names an ``.npy`` of coordinates and the problem: ``mode`` ``min_total``
(``vehicles`` vehicles from ``depot``, each route within ``max_distance``) or
``min_max`` (``vehicles`` vehicles, no range, a global span cost on the distance
dimension). Arc costs come from a callback over the coordinates (no matrix), in integers:
distance x ``scale`` rounded up, so an integer-feasible route is feasible in float.
Search: PATH_CHEAPEST_ARC, then GUIDED_LOCAL_SEARCH until ``time_s`` (the model building
time taken off when ``clock`` is ``whole``). Output: waypoints per vehicle, or
``"routes": null`` when OR-Tools returns no solution.
"""

from __future__ import annotations

import importlib
import json
import math
import resource
import sys
import time
from typing import Any

import numpy as np

# Global span cost coefficient for min_max (objective = coef * longest + total).
SPAN_COEF = 100


def solve(coords: np.ndarray, req: dict[str, Any]) -> dict[str, Any]:
    # Imported by name: ortools has no type stubs, and may live only in another venv.
    pywrapcp = importlib.import_module("ortools.constraint_solver.pywrapcp")
    enums = importlib.import_module("ortools.constraint_solver.routing_enums_pb2")

    t0 = time.perf_counter()
    n = coords.shape[0]
    depot = int(req["depot"])
    vehicles = int(req["vehicles"])
    scale = float(req["scale"])
    xs = (coords[:, 0] * scale).tolist()
    ys = (coords[:, 1] * scale).tolist()
    manager = pywrapcp.RoutingIndexManager(n, vehicles, depot)
    routing = pywrapcp.RoutingModel(manager)
    to_node = manager.IndexToNode
    hyp, ceil = math.hypot, math.ceil

    def dist(i: int, j: int) -> int:
        a, b = to_node(i), to_node(j)
        return ceil(hyp(xs[a] - xs[b], ys[a] - ys[b]))

    cb = routing.RegisterTransitCallback(dist)
    routing.SetArcCostEvaluatorOfAllVehicles(cb)
    if req["mode"] == "min_total":
        cap = math.floor(float(req["max_distance"]) * scale)
        routing.AddDimension(cb, 0, cap, True, "distance")
    elif req["mode"] == "min_max":
        big = math.ceil(2.0 * math.sqrt(2.0) * scale * n) + 1
        routing.AddDimension(cb, 0, big, True, "distance")
        routing.GetDimensionOrDie("distance").SetGlobalSpanCostCoefficient(SPAN_COEF)
    else:
        raise ValueError(f"unknown mode {req['mode']!r}")
    setup = time.perf_counter() - t0
    budget = float(req["time_s"])
    if req.get("clock", "whole") == "whole":
        budget = max(budget - setup, 0.01)
    params = pywrapcp.DefaultRoutingSearchParameters()
    params.first_solution_strategy = enums.FirstSolutionStrategy.PATH_CHEAPEST_ARC
    params.local_search_metaheuristic = (
        enums.LocalSearchMetaheuristic.GUIDED_LOCAL_SEARCH)
    params.time_limit.seconds = int(budget)
    params.time_limit.nanos = int((budget - int(budget)) * 1e9)
    sol = routing.SolveWithParameters(params)
    routes: list[list[int]] | None = None
    if sol is not None:
        routes = []
        for v in range(vehicles):
            idx = sol.Value(routing.NextVar(routing.Start(v)))
            r: list[int] = []
            while not routing.IsEnd(idx):
                r.append(int(to_node(idx)))
                idx = sol.Value(routing.NextVar(idx))
            routes.append(r)
    return {"routes": routes, "setup_s": setup, "wall_s": time.perf_counter() - t0,
            "status": int(routing.status()),
            "objective": None if sol is None else int(sol.ObjectiveValue())}


def main() -> None:
    with open(sys.argv[1]) as fh:
        req = json.load(fh)
    coords = np.load(req["coords"])
    out = solve(coords, req)
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps(out))


if __name__ == "__main__":
    main()
