"""Numba kernels that solve batches of small TSP instances (sub-graphs of ~4..100 nodes).

All public kernels take a C-contiguous ``float64`` array of shape ``(m, s, 2)`` holding ``m``
independent sub-graphs of ``s`` points each and work on every sub-graph in parallel
(numba's ``prange`` over ``m``).  Tours are closed and use the array representation: row ``l`` of
the ``int32`` result of shape ``(m, s)`` is a permutation of ``0..s-1``; the edge from the last
entry back to the first is implied.

Kernels follow the conventions of :mod:`dttgf_core._kernels` (compiled on first call,
explicit RNG state; the cyclic reversal is the shared one of :mod:`dttgf_core._kernels.tour`).
Coordinates must be finite: NaN distances compare false everywhere, so the result is still a
permutation but not a meaningful tour.
"""

import numba as nb
import numpy as np

from dttgf_core._kernels import GAIN_EPS
from dttgf_core._kernels.rng import randint, seed_state
from dttgf_core._kernels.tour import no_journal, reverse

# Or-opt moves segments of 1.._OR_MAX consecutive nodes.
_OR_MAX = 3


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------


@nb.njit(cache=True)
def _dist_matrix(xy):
    """(s, 2) float64 -> (s, s) float64 Euclidean distance matrix."""
    s = xy.shape[0]
    d = np.empty((s, s), dtype=np.float64)
    for i in range(s):
        d[i, i] = 0.0
        for j in range(i + 1, s):
            dx = xy[i, 0] - xy[j, 0]
            dy = xy[i, 1] - xy[j, 1]
            v = np.sqrt(dx * dx + dy * dy)
            d[i, j] = v
            d[j, i] = v
    return d


@nb.njit(cache=True)
def _neighbour_lists(d):
    """(s, s) float64 -> (s, s-1) int32; row i lists the other nodes by increasing distance.

    Full lists rather than k-nearest: the gain-based early exit in the move search stops
    after a few entries anyway, and with full lists no improving 2-opt move is cut off by a
    list length.
    """
    s = d.shape[0]
    nbr = np.empty((s, max(s - 1, 0)), dtype=np.int32)
    for i in range(s):
        # mergesort is stable, so ties (duplicate points) are ordered by index, deterministically
        order = np.argsort(d[i], kind="mergesort")
        k = 0
        for j in order:
            if j != i:
                nbr[i, k] = j
                k += 1
    return nbr


@nb.njit(cache=True)
def _closed_length(d, tour):
    s = tour.shape[0]
    total = 0.0
    for k in range(s - 1):
        total += d[tour[k], tour[k + 1]]
    if s > 1:
        total += d[tour[s - 1], tour[0]]
    return total


@nb.njit(cache=True)
def _nearest_neighbour_tour(d, tour, pos):
    s = tour.shape[0]
    used = np.zeros(s, dtype=np.bool_)
    cur = 0
    used[0] = True
    tour[0] = 0
    pos[0] = 0
    for k in range(1, s):
        # start from an unused node so that NaN distances cannot leave best at -1
        best = 0
        while used[best]:
            best += 1
        best_d = d[cur, best]
        for j in range(best + 1, s):
            if not used[j] and d[cur, j] < best_d:
                best_d = d[cur, j]
                best = j
        used[best] = True
        tour[k] = best
        pos[best] = k
        cur = best


@nb.njit(cache=True)
def _local_search(d, nbr, tour, pos, active, queue, buf, seg):
    """2-opt + Or-opt local search driven by a queue of active nodes (don't-look bits).

    d: (s, s) f8; nbr: (s, s-1) i4 neighbour lists; tour, pos: (s,) i4 tour and its inverse;
    active: (s,) bool, nodes whose neighbourhood must be searched (cleared on return);
    queue, buf: (s,) i4 scratch; seg: (_OR_MAX,) i4 scratch.  Returns the number of moves made.

    For every dequeued node ``a`` the best improving move with ``a`` as an endpoint of a new
    edge is applied.  Candidate partners come from ``a``'s sorted neighbour list and the scan
    stops once the new edge at ``a`` is no shorter than what the move could save, which is
    where the speed comes from; endpoints of changed edges are re-queued.  The cut-off is exact
    for 2-opt (every improving move has an endpoint where the first gain is positive) but only
    a heuristic for Or-opt, which can miss insertions into long edges; measured, scanning all
    insertion points improved the tour per kick but cost ~10x the time, a bad trade against
    simply doing more kicks.
    """
    s = tour.shape[0]
    nnb = s - 1
    head = 0
    count = 0
    for k in range(s):
        v = tour[k]
        if active[v]:
            queue[count] = v
            count += 1
    tail = count % s
    moves = 0
    touched = np.empty(6, dtype=np.int64)
    none = no_journal()
    or_max = min(_OR_MAX, s - 3)

    while count > 0:
        a = queue[head]
        head += 1
        if head == s:
            head = 0
        count -= 1
        active[a] = False

        best = GAIN_EPS
        kind = 0  # 0 none, 1 2-opt, 2 or-opt
        m_dir = 0
        m_b = 0
        m_c = 0
        m_d = 0
        m_len = 0
        pa = pos[a]
        nxt_a = tour[pa + 1 if pa + 1 < s else 0]
        prv_a = tour[pa - 1 if pa > 0 else s - 1]

        # 2-opt: remove (a, b) and (c, e), add (a, c) and (b, e), where b and e are the
        # successors (direction 0) or predecessors (direction 1) of a and c.
        for direction in range(2):
            b = nxt_a if direction == 0 else prv_a
            d_ab = d[a, b]
            for k in range(nnb):
                c = nbr[a, k]
                g1 = d_ab - d[a, c]
                # not `<= GAIN_EPS`: a move whose gain is split evenly between its two endpoints
                # must still be found from one of them
                if g1 <= 0.0:
                    break
                pc = pos[c]
                if direction == 0:
                    e = tour[pc + 1 if pc + 1 < s else 0]
                else:
                    e = tour[pc - 1 if pc > 0 else s - 1]
                if c == b or e == a:
                    continue
                gain = g1 + d[c, e] - d[b, e]
                if gain > best:
                    best = gain
                    kind = 1
                    m_dir = direction
                    m_b = b
                    m_c = c
                    m_d = e

        # Or-opt: cut the segment a..z of `length` nodes (walking in `direction` from a) out
        # from between p and n, and reinsert it between adjacent nodes c, e with a next to c.
        for direction in range(2):
            step = 1 if direction == 0 else s - 1
            p = nxt_a if direction == 1 else prv_a
            for length in range(1, or_max + 1):
                z = tour[(pa + step * (length - 1)) % s]
                n = tour[(pa + step * length) % s]
                g1 = d[p, a] + d[z, n] - d[p, n]
                if g1 <= GAIN_EPS:
                    continue
                # in forward tour order the block runs first..last, between before and after
                if direction == 0:
                    first, last, before, after = a, z, p, n
                else:
                    first, last, before, after = z, a, n, p
                for k in range(nnb):
                    c = nbr[a, k]
                    d_ac = d[a, c]
                    if d_ac >= g1 - GAIN_EPS:
                        break
                    pc = pos[c]
                    off = (pc - pa + s) % s if direction == 0 else (pa - pc + s) % s
                    if off < length:
                        continue  # c inside the segment
                    for side in range(2):
                        # neighbours of c in the tour with the segment removed
                        if side == 0:
                            e = tour[pc + 1 if pc + 1 < s else 0]
                            if e == first:
                                e = after
                        else:
                            e = tour[pc - 1 if pc > 0 else s - 1]
                            if e == last:
                                e = before
                        if (c == p and e == n) or (c == n and e == p):
                            continue  # that is where the segment came from
                        gain = g1 + d[c, e] - d_ac - d[z, e]
                        if gain > best:
                            best = gain
                            kind = 2
                            m_dir = direction
                            m_b = side
                            m_c = c
                            m_d = e
                            m_len = length

        if kind == 0:
            continue
        moves += 1

        if kind == 1:
            if m_dir == 0:
                reverse(tour, pos, s, pos[m_b], pos[m_c], none, 0)
            else:
                reverse(tour, pos, s, pa, pos[m_d], none, 0)
            touched[0] = a
            touched[1] = m_b
            touched[2] = m_c
            touched[3] = m_d
            n_touched = 4
        else:
            step = 1 if m_dir == 0 else s - 1
            for k in range(m_len):
                seg[k] = tour[(pa + step * k) % s]
            z = seg[m_len - 1]
            if m_dir == 0:
                p = prv_a
                n = tour[(pa + m_len) % s]
                last = z
            else:
                p = nxt_a
                n = tour[(pa + step * m_len) % s]
                last = a
            # in forward order, side 0 puts the segment a..z right after c, side 1 puts z..a
            # right after e (e precedes c)
            u = m_c if m_b == 0 else m_d
            start = pos[last] + 1
            w = 0
            for k in range(s - m_len):
                v = tour[(start + k) % s]
                buf[w] = v
                w += 1
                if v == u:
                    if m_b == 0:
                        for q in range(m_len):
                            buf[w] = seg[q]
                            w += 1
                    else:
                        for q in range(m_len - 1, -1, -1):
                            buf[w] = seg[q]
                            w += 1
            for k in range(s):
                tour[k] = buf[k]
                pos[buf[k]] = k
            touched[0] = a
            touched[1] = z
            touched[2] = p
            touched[3] = n
            touched[4] = m_c
            touched[5] = m_d
            n_touched = 6

        for q in range(n_touched):
            v = touched[q]
            if not active[v]:
                active[v] = True
                queue[tail] = v
                tail += 1
                if tail == s:
                    tail = 0
                count += 1
    return moves


@nb.njit(cache=True)
def _double_bridge(tour, pos, active, buf, state):
    """Random double-bridge kick A B C D -> A C B D (needs s >= 4); marks the 8 endpoints.
    ``state``: int64 (3,) RNG state, advanced.

    Cut points are uniform over the whole tour: on s <= ~100 this beat kicks restricted to
    short nearby segments, which the Or-opt moves tend to undo.
    """
    s = tour.shape[0]
    # three distinct cut positions in 1..s-1
    p1 = 1 + randint(state, s - 1)
    p2 = 1 + randint(state, s - 2)
    if p2 >= p1:
        p2 += 1
    lo = min(p1, p2)
    hi = max(p1, p2)
    p3 = 1 + randint(state, s - 3)
    if p3 >= lo:
        p3 += 1
    if p3 >= hi:
        p3 += 1
    a = min(lo, p3)
    c = max(hi, p3)
    b = p1 + p2 + p3 - a - c
    for k in (0, a - 1, a, b - 1, b, c - 1, c, s - 1):
        active[tour[k]] = True
    w = 0
    for k in range(a):
        buf[w] = tour[k]
        w += 1
    for k in range(b, c):
        buf[w] = tour[k]
        w += 1
    for k in range(a, b):
        buf[w] = tour[k]
        w += 1
    for k in range(c, s):
        buf[w] = tour[k]
        w += 1
    for k in range(s):
        tour[k] = buf[k]
        pos[buf[k]] = k


@nb.njit(cache=True)
def _solve_one(xy, iterations, out, state):
    """Iterated local search on one sub-graph; xy (s, 2) f8, writes the tour to out (s,) i4.
    ``state``: int64 (3,) RNG state of this sub-graph, advanced."""
    s = xy.shape[0]
    if s <= 3:
        for k in range(s):
            out[k] = k
        return
    d = _dist_matrix(xy)
    nbr = _neighbour_lists(d)
    tour = np.empty(s, dtype=np.int32)
    pos = np.empty(s, dtype=np.int32)
    best = np.empty(s, dtype=np.int32)
    queue = np.empty(s, dtype=np.int32)
    buf = np.empty(s, dtype=np.int32)
    seg = np.empty(_OR_MAX, dtype=np.int32)
    active = np.ones(s, dtype=np.bool_)

    _nearest_neighbour_tour(d, tour, pos)
    _local_search(d, nbr, tour, pos, active, queue, buf, seg)
    best[:] = tour
    best_len = _closed_length(d, tour)

    for _ in range(iterations):
        _double_bridge(tour, pos, active, buf, state)
        _local_search(d, nbr, tour, pos, active, queue, buf, seg)
        cur = _closed_length(d, tour)
        # accepting ties lets the search drift across plateaus; comparing against the minimum
        # seen so far keeps the accumulated slack to a single GAIN_EPS
        if cur <= best_len + GAIN_EPS:
            best[:] = tour
            best_len = min(best_len, cur)
        else:
            tour[:] = best
            for k in range(s):
                pos[tour[k]] = k

    # Don't-look bits only re-examine nodes next to changed edges, so a move elsewhere can
    # become improving unnoticed; full passes until one finds nothing make the result a true
    # 2-opt local optimum.
    tour[:] = best
    for k in range(s):
        pos[tour[k]] = k
    while True:
        active[:] = True
        if _local_search(d, nbr, tour, pos, active, queue, buf, seg) == 0:
            break
    out[:] = tour


@nb.njit(cache=True)
def _insertion_one(xy, out):
    """Farthest insertion on one sub-graph; xy (s, 2) f8, writes the tour to out (s,) i4."""
    s = xy.shape[0]
    if s <= 3:
        for k in range(s):
            out[k] = k
        return
    d = _dist_matrix(xy)
    i0 = 0
    j0 = 1
    far = -1.0
    for i in range(s):
        for j in range(i + 1, s):
            if d[i, j] > far:
                far = d[i, j]
                i0 = i
                j0 = j
    in_tour = np.zeros(s, dtype=np.bool_)
    mind = np.empty(s, dtype=np.float64)
    for v in range(s):
        mind[v] = min(d[v, i0], d[v, j0])
    out[0] = i0
    out[1] = j0
    in_tour[i0] = True
    in_tour[j0] = True
    n = 2
    while n < s:
        # start from a node not yet in the tour so that NaN distances cannot leave v at -1
        v = 0
        while in_tour[v]:
            v += 1
        vd = mind[v]
        for u in range(v + 1, s):
            if not in_tour[u] and mind[u] > vd:
                vd = mind[u]
                v = u
        at = 0
        cost = np.inf
        for k in range(n):
            a = out[k]
            b = out[k + 1] if k + 1 < n else out[0]
            c = d[a, v] + d[v, b] - d[a, b]
            if c < cost:
                cost = c
                at = k
        for k in range(n, at + 1, -1):
            out[k] = out[k - 1]
        out[at + 1] = v
        n += 1
        in_tour[v] = True
        for u in range(s):
            if d[v, u] < mind[u]:
                mind[u] = d[v, u]


# --------------------------------------------------------------------------------------------
# public kernels
# --------------------------------------------------------------------------------------------


@nb.njit(parallel=True, cache=True)
def heuristic_batch(coords, iterations, seed):
    """Near-optimal closed tours for a batch of small instances by iterated local search.

    coords: (m, s, 2) float64, C-contiguous.  iterations: int64 number of double-bridge kicks
    per sub-graph (each followed by 2-opt + Or-opt local search; the ``heuristic``
    sub-solver's ``DEFAULT_ITERATIONS`` is its default, negative means 0).  seed: int64.
    Returns (m, s) int32; each row is a permutation of 0..s-1.  For s <= 3 rows are 0..s-1.

    The result depends only on (coords, iterations, seed), not on the thread count: every
    sub-graph draws from its own RNG state, stream ``index`` of ``seed``.
    """
    m = coords.shape[0]
    s = coords.shape[1]
    if coords.shape[2] != 2:
        raise ValueError("coords must have shape (m, s, 2)")
    tours = np.empty((m, s), dtype=np.int32)
    for g in nb.prange(m):
        _solve_one(coords[g], iterations, tours[g], seed_state(seed, g))
    return tours


@nb.njit(parallel=True, cache=True)
def insertion_batch(coords):
    """Farthest-insertion tours; deterministic, no RNG.

    coords: (m, s, 2) float64, C-contiguous.  Returns (m, s) int32 permutations of 0..s-1.
    Starts from the farthest-apart pair, then repeatedly inserts the node farthest from the
    partial tour at its cheapest position (ties broken by lowest index).
    """
    m = coords.shape[0]
    s = coords.shape[1]
    if coords.shape[2] != 2:
        raise ValueError("coords must have shape (m, s, 2)")
    tours = np.empty((m, s), dtype=np.int32)
    for g in nb.prange(m):
        _insertion_one(coords[g], tours[g])
    return tours


@nb.njit(parallel=True, cache=True)
def tour_length_batch(coords, tours):
    """Closed-tour lengths.

    coords: (m, s, 2) float64, C-contiguous; tours: (m, s) int32 or int64, C-contiguous.
    Returns (m,) float64.
    """
    m = coords.shape[0]
    s = coords.shape[1]
    if tours.shape[0] != m or tours.shape[1] != s:
        raise ValueError("tours must have shape (m, s) matching coords")
    out = np.zeros(m, dtype=np.float64)
    for g in nb.prange(m):
        total = 0.0
        for k in range(s):
            a = tours[g, k]
            b = tours[g, k + 1] if k + 1 < s else tours[g, 0]
            dx = coords[g, a, 0] - coords[g, b, 0]
            dy = coords[g, a, 1] - coords[g, b, 1]
            total += np.sqrt(dx * dx + dy * dy)
        out[g] = total
    return out
