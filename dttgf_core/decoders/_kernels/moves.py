"""Local-search moves on array tours: 2-opt, Or-opt and Lin-Kernighan chains of flips.

Every move takes the tour, its position index, the candidate lists ``neigh`` (int32 (n, k),
nearest first, which the gain criterion prunes on) and the queue of active nodes (don't-look
bits: int64 (n,) ring ``queue`` with ``head`` / ``size``, bool (n,) ``inq``). A move is the
first improving one found at its node; it is applied through journaled reversals
(:mod:`dttgf_core._kernels.tour`) and re-activates the ends of the changed edges.
Each ``try_*`` returns (gain, queue size, journal length); gain 0: no move.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from dttgf_core._kernels import GAIN_EPS
from dttgf_core._kernels.tour import dist, pred, reverse, reverse_exact, succ


@nb.njit(cache=True, inline="always")
def push(queue, inq, head, size, n, x):
    """Re-activate node x (clear its don't-look bit). Returns the new queue size."""
    if not inq[x]:
        inq[x] = True
        queue[(head + size) % n] = x
        size += 1
    return size


@nb.njit(cache=True, inline="always")
def is_added(added, steps, a, b):
    for s in range(steps):
        if (added[s, 0] == a and added[s, 1] == b) or (added[s, 0] == b and added[s, 1] == a):
            return True
    return False


@nb.njit(cache=True)
def or_move(tour, pos, n, s1, s2, e1, e2, flip, jour, jl):
    """Move the segment s1..s2 (forward) between e1 and e2 = succ(e1). Returns jl.

    The tour reads p [s1..s2] nx G e1 e2 R p. Swapping the blocks [S][G] or
    [R][S] by reversals gives the same cycle; the shorter block is moved.
    ``flip`` inserts the segment reversed (e1 s2..s1 e2).
    """
    ps1 = pos[s1]
    ps2 = pos[s2]
    p = tour[(ps1 - 1) % n]
    nx = tour[(ps2 + 1) % n]
    g_len = (pos[e1] - pos[nx]) % n + 1
    r_len = (pos[p] - pos[e2]) % n + 1
    if g_len <= r_len:
        # [S][G] -> [G][S'] ; S' = S (rev S, rev G, rev all) or rev S (rev G, rev all).
        gi = pos[nx]
        gj = pos[e1]
        if not flip:
            jl = reverse_exact(tour, pos, n, ps1, ps2, jour, jl)
        jl = reverse_exact(tour, pos, n, gi, gj, jour, jl)
        jl = reverse_exact(tour, pos, n, ps1, gj, jour, jl)
    else:
        # [R][S] -> [S'][R].
        ri = pos[e2]
        rj = pos[p]
        jl = reverse_exact(tour, pos, n, ri, rj, jour, jl)
        if not flip:
            jl = reverse_exact(tour, pos, n, ps1, ps2, jour, jl)
        jl = reverse_exact(tour, pos, n, ri, ps2, jour, jl)
    return jl


@nb.njit(cache=True)
def try_two_opt(coords, tour, pos, neigh, n, a, queue, inq, head, size, jour, jl):
    """First improving 2-opt move at node a. Returns (gain, size, jl); gain 0: none."""
    k = neigh.shape[1]
    for direction in range(2):
        b = succ(tour, pos, n, a) if direction == 0 else pred(tour, pos, n, a)
        d_ab = dist(coords, a, b)
        for t in range(k):
            c = neigh[a, t]
            g1 = d_ab - dist(coords, a, c)
            if g1 <= GAIN_EPS:
                break
            d = succ(tour, pos, n, c) if direction == 0 else pred(tour, pos, n, c)
            if c == b or d == a:
                continue
            delta = g1 + dist(coords, c, d) - dist(coords, b, d)
            if delta > GAIN_EPS:
                # Remove (a,b),(c,d); add (a,c),(b,d): reverse the path b..c.
                if direction == 0:
                    jl = reverse(tour, pos, n, pos[b], pos[c], jour, jl)
                else:
                    jl = reverse(tour, pos, n, pos[c], pos[b], jour, jl)
                size = push(queue, inq, head, size, n, b)
                size = push(queue, inq, head, size, n, c)
                size = push(queue, inq, head, size, n, d)
                return delta, size, jl
    return 0.0, size, jl


@nb.njit(cache=True)
def try_or_opt(coords, tour, pos, neigh, n, a, queue, inq, head, size, jour, jl):
    """First improving Or-opt move from node a: a segment of 1-3 nodes that starts
    or ends at a moves next to a candidate neighbour of one of its ends.
    Returns (gain, size, jl); gain 0: none."""
    k = neigh.shape[1]
    for length in range(1, 4):
        if n < length + 3:
            break
        for side in range(2):
            pa = pos[a]
            if side == 0:
                s1 = a
                s2 = tour[(pa + length - 1) % n]
            else:
                s1 = tour[(pa - length + 1) % n]
                s2 = a
            ps1 = pos[s1]
            p = tour[(ps1 - 1) % n]
            nx = succ(tour, pos, n, s2)
            g0 = dist(coords, p, s1) + dist(coords, s2, nx) - dist(coords, p, nx)
            if g0 <= GAIN_EPS:
                continue
            for end in range(2):
                x = s1 if end == 0 else s2
                o = s2 if end == 0 else s1
                for t in range(k):
                    c = neigh[x, t]
                    dxc = dist(coords, x, c)
                    if dxc >= g0 - GAIN_EPS:
                        break
                    if (pos[c] - ps1) % n < length:
                        continue
                    for which in range(2):
                        if which == 0:
                            e1 = c
                            e2 = succ(tour, pos, n, c)
                            other = e2
                        else:
                            e1 = pred(tour, pos, n, c)
                            e2 = c
                            other = e1
                        if (pos[e1] - ps1) % n < length or (pos[e2] - ps1) % n < length:
                            continue
                        # x joins c; the segment's other end joins the edge's other end.
                        gain = g0 + dist(coords, e1, e2) - dxc - dist(coords, o, other)
                        if gain > GAIN_EPS:
                            # Forward insertion is e1 s1..s2 e2.
                            flip = not ((x == s1 and c == e1) or (x == s2 and c == e2))
                            jl = or_move(tour, pos, n, s1, s2, e1, e2, flip, jour, jl)
                            size = push(queue, inq, head, size, n, p)
                            size = push(queue, inq, head, size, n, nx)
                            size = push(queue, inq, head, size, n, s1)
                            size = push(queue, inq, head, size, n, s2)
                            size = push(queue, inq, head, size, n, e1)
                            size = push(queue, inq, head, size, n, e2)
                            return gain, size, jl
    return 0.0, size, jl


@nb.njit(cache=True)
def lk_chain(coords, tour, pos, neigh, n, t1, t2, t3, depth, jour, jl, added):
    """One variable-depth Lin-Kernighan chain from the broken edge (t1, t2).

    Each step is a 2-opt flip that keeps a valid tour and leaves the edge
    (t1, t4) to be broken by the next step: remove (t1, t2i), (t4, t3); add
    (t2i, t3), (t4, t1).
    The first t3 is given; later ones are chosen greedily by the LK rule
    (maximise d(t3, t4) - d(t2i, t3)) among candidates with positive partial
    gain. Edges added in the chain are never removed again (``added``, int64
    (depth, 2) scratch). The flips stay applied and journaled.
    Returns (best closed gain, journal length at the best step, last step used, jl).
    """
    g = dist(coords, t1, t2)
    best = 0.0
    best_jl = jl
    cur = t2
    steps = 0
    for step in range(depth):
        fwd = succ(tour, pos, n, t1) == cur
        if step > 0:
            t3 = -1
            best_val = -np.inf
            for t in range(neigh.shape[1]):
                c = neigh[cur, t]
                gc = g - dist(coords, cur, c)
                if gc <= GAIN_EPS:
                    break
                if c == t1:
                    continue
                d4 = pred(tour, pos, n, c) if fwd else succ(tour, pos, n, c)
                if d4 == cur or is_added(added, steps, c, d4):
                    continue
                val = dist(coords, c, d4) - dist(coords, cur, c)
                if val > best_val:
                    best_val = val
                    t3 = c
            if t3 < 0:
                break
        # With cur = succ(t1) the only t4 that keeps one cycle is pred(t3):
        # t1 [cur .. t4] t3 -> t1 [t4 .. cur] t3 (mirrored when cur = pred(t1)).
        t4 = pred(tour, pos, n, t3) if fwd else succ(tour, pos, n, t3)
        if t4 == cur or t4 == t1 or t3 == t1:
            break
        if fwd:
            jl = reverse(tour, pos, n, pos[cur], pos[t4], jour, jl)
        else:
            jl = reverse(tour, pos, n, pos[t4], pos[cur], jour, jl)
        g = g - dist(coords, cur, t3) + dist(coords, t3, t4)
        added[steps, 0] = cur
        added[steps, 1] = t3
        steps += 1
        closed = g - dist(coords, t4, t1)
        if closed > best + GAIN_EPS:
            best = closed
            best_jl = jl
        cur = t4
        if jl > jour.shape[0] - 4:
            break
    return best, best_jl, steps, jl


@nb.njit(cache=True)
def try_lk(coords, tour, pos, neigh, n, t1, queue, inq, head, size, jour, jl, depth,
            breadth, added):
    """LK move from t1: for both tour neighbours t2 and the first ``breadth``
    candidates t3, run a chain and keep the first with a positive closed gain,
    rolled back to its best step. Returns (gain, size, jl)."""
    if jour.shape[0] == 0 or n < 8:
        return 0.0, size, jl
    for direction in range(2):
        t2 = succ(tour, pos, n, t1) if direction == 0 else pred(tour, pos, n, t1)
        d12 = dist(coords, t1, t2)
        tried = 0
        for t in range(neigh.shape[1]):
            if tried >= breadth:
                break
            t3 = neigh[t2, t]
            if d12 - dist(coords, t2, t3) <= GAIN_EPS:
                break
            if t3 == t1:
                continue
            t4 = pred(tour, pos, n, t3) if direction == 0 else succ(tour, pos, n, t3)
            if t4 == t2 or t4 == t1:
                continue
            tried += 1
            jl0 = jl
            gain, best_jl, steps, jl = lk_chain(coords, tour, pos, neigh, n, t1, t2, t3,
                                                 depth, jour, jl, added)
            if gain > GAIN_EPS:
                # Roll back the steps after the best one.
                for e in range(jl - 1, best_jl - 1, -1):
                    reverse_exact(tour, pos, n, jour[e, 0], jour[e, 1], jour[:0], 0)
                jl = best_jl
                size = push(queue, inq, head, size, n, t1)
                size = push(queue, inq, head, size, n, t2)
                for s in range(steps):
                    size = push(queue, inq, head, size, n, added[s, 0])
                    size = push(queue, inq, head, size, n, added[s, 1])
                    x = added[s, 1]
                    size = push(queue, inq, head, size, n, succ(tour, pos, n, x))
                    size = push(queue, inq, head, size, n, pred(tour, pos, n, x))
                return gain, size, jl
            for e in range(jl - 1, jl0 - 1, -1):
                reverse_exact(tour, pos, n, jour[e, 0], jour[e, 1], jour[:0], 0)
            jl = jl0
    return 0.0, size, jl
