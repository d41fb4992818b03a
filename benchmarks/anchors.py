"""`ls` (or any decoder) against LKH-3 (elkai) and fast-tsp at equal wall-clock budgets.

    python benchmarks/anchors.py --set tsp500 --budget 1 --count 16
    python benchmarks/anchors.py --set tsp10000 --budget 30 --count 16 --no-fast-tsp

Per instance, in one process and one after the other (so all three see the same
machine load): dttgf ``solve`` with ``time_limit=budget`` (the whole call:
Delaunay, heatmap, decoding), LKH-3 with ``TIME_LIMIT=budget`` (coordinates x1e6,
EUC_2D; Delaunay candidates with INITIAL_PERIOD=100 for n > 5000, as the reference
runs), and fast-tsp with ``duration_seconds=budget`` on a distance matrix scaled to
its 16-bit range. elkai and fast-tsp are benchmark-only (`pip install -e .[bench]`).
Gaps are against lkh3_reference.tsv.
Fu et al.'s sets and lkh3_reference.tsv are read from ``--data DIR`` or
``$DTTGF_DATA_DIR`` (the commands above assume the variable is set).
"""

from __future__ import annotations

import argparse
import datetime
import json
import time
from pathlib import Path

import numpy as np

from dttgf_core.bench import DATA_HELP, load_reference, load_set, resolve_data_dir
from dttgf_core.errors import InvalidInputError
from dttgf_core.instance import tour_length
from dttgf_core.pipeline import solve


def run_elkai(coords: np.ndarray, budget: float, seed: int) -> np.ndarray:
    from elkai import _elkai

    n = coords.shape[0]
    params = (f"RUNS = 1\nSEED = {seed + 1}\nTIME_LIMIT = {budget}\nPROBLEM_FILE = :stdin:\n"
              "TRACE_LEVEL = 0\n")
    if n > 5000:
        params += "CANDIDATE_SET_TYPE = DELAUNAY\nINITIAL_PERIOD = 100\nMAX_CANDIDATES = 5\n"
    pts = np.round(coords * 1e6).astype(np.int64)
    problem = (f"TYPE : TSP\nDIMENSION : {n}\nEDGE_WEIGHT_TYPE : EUC_2D\nNODE_COORD_SECTION\n"
               + "".join(f"{i + 1} {x} {y}\n" for i, (x, y) in enumerate(pts)))
    sol = _elkai.solve_problem(params, problem)
    return np.asarray(sol, dtype=np.int64) - 1


def run_fast_tsp(coords: np.ndarray, budget: float) -> np.ndarray:
    import fast_tsp

    n = coords.shape[0]
    span = float(np.hypot(*(coords.max(0) - coords.min(0))))
    scale = 65000.0 / span
    d = np.empty((n, n), dtype=np.uint16)
    for i in range(0, n, 512):
        blk = coords[i:i + 512, None, :] - coords[None, :, :]
        d[i:i + 512] = np.round(np.sqrt((blk * blk).sum(-1)) * scale)
    return np.asarray(fast_tsp.find_tour(d, duration_seconds=budget), dtype=np.int64)


def _commit() -> str:
    import subprocess

    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty"], capture_output=True,
                             text=True, check=True, cwd=Path(__file__).resolve().parent)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return out.stdout.strip()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--set", required=True)
    ap.add_argument("--data", metavar="DIR", help=DATA_HELP)
    ap.add_argument("--budget", type=float, required=True)
    ap.add_argument("--count", type=int, default=16)
    ap.add_argument("--decoder", default="ls")
    ap.add_argument("--solver", default="softdist")
    ap.add_argument("--decoder-params", action="append", default=None,
                    help="JSON; repeat it for several rows of ours, run one after the other "
                         "on each instance")
    ap.add_argument("--no-elkai", action="store_true")
    ap.add_argument("--no-fast-tsp", action="store_true")
    ap.add_argument("--no-ours", action="store_true", help="only the anchors")
    args = ap.parse_args()
    try:
        data = resolve_data_dir(args.data)
    except InvalidInputError as exc:
        ap.error(str(exc))
    insts = load_set(data, args.set, args.count)
    ref = load_reference(data, args.set)
    configs = [json.loads(d) for d in args.decoder_params] if args.decoder_params else [None]
    rows: dict[str, list[tuple[float, float]]] = {}

    def record(name: str, i: int, tour: np.ndarray, secs: float, coords: np.ndarray) -> None:
        assert sorted(tour.tolist()) == list(range(coords.shape[0])), name
        gap = tour_length(coords, tour) / ref[i] - 1.0
        rows.setdefault(name, []).append((gap, secs))
        print(f"  [{i}] {name:<28} gap={100 * gap:7.3f}%  {secs:6.2f}s", flush=True)

    # Load compiled kernels outside the timed calls, those of every configuration.
    for dparams in configs:
        solve(insts[0][:200], solver=args.solver, decoder=args.decoder, time_limit=0.5,
              decoder_params=dparams)
    for i, c in enumerate(insts):
        for dparams in configs if not args.no_ours else []:
            ours = f"dttgf {args.solver}+{args.decoder}" + (
                f" {json.dumps(dparams)}" if dparams else "")
            t = time.perf_counter()
            res = solve(c, solver=args.solver, decoder=args.decoder, time_limit=args.budget,
                        seed=i, decoder_params=dparams)
            record(ours, i, res.tour, time.perf_counter() - t, c)
        if not args.no_elkai:
            t = time.perf_counter()
            tour = run_elkai(c, args.budget, i)
            record("LKH-3 (elkai)", i, tour, time.perf_counter() - t, c)
        if not args.no_fast_tsp:
            t = time.perf_counter()
            tour = run_fast_tsp(c, args.budget)
            record("fast-tsp", i, tour, time.perf_counter() - t, c)
    print(f"\n{datetime.date.today()} set={args.set} count={len(insts)} budget={args.budget}s "
          f"decoder_params={args.decoder_params} commit={_commit()}")
    print("| method | mean gap vs LKH-3 ref | mean s/inst |")
    print("|---|---|---|")
    for name, vals in rows.items():
        g = np.mean([v[0] for v in vals])
        s = np.mean([v[1] for v in vals])
        print(f"| {name} | {100 * g:.3f}% | {s:.2f} |")


if __name__ == "__main__":
    main()
