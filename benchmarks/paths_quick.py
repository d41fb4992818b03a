"""A quick indication: `optimise_route` on a uniform fixed-end path against LKH-3 (elkai).

    python benchmarks/paths_quick.py --n 1000 --budget 2
    python benchmarks/paths_quick.py --n 10000 --budget 30

One instance: n uniform points, the path from point 0 to point 1 through all others.
Ours starts from a random order (its descent is inside the budget) with
``deadline = budget``. LKH-3 solves the same path problem: for n <= 2000 as an explicit
(n + 1) x (n + 1) matrix (lengths x 1e6, rounded) with a dummy node at 0 from both ends
and 1e9 from every other node; above that (the matrix would be ~1 GB of text) as
EUC_2D x 1e6 with the edge (end, start) in FIXED_EDGES_SECTION. ``TIME_LIMIT = budget``,
which LKH counts after its preprocessing (the candidate ascent), so LKH gets more wall
time than ours. For the proper benchmark see the routing benchmarks; elkai is
benchmark-only (`pip install -e .[bench]`).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from dttgf_core.callbacks import SearchContext
from dttgf_core.routing.paths import optimise_route


def path_len(coords: np.ndarray, order: np.ndarray) -> float:
    return float(np.hypot(*np.diff(coords[order], axis=0).T).sum())


def run_lkh(coords: np.ndarray, s: int, e: int, budget: float, seed: int,
            form: str) -> np.ndarray:
    from elkai import _elkai

    n = coords.shape[0]
    params = (f"RUNS = 1\nSEED = {seed + 1}\nTIME_LIMIT = {budget}\nPROBLEM_FILE = :stdin:\n"
              "TRACE_LEVEL = 0\n")
    if n > 5000:
        params += "CANDIDATE_SET_TYPE = DELAUNAY\nINITIAL_PERIOD = 100\nMAX_CANDIDATES = 5\n"
    if form == "dummy":
        rows = []
        for i in range(n):
            d = np.round(np.hypot(*(coords - coords[i]).T) * 1e6).astype(np.int64)
            extra = 0 if i in (s, e) else 10**9
            rows.append(" ".join(map(str, d.tolist())) + f" {extra}\n")
        last = np.full(n + 1, 10**9, dtype=np.int64)
        last[[s, e, n]] = 0
        rows.append(" ".join(map(str, last.tolist())) + "\n")
        problem = (f"TYPE : TSP\nDIMENSION : {n + 1}\nEDGE_WEIGHT_TYPE : EXPLICIT\n"
                   "EDGE_WEIGHT_FORMAT : FULL_MATRIX\nEDGE_WEIGHT_SECTION\n" + "".join(rows))
    else:
        pts = np.round(coords * 1e6).astype(np.int64)
        problem = (f"TYPE : TSP\nDIMENSION : {n}\nEDGE_WEIGHT_TYPE : EUC_2D\n"
                   "NODE_COORD_SECTION\n"
                   + "".join(f"{i + 1} {x} {y}\n" for i, (x, y) in enumerate(pts))
                   + f"FIXED_EDGES_SECTION\n{s + 1} {e + 1}\n-1\n")
    tour = np.asarray(_elkai.solve_problem(params, problem), dtype=np.int64) - 1
    cut = n if form == "dummy" else s
    at = int(np.flatnonzero(tour == cut)[0])
    tour = np.roll(tour, -at)
    if form == "dummy":
        tour = tour[1:]
    else:
        # s first; the fixed edge (e, s) closes the cycle, so e must end the path.
        if tour[1] == e:
            tour = np.concatenate([tour[:1], tour[1:][::-1]])
    if tour[0] != s:
        tour = tour[::-1]
    assert tour[0] == s and tour[-1] == e, "LKH broke the fixed edge"
    return tour


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, required=True)
    ap.add_argument("--budget", type=float, required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--lkh-form", choices=("auto", "dummy", "fixed"), default="auto")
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
    form = args.lkh_form if args.lkh_form != "auto" else ("dummy" if n <= 2000 else "fixed")
    t = time.perf_counter()
    lkh = run_lkh(coords, s, e, args.budget, args.seed, form)
    t_lkh = time.perf_counter() - t
    lo, ll = path_len(coords, ours), path_len(coords, lkh)
    print(f"n={n} budget={args.budget}s seed={args.seed} lkh_form={form}")
    print(f"  optimise_route  length={lo:.6f}  wall={t_ours:.2f}s")
    print(f"  LKH-3 (elkai)   length={ll:.6f}  wall={t_lkh:.2f}s")
    print(f"  gap vs LKH-3: {100 * (lo / ll - 1):+.3f}%")


if __name__ == "__main__":
    main()
