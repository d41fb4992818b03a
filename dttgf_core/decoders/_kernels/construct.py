"""Tour construction: the sampling decoder and greedy edge insertion.

Both build an int32 (n,) tour from weighted sparse edges and fall back on the spatial grid
(:mod:`.grid`) to jump to the nearest unvisited node or fragment end, so they never need
edges outside the sparse support.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from dttgf_core._kernels.rng import rand
from dttgf_core.decoders._kernels.grid import grid_build, grid_nearest, grid_remove


@nb.njit(cache=True, nogil=True)
def sample_tour(coords, row_start, row_end, nbr, weight, start_node, g, state):
    """The sampling decoder: walk the weighted candidate rows, the next node drawn among the
    unvisited candidates of the current one with probability proportional to its weight.

    When no unvisited candidate has weight > 0, jump to the nearest unvisited node (grid
    search), so every row, empty or not, yields a tour. One kernel serves both row layouts:
    a CSR heatmap (row_start = indptr[:-1], row_end = indptr[1:], nbr = indices, weight =
    P per slot) and padded (n, cap) candidate rows (row_start = arange(n) * cap, row_end =
    row_start + ncand, nbr = cand.ravel(), weight = W.ravel(), views without a copy).

    Args:
        coords: float64 (n, 2) on [0, 1]^2; row_start, row_end: int64 (n,) slot range of
        each node's row; nbr: int32 flat neighbour per slot; weight: float64 flat weight
        >= 0 per slot; g: grid side; state: int64 (3,) RNG state (:mod:`.rng`), advanced.
    Returns int32 (n,) tour starting at ``start_node``.
    """
    n = coords.shape[0]
    gs, gn, gslot, galive = grid_build(coords, g)
    visited = np.zeros(n, dtype=np.bool_)
    tour = np.empty(n, dtype=np.int32)
    cur = start_node
    for k in range(n):
        tour[k] = cur
        visited[cur] = True
        grid_remove(coords, g, gs, gn, gslot, galive, cur)
        if k == n - 1:
            break
        total = 0.0
        for t in range(row_start[cur], row_end[cur]):
            if not visited[nbr[t]]:
                total += weight[t]
        nxt = -1
        if total > 0.0:
            r = rand(state) * total
            acc = 0.0
            for t in range(row_start[cur], row_end[cur]):
                j = nbr[t]
                if not visited[j] and weight[t] > 0.0:
                    acc += weight[t]
                    nxt = j
                    if acc >= r:
                        break
        if nxt < 0:
            nxt = grid_nearest(coords, g, gs, gn, galive, cur)
        cur = nxt
    return tour


@nb.njit(cache=True)
def find(parent, x):
    """Root of x in the union-find forest ``parent`` (int64 (n,)), halving the path."""
    while parent[x] != x:
        parent[x] = parent[parent[x]]
        x = parent[x]
    return x


@nb.njit(cache=True)
def greedy_tour(coords, eu, ev, order, g):
    """Greedy edge insertion in the given edge order, fragments joined by nearest ends.

    Args:
        eu, ev: int32 (m,) candidate edges; order: int64 (m,) their insertion order.
    Returns int32 (n,) tour.
    """
    n = coords.shape[0]
    deg = np.zeros(n, dtype=np.int64)
    adj = np.full((n, 2), -1, dtype=np.int32)
    parent = np.arange(n)
    for t in range(order.shape[0]):
        e = order[t]
        a = eu[e]
        b = ev[e]
        if deg[a] >= 2 or deg[b] >= 2:
            continue
        ra = find(parent, a)
        rb = find(parent, b)
        if ra == rb:
            continue
        parent[ra] = rb
        adj[a, deg[a]] = b
        adj[b, deg[b]] = a
        deg[a] += 1
        deg[b] += 1
    # Walk the fragments; from each fragment's far end jump to the nearest
    # fragment end (isolated nodes count as fragments with both ends equal).
    gs, gn, gslot, galive = grid_build(coords, g)
    # Interior nodes can never be jump targets.
    for i in range(n):
        if deg[i] == 2:
            grid_remove(coords, g, gs, gn, gslot, galive, i)
    visited = np.zeros(n, dtype=np.bool_)
    tour = np.empty(n, dtype=np.int32)
    k = 0
    cur = 0
    for i in range(n):
        if deg[i] < 2:
            cur = i
            break
    while k < n:
        # cur is an unvisited fragment end: walk to the other end.
        prev = -1
        x = cur
        while True:
            tour[k] = x
            k += 1
            visited[x] = True
            if deg[x] < 2:
                grid_remove(coords, g, gs, gn, gslot, galive, x)
            nxt = -1
            for s in range(2):
                y = adj[x, s]
                if y >= 0 and y != prev and not visited[y]:
                    nxt = y
                    break
            if nxt < 0:
                break
            prev = x
            x = nxt
        if k < n:
            cur = grid_nearest(coords, g, gs, gn, galive, x)
    return tour
