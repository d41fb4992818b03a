"""Kernels of the partitioned search (:mod:`dttgf_core.decoders.partition`).

A cell's sub-problem is the closed tour over the cell's nodes in the order the global
tour visits them, in which each stretch of the global tour outside the cell is one fixed
edge from the exit of one piece to the entry of the next (docs/decisions.md §28).
:func:`splice` writes a solved sub-problem back: the new cycle over the cell's nodes,
with each fixed edge replaced by the outside stretch it stands for, walked in the
direction the new cycle crosses it.
"""

from __future__ import annotations

import numba as nb


@nb.njit(cache=True, nogil=True)
def splice(tour, pos, nodes, cycle, partner, is_exit, out):
    """Write a solved cell sub-problem back into the global tour.

    Args:
        tour: int32 (n,) the global tour, rewritten in place; pos: int64 (n,) its position
            index, updated in place.
        nodes: int32 (m,) global node of each sub-problem node.
        cycle: int32 (m,) the new cyclic order of the sub-problem's nodes (local indices);
            every fixed pair must be adjacent in it.
        partner: int64 (m,) per local node its fixed partner (local index) or -1.
        is_exit: bool (m,) whether the local node is a piece's exit, so that the global
            tour leaves the cell forward from it towards its partner.
        out: int32 (n,) scratch.
    Returns the number of nodes written (n when the sub-problem was consistent with the
    tour; anything else leaves ``tour`` and ``pos`` untouched).
    """
    n = tour.shape[0]
    m = cycle.shape[0]
    w = 0
    for i in range(m):
        a = cycle[i]
        b = cycle[i + 1] if i + 1 < m else cycle[0]
        if w >= n:
            return -1
        out[w] = nodes[a]
        w += 1
        if partner[a] == b:
            gb = nodes[b]
            p = pos[nodes[a]]
            # An exit's stretch runs forward to the next piece's entry, an entry's
            # backward to the previous piece's exit.
            step = 1 if is_exit[a] else n - 1
            p = p + step
            if p >= n:
                p -= n
            while tour[p] != gb:
                if w >= n:
                    return -1
                out[w] = tour[p]
                w += 1
                p = p + step
                if p >= n:
                    p -= n
    if w != n:
        return w
    for i in range(n):
        tour[i] = out[i]
        pos[out[i]] = i
    return w
