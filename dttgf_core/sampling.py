"""Stage 3: sample sub-graphs along Delaunay edges (paper, "Graph Sampling").

Reading of the paper (docs/decisions.md §4 and §5): the walk is a depth-first
search from the least-covered node; at every node its Delaunay neighbours are visited
nearest first, and the walk backtracks when a node has no unvisited
neighbour. Sub-graphs are therefore connected in the Delaunay graph and have
exactly |Vsub| nodes. After the paper's ceil(n / |Vsub| * omega) walks, more
walks start from uncovered nodes until every node is covered.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dttgf_core._lazy import lazy_module
from dttgf_core.graph import EdgeSet

_kernels = lazy_module("dttgf_core._kernels.sampling")


@dataclass(frozen=True)
class SamplingParams:
    """size: |Vsub|, or None for the sub-solver's own size. omega: the paper's 5."""

    size: int | None = None
    omega: float = 5.0

    def __post_init__(self) -> None:
        if self.size is not None and self.size < 2:
            raise ValueError(f"size must be >= 2, got {self.size}")
        if not self.omega > 0:
            raise ValueError(f"omega must be > 0, got {self.omega}")


@dataclass(frozen=True)
class SubgraphBatch:
    """Sub-graphs of one size, re-normalised for solving.

    Attributes:
        nodes: int32 (k, s), global node ids.
        coords: float64 (k, s, 2), each sub-graph shifted and scaled into [0, 1]^2
            with its aspect ratio kept.
        scale: float64 (k,), parent units per sub-graph unit (a sub-graph length
            times ``scale[l]`` is a length on the parent's unit square).
        n_parent: nodes of the instance they were drawn from.
    """

    nodes: np.ndarray
    coords: np.ndarray
    scale: np.ndarray
    n_parent: int

    @property
    def count(self) -> int:
        return int(self.nodes.shape[0])

    @property
    def size(self) -> int:
        return int(self.nodes.shape[1])

    def chunks(self, chunk: int) -> list[SubgraphBatch]:
        """Split into batches of at most ``chunk`` sub-graphs (bounded memory)."""
        return [
            SubgraphBatch(self.nodes[i : i + chunk], self.coords[i : i + chunk],
                          self.scale[i : i + chunk], self.n_parent)
            for i in range(0, self.count, chunk)
        ]


def subgraph_count(n: int, size: int, omega: float) -> int:
    """The paper's ceil(n / |Vsub| * omega)."""
    return max(1, math.ceil(n / size * omega))


def normalise_batch(unit: np.ndarray, nodes: np.ndarray, n_parent: int) -> SubgraphBatch:
    """Gather and re-normalise sub-graph coordinates. nodes int32 (k, s)."""
    pts = unit[nodes]
    lo = pts.min(axis=1, keepdims=True)
    span = (pts.max(axis=1, keepdims=True) - lo).max(axis=2, keepdims=True)
    span = np.where(span > 0, span, 1.0)
    return SubgraphBatch(
        nodes=np.ascontiguousarray(nodes, dtype=np.int32),
        coords=np.ascontiguousarray((pts - lo) / span),
        scale=span.reshape(-1).astype(np.float64),
        n_parent=n_parent,
    )


def sample_subgraphs(graph: EdgeSet, unit: np.ndarray, size: int,
                     params: SamplingParams = SamplingParams()) -> SubgraphBatch:
    """Draw the sub-graphs of an instance.

    Args:
        graph: the Delaunay graph (rows nearest-first).
        unit: float64 (n, 2), the instance on the unit square.
        size: |Vsub|. When n <= size the whole instance is one sub-graph
            (docs/decisions.md §8).
    Returns:
        A batch whose sub-graphs together cover every node.
    """
    n = graph.n
    if n <= size:
        return normalise_batch(unit, np.arange(n, dtype=np.int32)[None, :], n)
    counter = np.zeros(n, dtype=np.int32)
    nodes = _kernels.sample_subgraphs(graph.indptr, graph.indices, np.int64(size),
                                      np.int64(subgraph_count(n, size, params.omega)),
                                      True, counter)
    return normalise_batch(unit, nodes, n)
