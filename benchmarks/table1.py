"""The paper's Table I/II rows for our learned sub-solvers, beside softdist.

    python benchmarks/table1.py --sets tsp500,tsp1000 --count 16 --solvers pomo,gcn,softdist
    python benchmarks/table1.py --sets tsp10000 --count 4 --solvers pomo,gcn,softdist

A solver written `pomo@50` runs with |Vsub| = 50 instead of its default.

Per instance and sub-solver the heatmap is built once (Delaunay, sampling,
sub-solving, merging: its time is in every row's seconds) into a
``MemoryCache`` that the other solves replay, then decoded four ways:
S+2-OPT, WU+S+2-OPT, MCTS and WU+MCTS. WU+MCTS runs MCTS on the heatmap
the warm-up left (its seconds include the warm-up's). MCTS budgets are T·n
seconds with T from ``--T`` per set, far below the paper's T = 0.1 where CPU
time does not allow it; the row says which T ran. Gaps are mean per-instance
gaps against lkh3_reference.tsv.
Fu et al.'s sets and lkh3_reference.tsv are read from ``--data DIR`` or
``$DTTGF_DATA_DIR`` (the commands above assume the variable is set).
"""

from __future__ import annotations

import argparse
import datetime
import platform
import time
from collections import defaultdict

import numpy as np

from dttgf_core.bench import DATA_HELP, load_reference, load_set, resolve_data_dir
from dttgf_core.cache import MemoryCache
from dttgf_core.errors import InvalidInputError
from dttgf_core.graph import EdgeSet, Heatmap
from dttgf_core.pipeline import solve

# Paper gaps (%): DTTGF+POMO (Table I) and DTTGF+GCN (Table II), by set.
PAPER = {
    ("pomo", "S+2-OPT"): (3.74, 4.14, 8.69), ("pomo", "WU+S+2-OPT"): (2.50, 3.23, 5.71),
    ("pomo", "MCTS"): (9.40, 16.01, 49.70), ("pomo", "WU+MCTS"): (1.66, 2.50, 2.49),
    ("gcn", "S+2-OPT"): (6.44, 6.45, 14.93), ("gcn", "WU+S+2-OPT"): (5.01, 5.57, 11.05),
    ("gcn", "MCTS"): (1.50, 2.13, 3.64), ("gcn", "WU+MCTS"): (2.10, 2.64, 3.84),
}
SET_COL = {"tsp500": 0, "tsp1000": 1, "tsp10000": 2}
ROWS = ("S+2-OPT", "WU+S+2-OPT", "MCTS", "WU+MCTS")


class PinnedHeatmap:
    """A read-only stage cache that answers every heatmap lookup with one heatmap.

    WU+MCTS decodes the heatmap a WU+S+2-OPT solve's warm-up left, without
    warming up again (so MCTS alone is timed, and the warm-up's own tour is
    not a fallback): handing that heatmap to ``solve`` as if cached does it.
    """

    def __init__(self, graphs: MemoryCache, heatmap: Heatmap) -> None:
        self.graphs = graphs
        self.heatmap = heatmap

    def get_graph(self, key: str, unit: np.ndarray) -> EdgeSet | None:
        return self.graphs.get_graph(key, unit)

    def put_graph(self, key: str, graph: EdgeSet) -> None:
        pass

    def get_heatmap(self, key: str, unit: np.ndarray) -> Heatmap | None:
        return self.heatmap

    def put_heatmap(self, key: str, heatmap: Heatmap) -> None:
        pass


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sets", default="tsp500,tsp1000")
    ap.add_argument("--data", metavar="DIR", help=DATA_HELP)
    ap.add_argument("--count", type=int, default=16)
    ap.add_argument("--solvers", default="pomo,gcn,softdist")
    ap.add_argument("--T", default="tsp500=0.01,tsp1000=0.01,tsp10000=0.002",
                    help="MCTS seconds per node, per set")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--mcts-threads", type=int, default=2)
    args = ap.parse_args()
    t_of = {k: float(v) for k, v in (kv.split("=") for kv in args.T.split(","))}
    try:
        data = resolve_data_dir(args.data)
    except InvalidInputError as exc:
        ap.error(str(exc))
    print(f"# {datetime.date.today()} {platform.node()} count={args.count} T={t_of} "
          f"reference=lkh3_reference.tsv")
    print("| set | sub-solver | decoding | gap vs LKH-3 | paper | s/inst | heatmap s/inst |")
    print("|---|---|---|---|---|---|---|")
    for set_name in args.sets.split(","):
        ref = load_reference(data, set_name)
        insts = load_set(data, set_name, args.count)
        # patience None: MCTS spends its whole T·n budget (else it stops after 20
        # restarts without a new best, usually far sooner).
        mcts = {"T": t_of[set_name], "threads": args.mcts_threads, "patience": None}
        for spec in args.solvers.split(","):
            # "pomo" or "pomo@50": the sub-solver with another |Vsub|.
            solver, _, size = spec.partition("@")
            sp = {"subgraph_size": int(size)} if size else None
            gaps: dict[str, list[float]] = defaultdict(list)
            secs: dict[str, list[float]] = defaultdict(list)
            heat_s = []
            for i, coords in enumerate(insts):
                t = time.perf_counter()
                cache = MemoryCache()
                base = solve(coords, solver=solver, decoder="greedy", warmup=False,
                             solver_params=sp, cache=cache,
                             decoder_params={"two_opt": False}, seed=args.seed)
                hs = sum(base.timings[s] for s in ("delaunay", "sampling", "subsolve", "merge")
                         if s in base.timings)
                heat_s.append(hs)
                runs = {}
                t = time.perf_counter()
                runs["S+2-OPT"] = solve(coords, solver=solver, decoder="sample2opt",
                                        warmup=False, solver_params=sp, cache=cache,
                                        seed=args.seed)
                secs["S+2-OPT"].append(hs + time.perf_counter() - t)
                t = time.perf_counter()
                runs["WU+S+2-OPT"] = wu = solve(coords, solver=solver, decoder="sample2opt",
                                                warmup=True, solver_params=sp, cache=cache,
                                                seed=args.seed)
                wu_s = time.perf_counter() - t
                secs["WU+S+2-OPT"].append(hs + wu_s)
                wu_only = wu.timings.get("warmup", 0.0)
                t = time.perf_counter()
                runs["MCTS"] = solve(coords, solver=solver, decoder="mcts", warmup=False,
                                     solver_params=sp, cache=cache, decoder_params=mcts,
                                     seed=args.seed)
                secs["MCTS"].append(hs + time.perf_counter() - t)
                assert wu.heatmap is not None
                t = time.perf_counter()
                runs["WU+MCTS"] = solve(coords, solver=solver, decoder="mcts", warmup=False,
                                        solver_params=sp,
                                        cache=PinnedHeatmap(cache, wu.heatmap),
                                        decoder_params=mcts, seed=args.seed)
                secs["WU+MCTS"].append(hs + wu_only + time.perf_counter() - t)
                for name, res in runs.items():
                    gaps[name].append(res.length / ref[i] - 1.0)
            for name in ROWS:
                paper = PAPER.get((solver, name))
                p = f"{paper[SET_COL[set_name]]:.2f}%" if paper else "-"
                label = name if "MCTS" not in name else f"{name} (T={t_of[set_name]})"
                print(f"| {set_name} | {spec} | {label} | {100 * np.mean(gaps[name]):.2f}% | "
                      f"{p} | {np.mean(secs[name]):.1f} | {np.mean(heat_s):.2f} |", flush=True)


if __name__ == "__main__":
    main()
