"""The learned sub-solvers on their own: quality on small random TSPs and CPU speed.

    python benchmarks/learned.py --count 1000 --sizes 50,100 --threads 2

1. POMO on ``count`` uniform random TSP-n (seeded) with x1 and x8 augmentation,
   gap against LKH-3 (elkai, the ``bench`` extra; our ``heuristic`` with 2,000
   kicks when elkai is missing, said in the output).
2. GCN: the same instances at n = 50, sub-heatmap decoded greedily (no 2-opt)
   and with 2-opt, beside farthest insertion.
3. Inference seconds per 1,000 sub-graphs (POMO |Vsub| = 100, x8, all starts;
   GCN |Vsub| = 50), on this CPU with ``threads`` torch threads.
"""

from __future__ import annotations

import argparse
import datetime
import platform
import time

import numpy as np
import torch

from dttgf_core.sampling import SubgraphBatch
from dttgf_core.subsolvers import one_stage_solver, two_stage_solver


def reference(coords: np.ndarray) -> tuple[np.ndarray, str]:
    try:
        import elkai
    except ImportError:
        from dttgf_core.subsolvers.learned import reference_tours

        return reference_tours(coords, 2000, 0), "heuristic ILS 2000 kicks"
    out = []
    for c in coords:
        d = np.rint(np.linalg.norm(c[:, None] - c[None], axis=2) * 1e6).astype(np.int64)
        out.append(elkai.DistanceMatrix(d.tolist()).solve_tsp(runs=1)[:-1])
    return np.array(out, dtype=np.int32), "LKH-3 (elkai, 1 run)"


def lengths(coords: np.ndarray, tours: np.ndarray) -> np.ndarray:
    pts = np.take_along_axis(coords, tours[..., None].astype(np.int64), axis=1)
    return np.linalg.norm(pts - np.roll(pts, -1, axis=1), axis=2).sum(axis=1)


def as_batch(coords: np.ndarray) -> SubgraphBatch:
    m, n, _ = coords.shape
    return SubgraphBatch(np.tile(np.arange(n, dtype=np.int32), (m, 1)), coords,
                         np.ones(m), n)


def greedy_decode(coords: np.ndarray, heat: np.ndarray, two_opt: bool) -> np.ndarray:
    from dttgf_core.callbacks import SearchContext
    from dttgf_core.decoders import get_decoder
    from dttgf_core.graph import EdgeSet, Heatmap

    dec = get_decoder("greedy", two_opt=two_opt)
    out = []
    for c, h in zip(coords, heat, strict=True):
        pairs = np.argwhere(np.triu(h, 1) > 0).astype(np.int32)
        edges = EdgeSet.from_pairs(len(c), pairs, c)
        hm = Heatmap(edges, h[edges.u, edges.v])
        out.append(dec.decode(hm, c, SearchContext()))
    return np.array(out, dtype=np.int32)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--count", type=int, default=1000)
    ap.add_argument("--sizes", default="50,100")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=12345)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    print(f"# {datetime.date.today()} {platform.node()} torch {torch.__version__} "
          f"threads={args.threads} count={args.count}")
    rng = np.random.default_rng(args.seed)
    print("| model | n | augment | mean length | reference | gap | s per 1000 instances |")
    print("|---|---|---|---|---|---|---|")
    for n in map(int, args.sizes.split(",")):
        coords = rng.random((args.count, n, 2))
        ref_tours, ref_name = reference(coords)
        ref = lengths(coords, ref_tours)
        batch = as_batch(coords)
        for aug in (1, 8):
            solver = one_stage_solver("pomo", augment=aug, subgraph_size=n)
            t = time.perf_counter()
            tours = solver.solve_tours(batch, 0)
            sec = time.perf_counter() - t
            ln = lengths(coords, tours)
            print(f"| pomo | {n} | x{aug} | {ln.mean():.4f} | {ref_name} {ref.mean():.4f} | "
                  f"{100 * (ln / ref - 1).mean():.3f}% | {1000 * sec / args.count:.1f} |",
                  flush=True)
        ins = lengths(coords, one_stage_solver("insertion").solve_tours(batch, 0))
        print(f"| insertion | {n} | - | {ins.mean():.4f} | {ref_name} {ref.mean():.4f} | "
              f"{100 * (ins / ref - 1).mean():.3f}% | - |")
        if n == 50:
            from dttgf_core.subsolvers.learned import reference_tours

            # How good the GCN's training labels are (GcnTrainConfig.label_iterations).
            lab = lengths(coords, reference_tours(coords, 1000, 1))
            print(f"| gcn labels: heuristic ILS 1000 kicks | {n} | - | {lab.mean():.4f} | "
                  f"{ref_name} {ref.mean():.4f} | {100 * (lab / ref - 1).mean():.4f}% | - |")
            gcn = two_stage_solver("gcn", subgraph_size=n)
            t = time.perf_counter()
            heat = gcn.solve_heatmaps(batch, 0)
            sec = time.perf_counter() - t
            for two in (False, True):
                ln = lengths(coords, greedy_decode(coords, heat, two))
                print(f"| gcn + greedy{' + 2-opt' if two else ''} | {n} | - | {ln.mean():.4f} "
                      f"| {ref_name} {ref.mean():.4f} | {100 * (ln / ref - 1).mean():.3f}% | "
                      f"{1000 * sec / args.count:.1f} (heatmaps) |", flush=True)

    print("\n| sub-solver | Vsub | sub-graphs | seconds | s per 1000 sub-graphs |")
    print("|---|---|---|---|---|")
    for name, size in (("pomo", 100), ("gcn", 50)):
        sub = rng.random((1000, size, 2))
        fn = (one_stage_solver(name).solve_tours if name == "pomo"
              else two_stage_solver(name).solve_heatmaps)
        fn(as_batch(sub[:8]), 0)  # model load and first-call warm-up
        t = time.perf_counter()
        fn(as_batch(sub), 0)
        sec = time.perf_counter() - t
        print(f"| {name} | {size} | 1000 | {sec:.1f} | {sec:.1f} |", flush=True)


if __name__ == "__main__":
    main()
