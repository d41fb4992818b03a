"""Stage 5: merge sub-graph results into one global heatmap (eqs. 1-3).

S_ij is the number of sub-graphs that contain both i and j, i.e. in which the
edge was *available*; only then is P_ij a frequency in [0, 1]. Accumulation
runs only over Delaunay edges, which is the filter of eq. (3): every other pair
keeps P = 0 without ever being stored. (docs/decisions.md §6 and §7.)
"""

from __future__ import annotations

import numpy as np

from dttgf_core._lazy import lazy_module
from dttgf_core.graph import EdgeSet, Heatmap

_kernels = lazy_module("dttgf_core._kernels.merging")


class HeatmapMerger:
    """Accumulates eq. (1)/(2) over chunks of sub-graphs, in O(m) memory."""

    def __init__(self, graph: EdgeSet) -> None:
        self.graph = graph
        self.num = np.zeros(graph.m)
        self.count = np.zeros(graph.m)

    def add_tours(self, nodes: np.ndarray, tours: np.ndarray) -> None:
        """nodes int32 (k, s) global ids; tours int32 (k, s) local permutations (eq. 1)."""
        if tours.shape != nodes.shape:
            raise ValueError(f"tours {tours.shape} do not match nodes {nodes.shape}")
        num, cnt = _kernels.merge_tours(
            self.graph.indptr, self.graph.indices, self.graph.slot_edge, self.graph.m,
            np.ascontiguousarray(nodes, np.int32), np.ascontiguousarray(tours, np.int32))
        self.num += num
        self.count += cnt

    def add_heatmaps(self, nodes: np.ndarray, sub_p: np.ndarray) -> None:
        """nodes int32 (k, s); sub_p float64 (k, s, s) symmetric sub-heatmaps (eq. 2)."""
        k, s = nodes.shape
        if sub_p.shape != (k, s, s):
            raise ValueError(f"sub-heatmaps {sub_p.shape} do not match nodes {nodes.shape}")
        num, cnt = _kernels.merge_heatmaps(
            self.graph.indptr, self.graph.indices, self.graph.slot_edge, self.graph.m,
            np.ascontiguousarray(nodes, np.int32), np.ascontiguousarray(sub_p, np.float64))
        self.num += num
        self.count += cnt

    def result(self) -> Heatmap:
        """P_ij = sum / S_ij on Delaunay edges seen by some sub-graph, else 0."""
        p = np.divide(self.num, self.count, out=np.zeros_like(self.num), where=self.count > 0)
        return Heatmap(self.graph, p)


def merge_tours(graph: EdgeSet, nodes: np.ndarray, tours: np.ndarray) -> Heatmap:
    """Eq. (1) + (3) in one call. See :meth:`HeatmapMerger.add_tours`."""
    m = HeatmapMerger(graph)
    m.add_tours(nodes, tours)
    return m.result()


def merge_heatmaps(graph: EdgeSet, nodes: np.ndarray, sub_p: np.ndarray) -> Heatmap:
    """Eq. (2) + (3) in one call. See :meth:`HeatmapMerger.add_heatmaps`."""
    m = HeatmapMerger(graph)
    m.add_heatmaps(nodes, sub_p)
    return m.result()
