"""`greedy`: heatmap-greedy edge insertion, optionally polished by 2-opt.

Edges are taken by decreasing P (ties: shorter first), skipping any that
would give a node degree 3 or close a sub-tour, as in Fu et al. 2021 and
DIMES. Edges outside the heatmap's support are never needed: the fragments
left at the end are joined by nearest free ends.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dttgf_core._lazy import lazy_module
from dttgf_core.callbacks import SearchContext
from dttgf_core.decoders.base import DECODERS, grid_side
from dttgf_core.decoders.tours import tour_length, two_opt
from dttgf_core.graph import Heatmap, knn_lists
from dttgf_core.params import bounded, build_params

_construct = lazy_module("dttgf_core.decoders._kernels.construct")


@dataclass(frozen=True)
class GreedyParams:
    """two_opt: polish the greedy tour by local search. k: neighbour-list length.
    or_opt: add Or-opt moves to that local search."""

    two_opt: bool = True
    k: int = bounded(50, default=10)
    or_opt: bool = True

    def __post_init__(self) -> None:
        if self.k < 1:
            raise ValueError(f"k must be >= 1, got {self.k}")


class Greedy:
    name = "greedy"

    def __init__(self, params: GreedyParams) -> None:
        self.params = params

    def decode(self, heatmap: Heatmap, coords: np.ndarray, ctx: SearchContext) -> np.ndarray:
        e = heatmap.edges
        order = np.lexsort((e.length, -heatmap.p)).astype(np.int64)
        tour = _construct.greedy_tour(coords, e.u, e.v, order, grid_side(coords.shape[0]))
        ctx.improved(tour_length(coords, tour), tour)
        if self.params.two_opt and not ctx.should_stop():
            tour = two_opt(coords, tour, knn_lists(coords, self.params.k), ctx,
                           self.params.or_opt)
            ctx.improved(tour_length(coords, tour), tour)
        return tour


@DECODERS.register(
    "greedy", params_class=GreedyParams, kind="decoder",
    stops="its 2-opt/Or-opt local optimum, which it cannot improve (usually well "
          "before a time limit), or the time limit if that comes first")
def _make(**params: object) -> Greedy:
    return Greedy(build_params(GreedyParams, "decoder_params", params))
