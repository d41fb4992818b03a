"""Quick check (not a test, not a benchmark table): the routing stage at 100,000 sites.

A giant tour from 2-opt + Or-opt over 8 nearest neighbours (cheap, decent), a home in the
middle of a 10 km square and a range that forces about 500 closed sorties; prints the
split's time, the whole routing stage's time under a deadline, and the plan. Run it under
``/usr/bin/time -v`` for the peak RSS::

    /usr/bin/time -v python -m benchmarks.routing_scale --n 100000 --max-distance 16000
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dttgf_core.callbacks import SearchContext
from dttgf_core.decoders.tours import two_opt
from dttgf_core.graph import knn_lists
from dttgf_core.routing import Fleet, RoutingParams, Vehicle, plan_routes
from dttgf_core.routing.fleet import type_arrays
from dttgf_core.routing.split import split_min_total


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--side", type=float, default=10_000.0)
    ap.add_argument("--max-distance", type=float, default=16_000.0)
    ap.add_argument("--count", type=int, default=50)
    ap.add_argument("--time-limit", type=float, default=20.0)
    ap.add_argument("--objective", default="min_total")
    a = ap.parse_args()
    rng = np.random.default_rng(0)
    coords = rng.random((a.n, 2)) * a.side
    coords[0] = a.side / 2
    fleet = Fleet((Vehicle(count=a.count, max_distance=a.max_distance),),
                  objective=a.objective).resolved(a.n, 0)
    # Warm the kernels on a small instance first (numba's cache load is not the stage's).
    small = coords[:2000]
    plan_routes(small, np.arange(2000, dtype=np.int32), fleet.resolved(2000, 0), 0,
                SearchContext(work_s=0.01), RoutingParams())
    t = time.perf_counter()
    tour = two_opt(coords, np.argsort(coords[:, 0] // (a.side / 300) * a.side
                                      + coords[:, 1] * np.where((coords[:, 0]
                                                                 // (a.side / 300)) % 2, -1, 1)
                                      ).astype(np.int32),
                   knn_lists(coords, 8), or_opt=True)
    print(f"giant tour: {time.perf_counter() - t:.1f} s")
    seq = tour[tour != 0]
    t = time.perf_counter()
    seg = split_min_total(coords[seq], type_arrays(coords, fleet, a.n - 1))
    print(f"split alone: {time.perf_counter() - t:.2f} s, {seg.n_routes} routes, "
          f"total {seg.cost.sum():.0f}")
    ctx = SearchContext(deadline=time.monotonic() + a.time_limit)
    t = time.perf_counter()
    plan = plan_routes(coords, tour, fleet, 0, ctx, RoutingParams())
    print(f"routing stage ({a.time_limit:.0f} s budget): {time.perf_counter() - t:.1f} s, "
          f"{plan.n_routes} routes, total {plan.total_length:.0f}, "
          f"longest vehicle {plan.max_vehicle_length:.0f}")


if __name__ == "__main__":
    main()
