"""The two sub-solver protocols and their registry."""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:
    from dttgf_core.sampling import SubgraphBatch

from dttgf_core.registry import Registry


@runtime_checkable
class OneStageSolver(Protocol):
    """Maps a batch of sub-graphs to sub-tours (POMO, AM, heuristics)."""

    name: str
    subgraph_size: int
    version: str

    def solve_tours(self, batch: SubgraphBatch, seed: int) -> np.ndarray:
        """Returns int32 (k, s): row l is a permutation of 0..s-1 over batch.coords[l]."""
        ...


@runtime_checkable
class TwoStageSolver(Protocol):
    """Maps a batch of sub-graphs to sub-heatmaps (Att-GCN, GCN, distance priors)."""

    name: str
    subgraph_size: int
    version: str

    def solve_heatmaps(self, batch: SubgraphBatch, seed: int) -> np.ndarray:
        """Returns float64 (k, s, s): symmetric, non-negative, zero diagonal."""
        ...


SubSolver = OneStageSolver | TwoStageSolver

SUBSOLVERS: Registry[SubSolver] = Registry("solver")
