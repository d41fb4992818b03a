"""Numba kernels of the merging stage (wrapped by :mod:`dttgf_core.merging`)."""

from __future__ import annotations

import numba as nb
import numpy as np


@nb.njit(cache=True)
def merge_heatmaps(indptr, indices, slot_edge, n_edges, nodes, sub_p):
    """Eq. (2) numerator and S_ij counts from dense per-sub-graph heatmaps.

    Args:
        indptr, indices, slot_edge: CSR of the Delaunay graph (int32).
        n_edges: number of undirected Delaunay edges.
        nodes: int32 (k, s), global node of each sub-graph position.
        sub_p: float64 (k, s, s), symmetric sub-heatmaps.
    Returns:
        (num float64 (n_edges,), count float64 (n_edges,)): the sum of P_l(i, j)
        and S_ij, the number of sub-graphs containing both i and j, per edge.
        Only Delaunay edges are accumulated, which is the filter of eq. (3).
    """
    n = indptr.shape[0] - 1
    num = np.zeros(n_edges)
    cnt = np.zeros(n_edges)
    loc = np.full(n, -1, dtype=np.int64)
    k, s = nodes.shape
    for l in range(k):
        for a in range(s):
            loc[nodes[l, a]] = a
        for a in range(s):
            x = nodes[l, a]
            for t in range(indptr[x], indptr[x + 1]):
                y = indices[t]
                b = loc[y]
                if b >= 0 and x < y:
                    e = slot_edge[t]
                    cnt[e] += 1.0
                    num[e] += sub_p[l, a, b]
        for a in range(s):
            loc[nodes[l, a]] = -1
    return num, cnt


@nb.njit(cache=True)
def merge_tours(indptr, indices, slot_edge, n_edges, nodes, tours):
    """Eq. (1) numerator and S_ij counts from sub-graph tours.

    Args:
        nodes: int32 (k, s), global node of each sub-graph position.
        tours: int32 (k, s), each row a permutation of 0..s-1 (local positions).
    Returns:
        (num, count) float64 (n_edges,): how many sub-tours use each Delaunay
        edge, and S_ij. Sub-tour edges that are not Delaunay edges are dropped
        (eq. (3)).
    """
    n = indptr.shape[0] - 1
    num = np.zeros(n_edges)
    cnt = np.zeros(n_edges)
    loc = np.full(n, -1, dtype=np.int64)
    k, s = nodes.shape
    for l in range(k):
        for a in range(s):
            loc[nodes[l, a]] = a
        for a in range(s):
            x = nodes[l, a]
            for t in range(indptr[x], indptr[x + 1]):
                y = indices[t]
                if loc[y] >= 0 and x < y:
                    cnt[slot_edge[t]] += 1.0
        # With s = 2 the "tour" is one edge walked twice; count it once.
        last = s if s > 2 else 1
        for a in range(last):
            x = nodes[l, tours[l, a]]
            y = nodes[l, tours[l, (a + 1) % s]]
            for t in range(indptr[x], indptr[x + 1]):
                if indices[t] == y:
                    num[slot_edge[t]] += 1.0
                    break
        for a in range(s):
            loc[nodes[l, a]] = -1
    return num, cnt
