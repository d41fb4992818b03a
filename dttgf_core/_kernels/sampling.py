"""Numba kernel of the sampling stage (wrapped by :mod:`dttgf_core.sampling`)."""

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
