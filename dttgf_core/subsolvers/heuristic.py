"""`heuristic`: a near-optimal small-TSP solver (2-opt + Or-opt iterated local search)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from dttgf_core.sampling import SubgraphBatch

from dttgf_core._lazy import lazy_module
from dttgf_core.params import bounded, build_params
from dttgf_core.subsolvers.base import SUBSOLVERS

_kernels = lazy_module("dttgf_core.subsolvers._kernels")

# ILS kicks per sub-graph: past the knee of the gap-versus-kicks curve at |Vsub| = 100,
# where more kicks cost time roughly in proportion and gain little (curve: BENCHMARKS.md).
DEFAULT_ITERATIONS = 500


@dataclass(frozen=True)
class HeuristicParams:
    """iterations: ILS kicks per sub-graph (see ``DEFAULT_ITERATIONS``).
    subgraph_size: |Vsub| (the paper's 100)."""

    iterations: int = bounded(10_000, default=DEFAULT_ITERATIONS)
    subgraph_size: int = bounded(200, default=100)

    def __post_init__(self) -> None:
        if self.iterations < 0:
            raise ValueError(f"iterations must be >= 0, got {self.iterations}")
        if not 4 <= self.subgraph_size <= 200:
            raise ValueError(f"subgraph_size must be in 4..200, got {self.subgraph_size}")


class Heuristic:
    name = "heuristic"
    version = "1"

    def __init__(self, params: HeuristicParams) -> None:
        self.params = params
        self.subgraph_size = params.subgraph_size

    def solve_tours(self, batch: SubgraphBatch, seed: int) -> np.ndarray:
        """int32 (k, s) sub-tours, deterministic for a given seed."""
        return _kernels.heuristic_batch(
            np.ascontiguousarray(batch.coords), np.int64(self.params.iterations), np.int64(seed)
        )


@SUBSOLVERS.register("heuristic", params_class=HeuristicParams, kind="one-stage")
def _make(**params: object) -> Heuristic:
    return Heuristic(build_params(HeuristicParams, "solver_params", params))
