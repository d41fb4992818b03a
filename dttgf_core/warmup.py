"""Stage 6: the pseudo-RL warm-up of the heatmap (paper eqs. 4-5).

Each iteration zeroes the edge with the largest fitness A = P * d (eq. 4),
decodes with S+2-opt and, when the tour beats the baseline T_b, keeps the
deletion and back-propagates (eq. 5) with g = beta * (exp((D(T_b) - D(T_del)) /
D(T_b)) - 1).

Decisions where the paper is ambiguous (docs/decisions.md §1–§3):
- ``sign="intent"`` (default) raises P on edges only in the better tour T_del
  and lowers it on edges only in T_b; ``sign="printed"`` does the opposite, as
  eq. (5) is printed. The undefined D(T_d) is read as D(T_b).
- A deletion that does not improve is undone, and an edge is never chosen
  twice, otherwise the same arg-max would be retried forever.
- Every S+2-opt call uses the same seed (common random numbers), so that a
  change in length comes from the edit of P rather than from sampling noise.
- Edges of T_del outside the heatmap's support join the support, so that
  edges removed by the Delaunay filter can regain P, as the paper intends.
- P is clipped at 0 after the update: the sampling decoder needs weights >= 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from dttgf_core._kernels import GAIN_EPS
from dttgf_core.callbacks import SearchContext
from dttgf_core.decoders.sample2opt import sample_and_improve
from dttgf_core.graph import EdgeSet, Heatmap, knn_lists, tour_edge_ids

_ITER_TABLE = ((500, 50), (1000, 25), (10000, 5))


def default_iterations(n: int) -> int:
    """50, 25, 5 at n = 500, 1000, 10000 (appendix), log-linear between, clamped outside."""
    ns = np.log([p[0] for p in _ITER_TABLE])
    its = [p[1] for p in _ITER_TABLE]
    return round(float(np.interp(math.log(max(n, 2)), ns, its)))


@dataclass(frozen=True)
class WarmupParams:
    """iterations: None for :func:`default_iterations`. samples: S+2-opt draws per decode."""

    iterations: int | None = None
    beta: float = 20.0
    samples: int = 1
    k: int = 10
    or_opt: bool = True
    sign: Literal["intent", "printed"] = "intent"

    def __post_init__(self) -> None:
        if self.iterations is not None and self.iterations < 0:
            raise ValueError(f"iterations must be >= 0, got {self.iterations}")
        if self.samples < 1:
            raise ValueError(f"samples must be >= 1, got {self.samples}")
        if self.sign not in ("intent", "printed"):
            raise ValueError(f"sign must be 'intent' or 'printed', got {self.sign!r}")


@dataclass(frozen=True)
class WarmupResult:
    """heatmap: the warmed heatmap. tour/length: the best S+2-opt tour T_b seen."""

    heatmap: Heatmap
    tour: np.ndarray
    length: float
    iterations: int
    improvements: int


def _with_edges(heatmap: Heatmap, p: np.ndarray, tour: np.ndarray,
                coords: np.ndarray) -> tuple[Heatmap, np.ndarray, np.ndarray | None]:
    """Grow the support by the tour's missing edges, which start at P = 0.

    Returns (heatmap with values ``p`` on the old edges, the tour's edge ids,
    old edge id -> new edge id or None when the support did not change).
    """
    ids = tour_edge_ids(heatmap.edges, tour)
    if (ids >= 0).all():
        return Heatmap(heatmap.edges, p), ids, None
    old = heatmap.edges
    nxt = np.roll(tour, -1)
    pairs = np.concatenate([old.pairs(), np.stack([tour, nxt], axis=1)[ids < 0]])
    edges = EdgeSet.from_pairs(old.n, pairs, coords)
    remap = edges.find(old.u, old.v)
    new_p = np.zeros(edges.m)
    new_p[remap] = p
    return Heatmap(edges, new_p), tour_edge_ids(edges, tour), remap


def warm_up(heatmap: Heatmap, coords: np.ndarray, ctx: SearchContext,
            params: WarmupParams = WarmupParams()) -> WarmupResult:
    """Run the warm-up. coords float64 (n, 2) on the unit square, as the heatmap's nodes."""
    n = heatmap.n
    iters = default_iterations(n) if params.iterations is None else params.iterations
    neigh = knn_lists(coords, params.k)
    seed = ctx.seed
    tour_b, len_b = sample_and_improve(heatmap, coords, neigh, params.samples, ctx, seed,
                                       or_opt=params.or_opt)
    hm = heatmap
    tried = np.zeros(hm.edges.m, dtype=bool)
    improvements = 0
    done = 0
    for _ in range(iters):
        if ctx.should_stop():
            break
        a = hm.p * hm.edges.length
        a[tried] = -1.0
        e = int(np.argmax(a))
        if a[e] <= 0.0:
            break
        done += 1
        tried[e] = True
        p_del = hm.p.copy()
        p_del[e] = 0.0
        tour_d, len_d = sample_and_improve(Heatmap(hm.edges, p_del), coords, neigh,
                                           params.samples, ctx, seed, report=False,
                                           or_opt=params.or_opt)
        if len_d >= len_b - GAIN_EPS:
            continue
        improvements += 1
        g = params.beta * (math.exp((len_b - len_d) / len_b) - 1.0)
        hm, ids_d, remap = _with_edges(hm, p_del, tour_d, coords)
        if remap is not None:
            grown = np.zeros(hm.edges.m, dtype=bool)
            grown[remap[tried]] = True
            tried = grown
        ids_b = tour_edge_ids(hm.edges, tour_b)
        sign = 1.0 if params.sign == "intent" else -1.0
        only_d = np.setdiff1d(ids_d, ids_b)
        only_b = np.setdiff1d(ids_b[ids_b >= 0], ids_d)
        p = hm.p.copy()
        p[only_d] += sign * g
        p[only_b] -= sign * g
        np.clip(p, 0.0, None, out=p)
        hm = Heatmap(hm.edges, p)
        tour_b, len_b = tour_d, len_d
        ctx.improved(len_b, tour_b)
    return WarmupResult(hm, tour_b, len_b, done, improvements)
