"""Array tours: distances, neighbours on the tour, closed length and cyclic reversal.

A tour is an int32 (n,) array of node ids with a position index ``pos`` (int32 or int64
(n,), pos[tour[i]] = i); the edge from the last entry back to the first is implied.
Coordinates are float64 (n, 2), or for a path problem (fixed edges, a free end) the
``(xy, mark)`` pair of :func:`path_coords`: every kernel that measures only through
:func:`dist` and :func:`tour_length` takes either, compiled once for each.

Every tour change of the local searches is a sequence of reversals of cyclic position
ranges. They can be logged in a journal (int64 (cap, 2)) so that a rejected kick is undone
by replaying it backwards: a reversal is its own inverse. Rows (i, j) with i >= 0 are
reversals of positions i..j; rows (-(base + 1), m) are rewrites of m positions from
``base`` whose old contents sit on an int32 stack ``ubuf`` (ubuf[0] holds its fill; the
k-opt moves write them). A journal with zero rows (:func:`no_journal`) disables logging,
which is how the decoders' 2-opt, mcts and the sub-solvers use the one reversal kernel.
"""

from __future__ import annotations

import numba as nb
import numpy as np
from numba.core import types
from numba.extending import overload

# Subtracted from the length of a fixed edge of a path problem: more than any gain a move
# can make on the unit square (diagonal sqrt 2) from the at most ~20 other edges it
# removes, so no improving move breaks a fixed edge, and a kick that breaks one is undone
# first by the local search; small enough that lengths near it keep ~1e-14 of absolute
# rounding, far under GAIN_EPS.
FIXED_BONUS = 100.0
# A ``mark`` at or below this flags the free node (the open end's dummy).
FREE_MARK = -2


def dist(coords, a, b):
    """Distance between nodes a and b of ``coords``: float64 (n, 2) points (Euclidean),
    or a path problem's ``(xy, mark)`` (:func:`path_coords`).

    Compiled code calls the overload below; numba picks its implementation by the type
    of ``coords`` when it compiles a kernel, so the path problem's extra tests cost the
    plain tour kernels nothing (a run-time shape test cost ``ls`` about 25% of its kick
    rate). This Python body is the reference for both.
    """
    if isinstance(coords, tuple):
        xy, mark = coords
        d = float(np.hypot(xy[a, 0] - xy[b, 0], xy[a, 1] - xy[b, 1]))
        if mark[a] == b or mark[b] == a:
            return d - FIXED_BONUS
        if mark[a] <= FREE_MARK or mark[b] <= FREE_MARK:
            return 0.0
        return d
    return float(np.hypot(coords[a, 0] - coords[b, 0], coords[a, 1] - coords[b, 1]))


@overload(dist, inline="always")
def _dist_overload(coords, a, b):
    if isinstance(coords, types.BaseTuple):
        def path_dist(coords, a, b):
            xy = coords[0]
            mark = coords[1]
            dx = xy[a, 0] - xy[b, 0]
            dy = xy[a, 1] - xy[b, 1]
            d = np.sqrt(dx * dx + dy * dy)
            if mark[a] == b or mark[b] == a:
                return d - FIXED_BONUS
            if mark[a] <= FREE_MARK or mark[b] <= FREE_MARK:
                return 0.0
            return d
        return path_dist

    def euclid(coords, a, b):
        dx = coords[a, 0] - coords[b, 0]
        dy = coords[a, 1] - coords[b, 1]
        return np.sqrt(dx * dx + dy * dy)
    return euclid


def path_coords(xy: np.ndarray, mark: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ``coords`` of a path problem for every kernel that measures through
    :func:`dist`: ``xy`` float64 (n, 2) points on the unit square and ``mark`` int64
    (n,), per node its fixed partner's row, -1 for none, or ``-(partner + 2)`` for the
    free node (the open end's dummy), which is at distance 0 from every node but its
    partner. A fixed pair's distance is its length minus :data:`FIXED_BONUS`.
    """
    n = xy.shape[0]
    if xy.dtype != np.float64 or xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError("xy must be float64 (n, 2)")
    if mark.dtype != np.int64 or mark.shape != (n,):
        raise ValueError(f"mark must be int64 ({n},)")
    return np.ascontiguousarray(xy), np.ascontiguousarray(mark)


@nb.njit(cache=True, inline="always")
def succ(tour, pos, n, x):
    """Successor of node x (a branch, not ``%``: numba's modulo is a division)."""
    p = pos[x] + 1
    return tour[p if p < n else 0]


@nb.njit(cache=True, inline="always")
def pred(tour, pos, n, x):
    """Predecessor of node x."""
    p = pos[x] - 1
    return tour[p if p >= 0 else n - 1]


@nb.njit(cache=True)
def tour_length(coords, tour):
    """Closed length of int32 (n,) ``tour`` over float64 (n, 2) ``coords``."""
    n = tour.shape[0]
    total = 0.0
    for i in range(n):
        total += dist(coords, tour[i], tour[(i + 1) % n])
    return total


@nb.njit(cache=True, inline="always")
def no_journal():
    """An int64 (0, 2) journal: reversals are not logged."""
    return np.empty((0, 2), dtype=np.int64)


@nb.njit(cache=True)
def reverse_exact(tour, pos, n, i, j, jour, jl):
    """Reverse exactly the cyclic position range i..j (inclusive); log it in row jl of
    ``jour`` unless the journal has no rows. Returns the new journal length."""
    if jour.shape[0] > 0:
        jour[jl, 0] = i
        jour[jl, 1] = j
        jl += 1
    inner = (j - i) % n + 1
    for _ in range(inner // 2):
        a = tour[i]
        b = tour[j]
        tour[i] = b
        pos[b] = i
        tour[j] = a
        pos[a] = j
        i += 1
        if i == n:
            i = 0
        j -= 1
        if j < 0:
            j = n - 1
    return jl


@nb.njit(cache=True)
def reverse(tour, pos, n, i, j, jour, jl):
    """Reverse the cyclic range i..j or, if shorter, its complement (the same cycle read
    backwards), so one 2-opt move costs at most n/2 swaps. Returns the journal length."""
    inner = (j - i) % n + 1
    if 2 * inner > n:
        i, j = (j + 1) % n, (i - 1) % n
    return reverse_exact(tour, pos, n, i, j, jour, jl)


@nb.njit(cache=True)
def undo(tour, pos, n, jour, jl, ubuf, jl0=0):
    """Replay the journal backwards from row jl - 1 to row jl0, restoring the tour as it
    was before row jl0 (and popping the rewrites' old contents off ``ubuf``)."""
    none = no_journal()
    ul = ubuf[0]
    for t in range(jl - 1, jl0 - 1, -1):
        if jour[t, 0] >= 0:
            reverse_exact(tour, pos, n, jour[t, 0], jour[t, 1], none, 0)
        else:
            base = -jour[t, 0] - 1
            m = jour[t, 1]
            ul -= m
            for q in range(m):
                node = ubuf[1 + ul + q]
                p = (base + q) % n
                tour[p] = node
                pos[node] = p
    ubuf[0] = ul
