"""The local-search drivers: the don't-look-bit queue loop, ``two_opt`` and ``ils``.

``local_search`` tries, per active node, 2-opt, Or-opt, sequential k-opt and LK moves
(:mod:`.moves`, :mod:`.kopt`) in that order; ``two_opt`` runs it to a local optimum of the
whole tour, ``ils`` iterates local double-bridge kicks around it with threshold
acceptance and undoes rejected kicks from the journal.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from dttgf_core._kernels import DRIFT_EPS
from dttgf_core._kernels.rng import randint
from dttgf_core._kernels.tour import dist, no_journal, pred, reverse_exact, succ, tour_length, undo
from dttgf_core.decoders._kernels.kopt import try_kopt
from dttgf_core.decoders._kernels.moves import push, try_lk, try_or_opt, try_two_opt


@nb.njit(cache=True)
def local_search(coords, tour, pos, neigh, queue, inq, head, size, or_opt, max_moves,
                  sweep, jour, jl, ubuf, kick, undo_gain, lk_depth=0, lk_breadth=0, kopt=0,
                  chain=0):
    """Process the queue of active nodes until it empties.

    A node stays at the head while it keeps improving; then its don't-look bit
    is set. With ``sweep``, an emptied queue is refilled with every node until
    a whole sweep finds nothing: don't-look bits alone can miss a move whose
    gain shows only at a sleeping node. Stops early after ``max_moves`` moves
    (-1: no cap) or when the journal is nearly full.

    ``kick``: int64 (8,) the end nodes of a double bridge just made, as pairs whose edges
    it removed (x, b1), (b2, c1), (c2, d1), (d2, y), and ``undo_gain`` its length added;
    or an empty array. With a kick, the search stops as soon as its moves have gained the
    kick's length back (no more) and the four removed edges are all in the tour again:
    the kick is undone and the tour is the locally optimal one from before it, so the
    rest of the queue would only fail (most kicks end so; docs/decisions.md §35).
    Returns (moves, total gain, head, size, jl).
    """
    n = tour.shape[0]
    moves = 0
    gain = 0.0
    since_sweep = 0
    cap = jour.shape[0]
    added = np.empty((max(lk_depth, 1), 2), dtype=np.int64)
    kd = max(kopt, 1)
    scratch = np.zeros((10, 2 * kd + 2), dtype=np.int64)
    gscr = np.zeros((2, kd + 1))
    tabu = np.zeros((chain * kd + 1, 2), dtype=np.int64)
    touch = np.zeros((chain + 1) * 2 * kd, dtype=np.int64)
    while max_moves < 0 or moves < max_moves:
        if cap > 0 and jl > cap - 4:
            break
        if size == 0:
            if not sweep or since_sweep == 0:
                break
            since_sweep = 0
            for i in range(n):
                queue[i] = tour[i]
                inq[tour[i]] = True
            head = 0
            size = n
        a = queue[head]
        g, size, jl = try_two_opt(coords, tour, pos, neigh, n, a, queue, inq, head, size,
                                   jour, jl)
        if g == 0.0 and or_opt:
            g, size, jl = try_or_opt(coords, tour, pos, neigh, n, a, queue, inq, head,
                                      size, jour, jl)
        if g == 0.0 and kopt >= 3:
            g, size, jl = try_kopt(coords, tour, pos, neigh, n, a, kopt, queue, inq, head,
                                    size, jour, jl, ubuf, scratch, gscr, tabu, touch, chain)
        if g == 0.0 and lk_depth > 1:
            g, size, jl = try_lk(coords, tour, pos, neigh, n, a, queue, inq, head, size,
                                  jour, jl, lk_depth, lk_breadth, added)
        if g > 0.0:
            moves += 1
            since_sweep += 1
            gain += g
            if (kick.shape[0] == 8 and abs(gain - undo_gain) <= DRIFT_EPS
                    and _undone(tour, pos, n, kick)):
                break
        else:
            head = (head + 1) % n
            size -= 1
            inq[a] = False
    return moves, gain, head, size, jl


@nb.njit(cache=True)
def _undone(tour, pos, n, kick):
    """Whether the four edges (kick[2i], kick[2i+1]) are all in the tour."""
    for i in range(4):
        a = kick[2 * i]
        b = kick[2 * i + 1]
        if succ(tour, pos, n, a) != b and pred(tour, pos, n, a) != b:
            return False
    return True


@nb.njit(cache=True, nogil=True)
def two_opt(coords, tour, neigh, max_moves, or_opt, kopt):
    """2-opt (and optionally Or-opt) with neighbour lists and don't-look bits.

    Args:
        coords: float64 (n, 2); tour: int32 (n,), improved in place;
        neigh: int32 (n, k) candidate neighbours, nearest first;
        max_moves: stop after this many improving moves (-1: none);
        or_opt: also try moving segments of 1-3 nodes (Or-opt);
        kopt: also try sequential k-opt moves up to this k (< 3: none).
    Returns the number of improving moves made. A node's scan is O(k), so a
    pass over the active nodes is O(n k) plus the reversals.
    """
    return _descend(coords, tour, neigh, tour.astype(np.int64), max_moves, or_opt, kopt, True)


@nb.njit(cache=True, nogil=True)
def two_opt_from(coords, tour, neigh, start, max_moves, or_opt, kopt):
    """:func:`two_opt` with only the nodes ``start`` (int64 (s,)) active at first, and no
    sweep: the search spreads from them through the nodes its moves touch, and ends when
    none of those improves (or after ``max_moves`` moves, -1: no cap). On a tour that is
    locally optimal but for a few places, this costs the moves at those places instead of
    a scan of every node. Returns the number of improving moves made."""
    return _descend(coords, tour, neigh, start, max_moves, or_opt, kopt, False)


@nb.njit(cache=True)
def _descend(coords, tour, neigh, start, max_moves, or_opt, kopt, sweep):
    """The local search of :func:`two_opt` (``sweep``: every node in turn, ``start`` being
    the whole tour) and :func:`two_opt_from` from ``start``'s nodes."""
    n = tour.shape[0]
    if n < 4:
        return 0
    pos = np.empty(n, dtype=np.int64)
    for i in range(n):
        pos[tour[i]] = i
    queue = np.empty(n, dtype=np.int64)
    inq = np.zeros(n, dtype=np.bool_)
    size = 0
    for i in range(start.shape[0]):
        size = push(queue, inq, 0, size, n, start[i])
    none = no_journal()
    ubuf = np.zeros(n + 1 if kopt >= 3 else 1, dtype=np.int32)
    moves, _, _, _, _ = local_search(coords, tour, pos, neigh, queue, inq, 0, size, or_opt,
                                      max_moves, sweep, none, 0, ubuf,
                                      np.empty(0, dtype=np.int64), 0.0, 0, 0, kopt)
    return moves


@nb.njit(cache=True, nogil=True)
def ils(coords, tour, best, best_len, neigh, kicks, state, window, or_opt, jour, lk_depth,
        lk_breadth, accept, kopt, ubuf, chain):
    """Iterated local search: local double-bridge kicks, each re-optimised locally.

    A kick is a double bridge confined to ``window`` consecutive positions, so
    it costs O(window), not O(n); only the eight nodes at its ends are re-activated for
    2-opt / Or-opt / k-opt / LK. The result is kept when it is at most ``accept``
    (a length) longer than the current tour (threshold accepting: with 0 the walk stalls in
    the first deep local optimum), else the journal undoes it.

    Args:
        coords float64 (n, 2); tour int32 (n,), the current tour, changed in place;
        best int32 (n,), the best tour so far (updated in place) and its length
        ``best_len``; neigh int32 (n, k) nearest-first candidates; kicks: how many;
        state: int64 (3,) RNG state (:mod:`dttgf_core._kernels.rng`), advanced in place,
        so consecutive calls continue one stream; window: kick span in positions;
        jour: int64 (cap, 2);
        lk_depth / lk_breadth: LK chain depth (< 2: no LK) and first-level breadth;
        accept: worsening accepted per kick, in length units; kopt: sequential
        k-opt depth (< 3: none); ubuf: int32 (>= n + 1,) rewrite journal stack;
        chain: further k-opt steps after a non-gainful one (LKH-style).
    Returns (current length, best length, improving kicks).
    """
    n = tour.shape[0]
    pos = np.empty(n, dtype=np.int64)
    for i in range(n):
        pos[tour[i]] = i
    queue = np.empty(n, dtype=np.int64)
    inq = np.zeros(n, dtype=np.bool_)
    cur = tour_length(coords, tour)
    third = max(1, min(window, n - 2) // 3)
    better = 0
    kick = np.empty(8, dtype=np.int64)
    for _ in range(kicks):
        # Double bridge: x [B][C][D] y -> x [D][C][B] y with B, C, D of 1..window/3
        # nodes each. It is a non-sequential 4-opt move, which 2-opt, Or-opt and
        # sequential 3-opt cannot undo in one step (a swap of two adjacent
        # segments only changes 3 edges and was undone 90% of the time).
        i = randint(state, n)
        l1 = 1 + randint(state, third)
        l2 = 1 + randint(state, third)
        l3 = 1 + randint(state, third)
        if l1 + l2 + l3 + 2 > n:
            continue
        x = tour[i]
        b1 = tour[(i + 1) % n]
        b2 = tour[(i + l1) % n]
        c1 = tour[(i + l1 + 1) % n]
        c2 = tour[(i + l1 + l2) % n]
        d1 = tour[(i + l1 + l2 + 1) % n]
        d2 = tour[(i + l1 + l2 + l3) % n]
        y = tour[(i + l1 + l2 + l3 + 1) % n]
        delta = (dist(coords, x, d1) + dist(coords, d2, c1) + dist(coords, c2, b1)
                 + dist(coords, b2, y) - dist(coords, x, b1) - dist(coords, b2, c1)
                 - dist(coords, c2, d1) - dist(coords, d2, y))
        jl = 0
        ubuf[0] = 0
        p1 = (i + 1) % n
        pe = (i + l1 + l2 + l3) % n
        # Reverse the whole window, then each block back: D C B in order.
        jl = reverse_exact(tour, pos, n, p1, pe, jour, jl)
        jl = reverse_exact(tour, pos, n, p1, (i + l3) % n, jour, jl)
        jl = reverse_exact(tour, pos, n, (i + l3 + 1) % n, (i + l3 + l2) % n, jour, jl)
        jl = reverse_exact(tour, pos, n, (i + l3 + l2 + 1) % n, pe, jour, jl)
        head = 0
        size = 0
        size = push(queue, inq, head, size, n, b1)
        size = push(queue, inq, head, size, n, b2)
        size = push(queue, inq, head, size, n, c1)
        size = push(queue, inq, head, size, n, c2)
        size = push(queue, inq, head, size, n, d1)
        size = push(queue, inq, head, size, n, d2)
        size = push(queue, inq, head, size, n, x)
        size = push(queue, inq, head, size, n, y)
        kick[0] = x
        kick[1] = b1
        kick[2] = b2
        kick[3] = c1
        kick[4] = c2
        kick[5] = d1
        kick[6] = d2
        kick[7] = y
        _, gain, head, size, jl = local_search(coords, tour, pos, neigh, queue, inq, head,
                                                size, or_opt, -1, False, jour, jl, ubuf,
                                                kick, delta, lk_depth, lk_breadth, kopt,
                                                chain)
        for t in range(size):
            inq[queue[(head + t) % n]] = False
        new = cur + delta - gain
        if new <= cur + accept + DRIFT_EPS:
            cur = new
            if cur < best_len - DRIFT_EPS:
                # Exact length: the incremental sum drifts over millions of kicks.
                cur = tour_length(coords, tour)
                if cur < best_len - DRIFT_EPS:
                    best_len = cur
                    best[:] = tour
                    better += 1
        else:
            undo(tour, pos, n, jour, jl, ubuf)
    return tour_length(coords, tour), best_len, better
