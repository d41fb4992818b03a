"""A quick indication: `optimise_route` on a uniform fixed-end path against LKH-3 (elkai).

    python benchmarks/paths_quick.py --n 1000 --budget 2
    python benchmarks/paths_quick.py --n 10000 --budget 30

One instance: n uniform points, the path from point 0 to point 1 through all others.
Ours starts from a random order (its descent is inside the budget) with
``deadline = budget``. LKH-3 solves the same path problem as an explicit full
(n + 1) x (n + 1) matrix (elkai reads no other format; lengths x 1e6, rounded;
PRECISION = 1) with a dummy node at 0 from both ends and 1e8 from every other node
(elkai 2.0.1 crashes on FIXED_EDGES_SECTION, so a fixed edge over EUC_2D is not an
option); for n > 5000 with INITIAL_PERIOD = 100 and MAX_CANDIDATES = 5 as the anchors'
reference runs. ``TIME_LIMIT = budget``, which LKH counts after its preprocessing (the
candidate ascent), so LKH gets more wall time than ours. The matrix at n = 10,000 is
~0.8 GB of text. For the proper benchmark see the routing benchmarks; elkai is
benchmark-only (`pip install -e .[bench]`).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dttgf_core.callbacks import SearchContext
from dttgf_core.routing.paths import optimise_route

# The dummy's distance to every node but the two ends (lengths are x 1e6: 70 diagonals).
_HUGE = 10**8


def path_len(coords: np.ndarray, order: np.ndarray) -> float:
    return float(np.hypot(*np.diff(coords[order], axis=0).T).sum())


def run_lkh(coords: np.ndarray, s: int, e: int, budget: float, seed: int) -> np.ndarray:
    from elkai import _elkai

    n = coords.shape[0]
    # PRECISION 1: LKH would multiply explicit weights by 100 and overflow its ints.
    params = (f"RUNS = 1\nSEED = {seed + 1}\nTIME_LIMIT = {budget}\nPROBLEM_FILE = :stdin:\n"
              "TRACE_LEVEL = 0\nPRECISION = 1\n")
    if n > 5000:
        params += "INITIAL_PERIOD = 100\nMAX_CANDIDATES = 5\n"
    # The full (n + 1) x (n + 1) matrix (elkai reads no other format), the dummy last.
    rows = []
    for i in range(n):
        d = np.round(np.hypot(*(coords - coords[i]).T) * 1e6).astype(np.int64)
        extra = 0 if i in (s, e) else _HUGE
        rows.append(" ".join(map(str, d.tolist())) + f" {extra}\n")
    last = np.full(n + 1, _HUGE, dtype=np.int64)
    last[[s, e, n]] = 0
    rows.append(" ".join(map(str, last.tolist())) + "\n")
    problem = (f"TYPE : TSP\nDIMENSION : {n + 1}\nEDGE_WEIGHT_TYPE : EXPLICIT\n"
               "EDGE_WEIGHT_FORMAT : FULL_MATRIX\nEDGE_WEIGHT_SECTION\n" + "".join(rows))
    del rows
    tour = np.asarray(_elkai.solve_problem(params, problem), dtype=np.int64) - 1
    at = int(np.flatnonzero(tour == n)[0])
    tour = np.roll(tour, -at)[1:]
    if tour[0] != s:
        tour = tour[::-1]
    assert tour[0] == s and tour[-1] == e, "LKH's path does not run from s to e"
    return tour


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, required=True)
    ap.add_argument("--budget", type=float, required=True)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    n = args.n
    coords = rng.random((n, 2))
    s, e = 0, 1
    order = np.concatenate([[s], 2 + rng.permutation(n - 2), [e]]).astype(np.int32)
    # Load the path kernels outside the timed call.
    optimise_route(coords, order[:60].copy(), closed=False, fixed_end=True,
                   ctx=SearchContext(work_s=0.01))
    t = time.perf_counter()
    ours = optimise_route(coords, order, closed=False, fixed_end=True,
                          ctx=SearchContext(seed=args.seed,
                                            deadline=time.monotonic() + args.budget))
    t_ours = time.perf_counter() - t
    assert ours[0] == s and ours[-1] == e and np.unique(ours).shape[0] == n
    t = time.perf_counter()
    lkh = run_lkh(coords, s, e, args.budget, args.seed)
    t_lkh = time.perf_counter() - t
    lo, ll = path_len(coords, ours), path_len(coords, lkh)
    print(f"n={n} budget={args.budget}s seed={args.seed}")
    print(f"  optimise_route  length={lo:.6f}  wall={t_ours:.2f}s")
    print(f"  LKH-3 (elkai)   length={ll:.6f}  wall={t_lkh:.2f}s")
    print(f"  gap vs LKH-3: {100 * (lo / ll - 1):+.3f}%")


if __name__ == "__main__":
    main()
