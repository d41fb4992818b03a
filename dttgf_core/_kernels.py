"""Numba kernels of the sampling and merging stages (private; see sampling.py, merging.py)."""

from __future__ import annotations

import heapq

import numba as nb
import numpy as np


@nb.njit(cache=True)
def sample_subgraphs(indptr, indices, size, count, until_covered, counter):
    """Depth-first, nearest-first sub-graph walks along the graph's edges.

    Args:
        indptr: int32 (n+1,), indices: int32 (2m,), CSR with nearest-first rows.
        size: nodes per sub-graph (<= n).
        count: sub-graphs to draw before the coverage check.
        until_covered: keep drawing after ``count`` while some node has O = 0.
        counter: int32 (n,), the coverage counter O; updated in place.
    Returns:
        int32 (k, size), the node ids of each sub-graph in the order visited.
    """
    n = indptr.shape[0] - 1
    capacity = count + (n if until_covered else 0)
    out = np.empty((capacity, size), dtype=np.int32)
    # Lazy min-heap of (O_i, i): entries go stale when O_i grows; the
    # tie-break on the lower index keeps the walk deterministic.
    heap = [(np.int64(counter[i]), np.int64(i)) for i in range(n)]
    heapq.heapify(heap)
    stamp = np.full(n, -1, dtype=np.int64)
    stack = np.empty(indices.shape[0] + size + 1, dtype=np.int32)
    k = 0
    while k < capacity:
        while True:
            o, start = heap[0]
            if o == counter[start]:
                break
            heapq.heappop(heap)
        if k >= count and (not until_covered or counter[start] > 0):
            break
        filled = 0
        top = 0
        stack[top] = start
        top += 1
        while top > 0 and filled < size:
            top -= 1
            x = stack[top]
            if stamp[x] == k:
                continue
            stamp[x] = k
            out[k, filled] = x
            filled += 1
            counter[x] += 1
            heapq.heappush(heap, (np.int64(counter[x]), np.int64(x)))
            # Push farthest first so that the nearest neighbour is walked next.
            for s in range(indptr[x + 1] - 1, indptr[x] - 1, -1):
                y = indices[s]
                if stamp[y] != k:
                    stack[top] = y
                    top += 1
        k += 1
    return out[:k]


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
