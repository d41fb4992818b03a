"""Numba kernels of the decoders (private; wrapped in the decoder modules).

Tours are int32 arrays of node ids with a position index ``pos`` (pos[tour[i]] = i).
Every kernel seeds numba's RNG from an explicit ``seed`` argument.
"""

from __future__ import annotations

import numba as nb
import numpy as np

EPS = 1e-12


@nb.njit(cache=True, inline="always")
def _dist(coords, a, b):
    dx = coords[a, 0] - coords[b, 0]
    dy = coords[a, 1] - coords[b, 1]
    return np.sqrt(dx * dx + dy * dy)


@nb.njit(cache=True, inline="always")
def _sn(tour, pos, n, x):
    """Successor of node x (a branch, not ``%``: numba's modulo is a division)."""
    p = pos[x] + 1
    return tour[p if p < n else 0]


@nb.njit(cache=True, inline="always")
def _pn(tour, pos, n, x):
    """Predecessor of node x."""
    p = pos[x] - 1
    return tour[p if p >= 0 else n - 1]


@nb.njit(cache=True)
def tour_length(coords, tour):
    """Closed length of int32 (n,) ``tour`` over float64 (n, 2) ``coords``."""
    n = tour.shape[0]
    total = 0.0
    for i in range(n):
        total += _dist(coords, tour[i], tour[(i + 1) % n])
    return total


# ---------------------------------------------------------------- spatial grid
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
                        d = _dist(coords, x, j)
                        if d < best_d:
                            best_d = d
                            best = j
                if step == 0:
                    break
                xx += step
    return best


# ------------------------------------------------------------ construction
@nb.njit(cache=True)
def sample_tour(coords, indptr, indices, slot_p, start_node, g, seed):
    """The sampling decoder: walk the heatmap, next node drawn with probability ∝ P.

    From the current node, draw among its unvisited heatmap neighbours with
    P > 0; when there is none, jump to the nearest unvisited node (grid search).
    Args:
        coords: float64 (n, 2) on [0, 1]^2; indptr/indices int32 CSR of the heatmap;
        slot_p: float64 (2m,) P per CSR slot; g: grid side.
    Returns int32 (n,) tour starting at ``start_node``.
    """
    np.random.seed(seed)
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
        for t in range(indptr[cur], indptr[cur + 1]):
            if not visited[indices[t]]:
                total += slot_p[t]
        nxt = -1
        if total > 0.0:
            r = np.random.random() * total
            acc = 0.0
            for t in range(indptr[cur], indptr[cur + 1]):
                j = indices[t]
                if not visited[j] and slot_p[t] > 0.0:
                    acc += slot_p[t]
                    nxt = j
                    if acc >= r:
                        break
        if nxt < 0:
            nxt = grid_nearest(coords, g, gs, gn, galive, cur)
        cur = nxt
    return tour


@nb.njit(cache=True)
def _find(parent, x):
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
        ra = _find(parent, a)
        rb = _find(parent, b)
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


# ------------------------------------------------------------ local search
# Every tour change is a sequence of reversals of cyclic position ranges. The
# iterated local search logs them in a journal (int64 (cap, 2)) so that a
# rejected kick is undone by replaying them backwards: a reversal is its own
# inverse. A journal with zero rows disables logging.


@nb.njit(cache=True)
def _rev_exact(tour, pos, n, i, j, jour, jl):
    """Reverse exactly the cyclic position range i..j (inclusive); log it. Returns jl."""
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
def _reverse(tour, pos, n, i, j, jour, jl):
    """Reverse the cyclic range i..j or, if shorter, its complement (the same cycle
    read backwards), so one 2-opt move costs at most n/2 swaps. Returns jl."""
    inner = (j - i) % n + 1
    if 2 * inner > n:
        i, j = (j + 1) % n, (i - 1) % n
    return _rev_exact(tour, pos, n, i, j, jour, jl)


@nb.njit(cache=True)
def _undo(tour, pos, n, jour, jl, ubuf, jl0=0):
    """Replay the journal backwards from row jl - 1 to row jl0, restoring the
    tour as it was before row jl0.

    Rows (i, j) with i >= 0 are reversals; rows (-(base + 1), m) are rewrites
    of m positions from ``base`` whose old contents sit on the ``ubuf`` stack.
    """
    none = np.empty((0, 2), dtype=np.int64)
    ul = ubuf[0]
    for t in range(jl - 1, jl0 - 1, -1):
        if jour[t, 0] >= 0:
            _rev_exact(tour, pos, n, jour[t, 0], jour[t, 1], none, 0)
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


@nb.njit(cache=True)
def _or_move(tour, pos, n, s1, s2, e1, e2, flip, jour, jl):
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
            jl = _rev_exact(tour, pos, n, ps1, ps2, jour, jl)
        jl = _rev_exact(tour, pos, n, gi, gj, jour, jl)
        jl = _rev_exact(tour, pos, n, ps1, gj, jour, jl)
    else:
        # [R][S] -> [S'][R].
        ri = pos[e2]
        rj = pos[p]
        jl = _rev_exact(tour, pos, n, ri, rj, jour, jl)
        if not flip:
            jl = _rev_exact(tour, pos, n, ps1, ps2, jour, jl)
        jl = _rev_exact(tour, pos, n, ri, ps2, jour, jl)
    return jl


@nb.njit(cache=True, inline="always")
def _push(queue, inq, head, size, n, x):
    """Re-activate node x (clear its don't-look bit). Returns the new queue size."""
    if not inq[x]:
        inq[x] = True
        queue[(head + size) % n] = x
        size += 1
    return size


@nb.njit(cache=True)
def _try_two_opt(coords, tour, pos, neigh, n, a, queue, inq, head, size, jour, jl):
    """First improving 2-opt move at node a. Returns (gain, size, jl); gain 0: none."""
    k = neigh.shape[1]
    for direction in range(2):
        b = _sn(tour, pos, n, a) if direction == 0 else _pn(tour, pos, n, a)
        d_ab = _dist(coords, a, b)
        for t in range(k):
            c = neigh[a, t]
            g1 = d_ab - _dist(coords, a, c)
            if g1 <= EPS:
                break
            d = _sn(tour, pos, n, c) if direction == 0 else _pn(tour, pos, n, c)
            if c == b or d == a:
                continue
            delta = g1 + _dist(coords, c, d) - _dist(coords, b, d)
            if delta > EPS:
                # Remove (a,b),(c,d); add (a,c),(b,d): reverse the path b..c.
                if direction == 0:
                    jl = _reverse(tour, pos, n, pos[b], pos[c], jour, jl)
                else:
                    jl = _reverse(tour, pos, n, pos[c], pos[b], jour, jl)
                size = _push(queue, inq, head, size, n, b)
                size = _push(queue, inq, head, size, n, c)
                size = _push(queue, inq, head, size, n, d)
                return delta, size, jl
    return 0.0, size, jl


@nb.njit(cache=True)
def _try_or_opt(coords, tour, pos, neigh, n, a, queue, inq, head, size, jour, jl):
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
            nx = _sn(tour, pos, n, s2)
            g0 = _dist(coords, p, s1) + _dist(coords, s2, nx) - _dist(coords, p, nx)
            if g0 <= EPS:
                continue
            for end in range(2):
                x = s1 if end == 0 else s2
                o = s2 if end == 0 else s1
                for t in range(k):
                    c = neigh[x, t]
                    dxc = _dist(coords, x, c)
                    if dxc >= g0 - EPS:
                        break
                    if (pos[c] - ps1) % n < length:
                        continue
                    for which in range(2):
                        if which == 0:
                            e1 = c
                            e2 = _sn(tour, pos, n, c)
                            other = e2
                        else:
                            e1 = _pn(tour, pos, n, c)
                            e2 = c
                            other = e1
                        if (pos[e1] - ps1) % n < length or (pos[e2] - ps1) % n < length:
                            continue
                        # x joins c; the segment's other end joins the edge's other end.
                        gain = g0 + _dist(coords, e1, e2) - dxc - _dist(coords, o, other)
                        if gain > EPS:
                            # Forward insertion is e1 s1..s2 e2.
                            flip = not ((x == s1 and c == e1) or (x == s2 and c == e2))
                            jl = _or_move(tour, pos, n, s1, s2, e1, e2, flip, jour, jl)
                            size = _push(queue, inq, head, size, n, p)
                            size = _push(queue, inq, head, size, n, nx)
                            size = _push(queue, inq, head, size, n, s1)
                            size = _push(queue, inq, head, size, n, s2)
                            size = _push(queue, inq, head, size, n, e1)
                            size = _push(queue, inq, head, size, n, e2)
                            return gain, size, jl
    return 0.0, size, jl


@nb.njit(cache=True)
def _lk_chain(coords, tour, pos, neigh, n, t1, t2, t3, depth, jour, jl, added):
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
    g = _dist(coords, t1, t2)
    best = 0.0
    best_jl = jl
    cur = t2
    steps = 0
    for step in range(depth):
        fwd = _sn(tour, pos, n, t1) == cur
        if step > 0:
            t3 = -1
            best_val = -np.inf
            for t in range(neigh.shape[1]):
                c = neigh[cur, t]
                gc = g - _dist(coords, cur, c)
                if gc <= EPS:
                    break
                if c == t1:
                    continue
                d4 = _pn(tour, pos, n, c) if fwd else _sn(tour, pos, n, c)
                if d4 == cur or _is_added(added, steps, c, d4):
                    continue
                val = _dist(coords, c, d4) - _dist(coords, cur, c)
                if val > best_val:
                    best_val = val
                    t3 = c
            if t3 < 0:
                break
        # With cur = succ(t1) the only t4 that keeps one cycle is pred(t3):
        # t1 [cur .. t4] t3 -> t1 [t4 .. cur] t3 (mirrored when cur = pred(t1)).
        t4 = _pn(tour, pos, n, t3) if fwd else _sn(tour, pos, n, t3)
        if t4 == cur or t4 == t1 or t3 == t1:
            break
        if fwd:
            jl = _reverse(tour, pos, n, pos[cur], pos[t4], jour, jl)
        else:
            jl = _reverse(tour, pos, n, pos[t4], pos[cur], jour, jl)
        g = g - _dist(coords, cur, t3) + _dist(coords, t3, t4)
        added[steps, 0] = cur
        added[steps, 1] = t3
        steps += 1
        closed = g - _dist(coords, t4, t1)
        if closed > best + EPS:
            best = closed
            best_jl = jl
        cur = t4
        if jl > jour.shape[0] - 4:
            break
    return best, best_jl, steps, jl


@nb.njit(cache=True, inline="always")
def _is_added(added, steps, a, b):
    for s in range(steps):
        if (added[s, 0] == a and added[s, 1] == b) or (added[s, 0] == b and added[s, 1] == a):
            return True
    return False


@nb.njit(cache=True)
def _try_lk(coords, tour, pos, neigh, n, t1, queue, inq, head, size, jour, jl, depth,
            breadth, added):
    """LK move from t1: for both tour neighbours t2 and the first ``breadth``
    candidates t3, run a chain and keep the first with a positive closed gain,
    rolled back to its best step. Returns (gain, size, jl)."""
    if jour.shape[0] == 0 or n < 8:
        return 0.0, size, jl
    for direction in range(2):
        t2 = _sn(tour, pos, n, t1) if direction == 0 else _pn(tour, pos, n, t1)
        d12 = _dist(coords, t1, t2)
        tried = 0
        for t in range(neigh.shape[1]):
            if tried >= breadth:
                break
            t3 = neigh[t2, t]
            if d12 - _dist(coords, t2, t3) <= EPS:
                break
            if t3 == t1:
                continue
            t4 = _pn(tour, pos, n, t3) if direction == 0 else _sn(tour, pos, n, t3)
            if t4 == t2 or t4 == t1:
                continue
            tried += 1
            jl0 = jl
            gain, best_jl, steps, jl = _lk_chain(coords, tour, pos, neigh, n, t1, t2, t3,
                                                 depth, jour, jl, added)
            if gain > EPS:
                # Roll back the steps after the best one.
                for e in range(jl - 1, best_jl - 1, -1):
                    _rev_exact(tour, pos, n, jour[e, 0], jour[e, 1], jour[:0], 0)
                jl = best_jl
                size = _push(queue, inq, head, size, n, t1)
                size = _push(queue, inq, head, size, n, t2)
                for s in range(steps):
                    size = _push(queue, inq, head, size, n, added[s, 0])
                    size = _push(queue, inq, head, size, n, added[s, 1])
                    x = added[s, 1]
                    size = _push(queue, inq, head, size, n, _sn(tour, pos, n, x))
                    size = _push(queue, inq, head, size, n, _pn(tour, pos, n, x))
                return gain, size, jl
            for e in range(jl - 1, jl0 - 1, -1):
                _rev_exact(tour, pos, n, jour[e, 0], jour[e, 1], jour[:0], 0)
            jl = jl0
    return 0.0, size, jl


# ------------------------------------------------------- sequential k-opt moves
# LKH's basis move: a sequential k-opt move (k <= 6) searched depth-first over
# the candidate lists with the positive-gain rule and checked for feasibility
# only when it closes, so moves whose intermediate 2-opt steps would not be
# tours (which LK chains of flips cannot reach) are found too. A found move is
# applied by rewriting every segment but the longest, and journaled as a
# rewrite whose old contents go to ``ubuf`` (int32; ubuf[0] holds the fill).


@nb.njit(cache=True)
def _kopt_walk(tour, pos, n, t, k, slot, at_slot, key, seg_r, seg_fwd):
    """Reconnect the k removed edges (t[2i], t[2i+1]) by the added edges
    (t[2i+1], t[2i+2 mod 2k]) on paper. Fills seg_r / seg_fwd with the
    segments in the order the new cycle visits them (segment r runs forward
    from the succ-end of the r-th removed edge in tour order to the pred-end
    of the next). Returns the number of segments on the cycle through t[0]:
    the move is a tour iff that is k. All 2k nodes must be distinct.
    """
    for i in range(k):
        a = t[2 * i]
        b = t[2 * i + 1]
        key[i] = pos[a] if _sn(tour, pos, n, a) == b else pos[b]
    # Rank the removed edges by position (insertion sort: k <= 6).
    for i in range(k):
        seg_r[i] = i
    for i in range(1, k):
        j = i
        while j > 0 and key[seg_r[j - 1]] > key[seg_r[j]]:
            tmp = seg_r[j - 1]
            seg_r[j - 1] = seg_r[j]
            seg_r[j] = tmp
            j -= 1
    for r in range(k):
        i = seg_r[r]
        a = t[2 * i]
        if key[i] == pos[a]:
            pe, se = 2 * i, 2 * i + 1
        else:
            pe, se = 2 * i + 1, 2 * i
        slot[se] = 2 * r
        slot[pe] = 2 * ((r - 1 + k) % k) + 1
    for ti in range(2 * k):
        at_slot[slot[ti]] = ti
    s = slot[0]
    start = s
    cnt = 0
    while cnt <= k:
        seg_r[cnt] = s >> 1
        seg_fwd[cnt] = 1 - (s & 1)
        cnt += 1
        ti = at_slot[s ^ 1]
        tj = (ti + 1) % (2 * k) if ti & 1 else (ti - 1) % (2 * k)
        s = slot[tj]
        if s == start:
            break
    return cnt


@nb.njit(cache=True)
def _kopt_apply(tour, pos, n, t, k, at_slot, seg_r, seg_fwd, ps, pe, jour, jl, ubuf):
    """Apply the feasible move of the last ``_kopt_walk``. Returns jl, or -1 when
    ``ubuf`` lacks room to journal it (then nothing is changed)."""
    best = 0
    best_len = -1
    for j in range(k):
        r = seg_r[j]
        ps[r] = pos[t[at_slot[2 * r]]]
        pe[r] = pos[t[at_slot[2 * r + 1]]]
        ln = (pe[r] - ps[r]) % n + 1
        if ln > best_len:
            best_len = ln
            best = j
    m = n - best_len
    ul = ubuf[0] if jour.shape[0] > 0 else 0
    if 1 + ul + m > ubuf.shape[0]:
        return -1
    fixed = seg_r[best]
    # Read the cycle so that the longest segment runs forward and stays put;
    # the others fill the complement of its positions in cycle order.
    rev = seg_fwd[best] == 0
    base = (pe[fixed] + 1) % n
    q0 = base
    for q in range(m):
        ubuf[1 + ul + q] = tour[q0]
        q0 += 1
        if q0 == n:
            q0 = 0
    p = base
    for step in range(1, k):
        j = (best - step) % k if rev else (best + step) % k
        r = seg_r[j]
        fwd = seg_fwd[j] == 1
        if rev:
            fwd = not fwd
        ln = (pe[r] - ps[r]) % n + 1
        # Offsets into the saved copy, which starts at position base.
        src = ((ps[r] if fwd else pe[r]) - base) % n
        for _ in range(ln):
            node = ubuf[1 + ul + src]
            tour[p] = node
            pos[node] = p
            p += 1
            if p == n:
                p = 0
            if fwd:
                src += 1
            else:
                src -= 1
    if jour.shape[0] > 0:
        jour[jl, 0] = -(base + 1)
        jour[jl, 1] = m
        jl += 1
        ubuf[0] = ul + m
    return jl


@nb.njit(cache=True)
def _kopt_dfs(coords, tour, pos, neigh, n, t1, t2, g0, depth, scratch, gbuf, tabu, ntabu,
              want_best):
    """Depth-first search for a sequential k-opt move (k <= depth) that removes
    (t1, t2) first, with ``g0`` the gain already banked before it.

    Level i removes (t[2i], t[2i+1]) with t[2i] a candidate of t[2i-1] under a
    positive partial gain, both tour neighbours of t[2i] tried as t[2i+1]; each
    level also tries to close with (t[2i+1], t1). The 2k nodes of a move are
    distinct and no removed edge is one of the ``ntabu`` rows of ``tabu``.
    Returns (1, gain, k) for the first improving move, else with ``want_best``
    (2, G, depth) for the feasible depth-k move of largest partial gain G
    before closing (LKH's basis for the next step), else (0, 0, 0); the move
    is left in scratch[0].
    """
    kc = neigh.shape[1]
    t = scratch[0]
    idx = scratch[1]
    slot = scratch[2]
    at_slot = scratch[3]
    key = scratch[4]
    seg_r = scratch[5]
    seg_fwd = scratch[6]
    best_t = scratch[9]
    g = gbuf[0]
    g1s = gbuf[1]
    t[0] = t1
    t[1] = t2
    g[0] = g0
    t1n = _sn(tour, pos, n, t1)
    t1p = _pn(tour, pos, n, t1)
    best_g = -1.0
    lev = 1
    idx[1] = 0
    while lev >= 1:
        if idx[lev] >= 2 * kc:
            lev -= 1
            continue
        c = idx[lev] >> 1
        x = idx[lev] & 1
        idx[lev] += 1
        a = t[2 * lev - 1]
        t3 = neigh[a, c]
        if x == 0:
            # Both t4 choices share t3's checks and partial gain.
            g1 = g[lev - 1] - _dist(coords, a, t3)
            if g1 <= EPS:
                idx[lev] = 2 * kc
                continue
            if t3 == _sn(tour, pos, n, a) or t3 == _pn(tour, pos, n, a):
                idx[lev] += 1
                continue
            g1s[lev] = g1
        else:
            g1 = g1s[lev]
        t4 = _sn(tour, pos, n, t3) if x == 0 else _pn(tour, pos, n, t3)
        dup = False
        for q in range(2 * lev):
            if t[q] == t3 or t[q] == t4:
                dup = True
                break
        if dup or (ntabu > 0 and _is_added(tabu, ntabu, t3, t4)):
            continue
        t[2 * lev] = t3
        t[2 * lev + 1] = t4
        g[lev] = g1 + _dist(coords, t3, t4)
        kk = lev + 1
        if t4 != t1n and t4 != t1p:
            gain = g[lev] - _dist(coords, t4, t1)
            if gain > EPS:
                if _kopt_walk(tour, pos, n, t, kk, slot, at_slot, key, seg_r, seg_fwd) == kk:
                    return 1, gain, kk
            elif (want_best and kk == depth and g[lev] > best_g
                  and _kopt_walk(tour, pos, n, t, kk, slot, at_slot, key, seg_r,
                                 seg_fwd) == kk):
                best_g = g[lev]
                for q in range(2 * kk):
                    best_t[q] = t[q]
        if kk < depth:
            lev += 1
            idx[lev] = 0
    if best_g > 0.0:
        for q in range(2 * depth):
            t[q] = best_t[q]
        return 2, best_g, depth
    return 0, 0.0, 0


@nb.njit(cache=True)
def _try_kopt(coords, tour, pos, neigh, n, t1, depth, queue, inq, head, size, jour, jl,
              ubuf, scratch, gbuf, tabu, touch, chain):
    """First improving move from t1 made of up to 1 + ``chain`` sequential
    k-opt steps (k <= depth), as LKH's Lin-Kernighan loop: when no step
    closes with a gain, the best non-gainful one is applied and the search
    goes on from its last node, never removing an edge an earlier step added;
    a chain that ends without a gain is undone. Chains need a journal.

    ``scratch``: int64 (10, 2 * depth + 2); ``gbuf``: float64 (2, depth + 1);
    ``tabu``: int64 (chain * depth + 1, 2); ``touch``: int64 ((chain + 1) * 2 * depth,).
    Returns (gain, size, jl).
    """
    if n < 8:
        return 0.0, size, jl
    t = scratch[0]
    slot = scratch[2]
    at_slot = scratch[3]
    key = scratch[4]
    seg_r = scratch[5]
    seg_fwd = scratch[6]
    ps = scratch[7]
    pe = scratch[8]
    can_chain = chain > 0 and jour.shape[0] > 0
    for direction in range(2):
        t2 = _sn(tour, pos, n, t1) if direction == 0 else _pn(tour, pos, n, t1)
        g0 = _dist(coords, t1, t2)
        jl0 = jl
        ntabu = 0
        ntouch = 0
        steps = 0
        while True:
            status, val, kk = _kopt_dfs(coords, tour, pos, neigh, n, t1, t2, g0, depth,
                                        scratch, gbuf, tabu, ntabu,
                                        can_chain and steps < chain)
            if status == 0:
                break
            _kopt_walk(tour, pos, n, t, kk, slot, at_slot, key, seg_r, seg_fwd)
            jl2 = _kopt_apply(tour, pos, n, t, kk, at_slot, seg_r, seg_fwd, ps, pe, jour, jl,
                              ubuf)
            if jl2 < 0:
                break
            jl = jl2
            for q in range(2 * kk):
                touch[ntouch] = t[q]
                ntouch += 1
            if status == 1:
                for q in range(ntouch):
                    size = _push(queue, inq, head, size, n, touch[q])
                return val, size, jl
            # The step's added edges, but not the closing (t2k, t1) that the
            # next step removes first, stay in the tour from now on.
            for i in range(kk - 1):
                tabu[ntabu, 0] = t[2 * i + 1]
                tabu[ntabu, 1] = t[2 * i + 2]
                ntabu += 1
            t2 = t[2 * kk - 1]
            g0 = val
            steps += 1
        if jl > jl0:
            _undo(tour, pos, n, jour, jl, ubuf, jl0)
            jl = jl0
    return 0.0, size, jl


@nb.njit(cache=True)
def _local_search(coords, tour, pos, neigh, queue, inq, head, size, or_opt, max_moves,
                  sweep, jour, jl, ubuf, lk_depth=0, lk_breadth=0, kopt=0, chain=0):
    """Process the queue of active nodes until it empties.

    A node stays at the head while it keeps improving; then its don't-look bit
    is set. With ``sweep``, an emptied queue is refilled with every node until
    a whole sweep finds nothing: don't-look bits alone can miss a move whose
    gain shows only at a sleeping node. Stops early after ``max_moves`` moves
    (-1: no cap) or when the journal is nearly full.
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
        g, size, jl = _try_two_opt(coords, tour, pos, neigh, n, a, queue, inq, head, size,
                                   jour, jl)
        if g == 0.0 and or_opt:
            g, size, jl = _try_or_opt(coords, tour, pos, neigh, n, a, queue, inq, head,
                                      size, jour, jl)
        if g == 0.0 and kopt >= 3:
            g, size, jl = _try_kopt(coords, tour, pos, neigh, n, a, kopt, queue, inq, head,
                                    size, jour, jl, ubuf, scratch, gscr, tabu, touch, chain)
        if g == 0.0 and lk_depth > 1:
            g, size, jl = _try_lk(coords, tour, pos, neigh, n, a, queue, inq, head, size,
                                  jour, jl, lk_depth, lk_breadth, added)
        if g > 0.0:
            moves += 1
            since_sweep += 1
            gain += g
        else:
            head = (head + 1) % n
            size -= 1
            inq[a] = False
    return moves, gain, head, size, jl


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
    n = tour.shape[0]
    if n < 4:
        return 0
    pos = np.empty(n, dtype=np.int64)
    for i in range(n):
        pos[tour[i]] = i
    queue = np.empty(n, dtype=np.int64)
    inq = np.ones(n, dtype=np.bool_)
    for i in range(n):
        queue[i] = tour[i]
    none = np.empty((0, 2), dtype=np.int64)
    ubuf = np.zeros(n + 1 if kopt >= 3 else 1, dtype=np.int32)
    moves, _, _, _, _ = _local_search(coords, tour, pos, neigh, queue, inq, 0, n, or_opt,
                                      max_moves, True, none, 0, ubuf, 0, 0, kopt)
    return moves


@nb.njit(cache=True, nogil=True)
def ils(coords, tour, best, best_len, neigh, kicks, seed, window, or_opt, jour, lk_depth,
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
        seed: RNG seed; window: kick span in positions; jour: int64 (cap, 2);
        lk_depth / lk_breadth: LK chain depth (< 2: no LK) and first-level breadth;
        accept: worsening accepted per kick, in length units; kopt: sequential
        k-opt depth (< 3: none); ubuf: int32 (>= n + 1,) rewrite journal stack;
        chain: further k-opt steps after a non-gainful one (LKH-style).
    Returns (current length, best length, improving kicks).
    """
    n = tour.shape[0]
    np.random.seed(seed)
    pos = np.empty(n, dtype=np.int64)
    for i in range(n):
        pos[tour[i]] = i
    queue = np.empty(n, dtype=np.int64)
    inq = np.zeros(n, dtype=np.bool_)
    cur = tour_length(coords, tour)
    third = max(1, min(window, n - 2) // 3)
    better = 0
    for _ in range(kicks):
        # Double bridge: x [B][C][D] y -> x [D][C][B] y with B, C, D of 1..window/3
        # nodes each. It is a non-sequential 4-opt move, which 2-opt, Or-opt and
        # sequential 3-opt cannot undo in one step (a swap of two adjacent
        # segments only changes 3 edges and was undone 90% of the time).
        i = np.random.randint(n)
        l1 = 1 + np.random.randint(third)
        l2 = 1 + np.random.randint(third)
        l3 = 1 + np.random.randint(third)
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
        delta = (_dist(coords, x, d1) + _dist(coords, d2, c1) + _dist(coords, c2, b1)
                 + _dist(coords, b2, y) - _dist(coords, x, b1) - _dist(coords, b2, c1)
                 - _dist(coords, c2, d1) - _dist(coords, d2, y))
        jl = 0
        ubuf[0] = 0
        p1 = (i + 1) % n
        pe = (i + l1 + l2 + l3) % n
        # Reverse the whole window, then each block back: D C B in order.
        jl = _rev_exact(tour, pos, n, p1, pe, jour, jl)
        jl = _rev_exact(tour, pos, n, p1, (i + l3) % n, jour, jl)
        jl = _rev_exact(tour, pos, n, (i + l3 + 1) % n, (i + l3 + l2) % n, jour, jl)
        jl = _rev_exact(tour, pos, n, (i + l3 + l2 + 1) % n, pe, jour, jl)
        head = 0
        size = 0
        size = _push(queue, inq, head, size, n, b1)
        size = _push(queue, inq, head, size, n, b2)
        size = _push(queue, inq, head, size, n, c1)
        size = _push(queue, inq, head, size, n, c2)
        size = _push(queue, inq, head, size, n, d1)
        size = _push(queue, inq, head, size, n, d2)
        size = _push(queue, inq, head, size, n, x)
        size = _push(queue, inq, head, size, n, y)
        _, gain, head, size, jl = _local_search(coords, tour, pos, neigh, queue, inq, head,
                                                size, or_opt, -1, False, jour, jl, ubuf,
                                                lk_depth, lk_breadth, kopt, chain)
        for t in range(size):
            inq[queue[(head + t) % n]] = False
        new = cur + delta - gain
        if new <= cur + accept + 1e-10:
            cur = new
            if cur < best_len - 1e-10:
                # Exact length: the incremental sum drifts over millions of kicks.
                cur = tour_length(coords, tour)
                if cur < best_len - 1e-10:
                    best_len = cur
                    best[:] = tour
                    better += 1
        else:
            _undo(tour, pos, n, jour, jl, ubuf)
    return tour_length(coords, tour), best_len, better


@nb.njit(cache=True)
def heatmap_candidates(coords, indptr, indices, slot_p, knn, k):
    """Per-node candidate lists: the top-k heatmap neighbours by P, topped up
    from the k-nearest list, then sorted nearest first (the local searches
    prune on distance order).

    Args: indptr/indices int32 CSR, slot_p float64 (2m,), knn int32 (n, k0).
    Returns int32 (n, k') with k' = min(k, n - 1).
    """
    n = coords.shape[0]
    kk = min(k, n - 1)
    out = np.empty((n, kk), dtype=np.int32)
    dist = np.empty(kk)
    for i in range(n):
        lo = indptr[i]
        hi = indptr[i + 1]
        order = np.argsort(-slot_p[lo:hi])
        cnt = 0
        for t in order:
            if cnt >= kk or slot_p[lo + t] <= 0.0:
                break
            out[i, cnt] = indices[lo + t]
            cnt += 1
        for t in range(knn.shape[1]):
            if cnt >= kk:
                break
            j = knn[i, t]
            dup = False
            for s in range(cnt):
                if out[i, s] == j:
                    dup = True
                    break
            if not dup:
                out[i, cnt] = j
                cnt += 1
        for s in range(cnt):
            dist[s] = _dist(coords, i, out[i, s])
        idx = np.argsort(dist[:cnt])
        row = out[i, :cnt].copy()
        for s in range(cnt):
            out[i, s] = row[idx[s]]
    return out


# ------------------------------------------------------ alpha-nearness (LKH)
# Candidates ranked by alpha-nearness (Helsgaun 2000): alpha(i, j) is how much
# the minimum 1-tree grows when it is forced to contain (i, j), computed on
# node-penalised weights d + pi_i + pi_j after a Held-Karp subgradient ascent.
# Everything runs on a sparse pool of edges (Delaunay and k-nearest), whose
# minimum spanning tree is the Euclidean one because that lies in the Delaunay
# graph.


@nb.njit(cache=True)
def _kruskal(n, eu, ev, w, in_tree, deg):
    """Minimum spanning forest of the pool under weights w (float64 (m,)).
    Fills in_tree (bool (m,)) and deg (int64 (n,)). Returns (weight, edges)."""
    order = np.argsort(w)
    parent = np.arange(n)
    in_tree[:] = False
    deg[:] = 0
    total = 0.0
    cnt = 0
    for e in order:
        ru = _find(parent, eu[e])
        rv = _find(parent, ev[e])
        if ru == rv:
            continue
        parent[ru] = rv
        in_tree[e] = True
        deg[eu[e]] += 1
        deg[ev[e]] += 1
        total += w[e]
        cnt += 1
        if cnt == n - 1:
            break
    return total, cnt


@nb.njit(cache=True)
def _one_tree(n, eu, ev, w, in_tree, deg):
    """Minimum 1-tree in LKH's form: the spanning tree plus, at the leaf whose
    cheapest non-tree edge is the most expensive, that edge. Returns
    (weight, ok); ok is False when the pool is not connected."""
    total, cnt = _kruskal(n, eu, ev, w, in_tree, deg)
    if cnt < n - 1:
        return total, False
    second = np.full(n, np.inf)
    for e in range(eu.shape[0]):
        if in_tree[e]:
            continue
        a = eu[e]
        b = ev[e]
        if deg[a] == 1 and w[e] < second[a]:
            second[a] = w[e]
        if deg[b] == 1 and w[e] < second[b]:
            second[b] = w[e]
    leaf = -1
    for i in range(n):
        if deg[i] == 1 and second[i] < np.inf and (leaf < 0 or second[i] > second[leaf]):
            leaf = i
    if leaf >= 0:
        total += second[leaf]
        for e in range(eu.shape[0]):
            if not in_tree[e] and (eu[e] == leaf or ev[e] == leaf) and w[e] == second[leaf]:
                deg[eu[e]] += 1
                deg[ev[e]] += 1
                break
    return total, True


@nb.njit(cache=True)
def held_karp_pi(n, eu, ev, d, iters, step):
    """Subgradient ascent on the 1-tree bound over the pool.

    Args: eu, ev int32 (m,) pool edges, d float64 (m,) lengths; iters: rounds;
    step: initial step in length units, decayed geometrically to 1% of it.
    Returns (pi float64 (n,), the best lower bound); pi is zero when the pool
    is not connected.
    """
    pi = np.zeros(n)
    best = pi.copy()
    best_w = -np.inf
    vprev = np.zeros(n)
    in_tree = np.zeros(eu.shape[0], dtype=np.bool_)
    deg = np.zeros(n, dtype=np.int64)
    decay = 0.01 ** (1.0 / max(iters, 1))
    t = step
    w = np.empty(eu.shape[0])
    for _ in range(iters):
        for e in range(eu.shape[0]):
            w[e] = d[e] + pi[eu[e]] + pi[ev[e]]
        total, ok = _one_tree(n, eu, ev, w, in_tree, deg)
        if not ok:
            return np.zeros(n), -np.inf
        bound = total - 2.0 * pi.sum()
        if bound > best_w:
            best_w = bound
            best[:] = pi
        norm = 0
        for i in range(n):
            norm += (deg[i] - 2) * (deg[i] - 2)
        if norm == 0:
            break
        for i in range(n):
            v = deg[i] - 2.0
            pi[i] += t * (0.7 * v + 0.3 * vprev[i])
            vprev[i] = v
        t *= decay
    return best, best_w


@nb.njit(cache=True)
def alpha_values(n, eu, ev, d, pi):
    """alpha-nearness of every pool edge: its penalised weight minus the
    heaviest edge on the tree path between its ends (0 on tree edges).
    float64 (m,). The pool must be connected."""
    m = eu.shape[0]
    w = np.empty(m)
    for e in range(m):
        w[e] = d[e] + pi[eu[e]] + pi[ev[e]]
    in_tree = np.zeros(m, dtype=np.bool_)
    deg = np.zeros(n, dtype=np.int64)
    _kruskal(n, eu, ev, w, in_tree, deg)
    # Tree adjacency in CSR, then BFS from node 0 for parents and depths.
    start = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        start[i + 1] = start[i] + deg[i]
    fill = start[:-1].copy()
    adj = np.empty(2 * (n - 1), dtype=np.int64)
    adjw = np.empty(2 * (n - 1))
    for e in range(m):
        if in_tree[e]:
            a = eu[e]
            b = ev[e]
            adj[fill[a]] = b
            adjw[fill[a]] = w[e]
            fill[a] += 1
            adj[fill[b]] = a
            adjw[fill[b]] = w[e]
            fill[b] += 1
    levels = 1
    while (1 << levels) < n:
        levels += 1
    up = np.zeros((levels, n), dtype=np.int64)
    mx = np.zeros((levels, n))
    depth = np.full(n, -1, dtype=np.int64)
    queue = np.empty(n, dtype=np.int64)
    queue[0] = 0
    depth[0] = 0
    qh = 0
    qt = 1
    while qh < qt:
        x = queue[qh]
        qh += 1
        for s in range(start[x], start[x + 1]):
            y = adj[s]
            if depth[y] < 0:
                depth[y] = depth[x] + 1
                up[0, y] = x
                mx[0, y] = adjw[s]
                queue[qt] = y
                qt += 1
    for lv in range(1, levels):
        for x in range(n):
            mid = up[lv - 1, x]
            up[lv, x] = up[lv - 1, mid]
            mx[lv, x] = max(mx[lv - 1, x], mx[lv - 1, mid])
    alpha = np.zeros(m)
    for e in range(m):
        if in_tree[e]:
            continue
        a = eu[e]
        b = ev[e]
        best = -np.inf
        if depth[a] < depth[b]:
            a, b = b, a
        diff = depth[a] - depth[b]
        lv = 0
        while diff > 0:
            if diff & 1:
                best = max(best, mx[lv, a])
                a = up[lv, a]
            diff >>= 1
            lv += 1
        if a != b:
            for lv in range(levels - 1, -1, -1):
                if up[lv, a] != up[lv, b]:
                    best = max(best, mx[lv, a], mx[lv, b])
                    a = up[lv, a]
                    b = up[lv, b]
            best = max(best, mx[0, a], mx[0, b])
        alpha[e] = w[e] - best
    return alpha


@nb.njit(cache=True)
def alpha_candidates(n, indptr, indices, slot_edge, d, alpha, k):
    """Per node, the k pool neighbours of least alpha (ties: shorter), then
    sorted nearest first for the local searches' distance pruning.

    Args: the pool's CSR (indptr int32 (n+1,), indices / slot_edge int32 (2m,)),
    d / alpha float64 (m,). Every row must hold >= k pool edges. int32 (n, k).
    """
    out = np.empty((n, k), dtype=np.int32)
    for i in range(n):
        lo = indptr[i]
        hi = indptr[i + 1]
        cnt = hi - lo
        key = np.empty(cnt)
        for s in range(cnt):
            e = slot_edge[lo + s]
            key[s] = alpha[e] + 1e-9 * d[e]
        order = np.argsort(key)[:k]
        dd = np.empty(order.shape[0])
        for s in range(order.shape[0]):
            dd[s] = d[slot_edge[lo + order[s]]]
        o2 = np.argsort(dd)
        for s in range(order.shape[0]):
            out[i, s] = indices[lo + order[o2[s]]]
    return out
