"""A spatial grid over [0, 1]^2 for nearest-unvisited queries (the decoders' jumps).

A grid of side g buckets points by cell; removed points are swapped past their cell's alive
range, so removal is O(1) and a nearest query searches rings of cells outwards.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from dttgf_core._kernels.tour import dist


@nb.njit(cache=True)
def grid_build(coords, g):
    """Bucket points into a g x g grid over [0, 1]^2.

    Returns (cell_start int64 (g*g+1,), cell_nodes int32 (n,), node_slot int64 (n,),
    cell_alive int64 (g*g,)); ``cell_nodes[cell_start[c]:cell_start[c]+cell_alive[c]]``
    are the points of cell c not yet removed.
    """
    n = coords.shape[0]
    cell = np.empty(n, dtype=np.int64)
    counts = np.zeros(g * g, dtype=np.int64)
    for i in range(n):
        cx = min(int(coords[i, 0] * g), g - 1)
        cy = min(int(coords[i, 1] * g), g - 1)
        cell[i] = cy * g + cx
        counts[cell[i]] += 1
    start = np.zeros(g * g + 1, dtype=np.int64)
    for c in range(g * g):
        start[c + 1] = start[c] + counts[c]
    fill = start[:-1].copy()
    nodes = np.empty(n, dtype=np.int32)
    slot = np.empty(n, dtype=np.int64)
    for i in range(n):
        nodes[fill[cell[i]]] = i
        slot[i] = fill[cell[i]]
        fill[cell[i]] += 1
    return start, nodes, slot, counts.copy()


@nb.njit(cache=True)
def grid_remove(coords, g, start, nodes, slot, alive, i):
    """Remove point i from its cell in O(1) by swapping it past the alive range."""
    cx = min(int(coords[i, 0] * g), g - 1)
    cy = min(int(coords[i, 1] * g), g - 1)
    c = cy * g + cx
    last = start[c] + alive[c] - 1
    j = nodes[last]
    s = slot[i]
    nodes[s] = j
    slot[j] = s
    nodes[last] = i
    slot[i] = last
    alive[c] -= 1


@nb.njit(cache=True)
def grid_nearest(coords, g, start, nodes, alive, x):
    """Nearest point still in the grid to point x, or -1 when the grid is empty.

    Searches rings of cells outwards and stops once the ring's lower bound on
    distance exceeds the best found, so a query costs O(cells searched).
    """
    cx = min(int(coords[x, 0] * g), g - 1)
    cy = min(int(coords[x, 1] * g), g - 1)
    best = -1
    best_d = np.inf
    h = 1.0 / g
    for r in range(g):
        if best >= 0 and (r - 1) * h > best_d:
            break
        for yy in range(cy - r, cy + r + 1):
            if yy < 0 or yy >= g:
                continue
            edge_row = yy == cy - r or yy == cy + r
            step = 1 if edge_row else 2 * r
            xx = cx - r
            while xx <= cx + r:
                if 0 <= xx < g:
                    c = yy * g + xx
                    for t in range(start[c], start[c] + alive[c]):
                        j = nodes[t]
                        d = dist(coords, x, j)
                        if d < best_d:
                            best_d = d
                            best = j
                if step == 0:
                    break
                xx += step
    return best
