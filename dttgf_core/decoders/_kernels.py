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
        i = (i + 1) % n
        j = (j - 1) % n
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
def _undo(tour, pos, n, jour, jl):
    """Replay the journal backwards, restoring the tour before its first entry."""
    none = np.empty((0, 2), dtype=np.int64)
    for t in range(jl - 1, -1, -1):
        _rev_exact(tour, pos, n, jour[t, 0], jour[t, 1], none, 0)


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
        pa = pos[a]
        b = tour[(pa + 1) % n] if direction == 0 else tour[(pa - 1) % n]
        d_ab = _dist(coords, a, b)
        for t in range(k):
            c = neigh[a, t]
            g1 = d_ab - _dist(coords, a, c)
            if g1 <= EPS:
                break
            pc = pos[c]
            d = tour[(pc + 1) % n] if direction == 0 else tour[(pc - 1) % n]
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
            nx = tour[(pos[s2] + 1) % n]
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
                            e2 = tour[(pos[c] + 1) % n]
                            other = e2
                        else:
                            e1 = tour[(pos[c] - 1) % n]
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
        fwd = tour[(pos[t1] + 1) % n] == cur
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
                d4 = tour[(pos[c] - 1) % n] if fwd else tour[(pos[c] + 1) % n]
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
        t4 = tour[(pos[t3] - 1) % n] if fwd else tour[(pos[t3] + 1) % n]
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
        t2 = tour[(pos[t1] + 1) % n] if direction == 0 else tour[(pos[t1] - 1) % n]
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
            t4 = tour[(pos[t3] - 1) % n] if direction == 0 else tour[(pos[t3] + 1) % n]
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
                    size = _push(queue, inq, head, size, n, tour[(pos[x] + 1) % n])
                    size = _push(queue, inq, head, size, n, tour[(pos[x] - 1) % n])
                return gain, size, jl
            for e in range(jl - 1, jl0 - 1, -1):
                _rev_exact(tour, pos, n, jour[e, 0], jour[e, 1], jour[:0], 0)
            jl = jl0
    return 0.0, size, jl


@nb.njit(cache=True, inline="always")
def _nxt(tour, pos, n, x, s):
    """The neighbour of x after it in orientation s (+1 forward, -1 backward)."""
    return tour[(pos[x] + s) % n]


@nb.njit(cache=True, inline="always")
def _between(pos, n, a, b, c, s):
    """True when b lies on the path a -> c walked in orientation s (inclusive)."""
    return ((pos[b] - pos[a]) * s) % n <= ((pos[c] - pos[a]) * s) % n


@nb.njit(cache=True)
def _move2(tour, pos, n, a, b, c, d, jour, jl):
    """2-opt move: remove (a, b), (c, d), add (a, c), (b, d).

    b must follow a and d follow c in the same direction (either), which is
    what makes the result one cycle. Returns jl.
    """
    if tour[(pos[a] + 1) % n] == b:
        return _reverse(tour, pos, n, pos[b], pos[c], jour, jl)
    return _reverse(tour, pos, n, pos[c], pos[b], jour, jl)


@nb.njit(cache=True)
def _swap_blocks(tour, pos, n, i, m, j, jour, jl):
    """Swap the forward-adjacent position blocks [i..m] and [m+1..j].

    The three blocks A = [i..m], B = [m+1..j], C = the rest form a cycle in
    which swapping any adjacent pair gives the same cyclic order, so the pair
    with the fewest nodes is swapped (three exact reversals). Returns jl.
    """
    la = (m - i) % n + 1
    lb = (j - m) % n
    lc = n - la - lb
    if la + lb <= lb + lc and la + lb <= la + lc:
        x, y, z = i, m, j
    elif lb + lc <= la + lc:
        x, y, z = (m + 1) % n, j, (i - 1) % n
    else:
        x, y, z = (j + 1) % n, (i - 1) % n, m
    jl = _rev_exact(tour, pos, n, x, y, jour, jl)
    jl = _rev_exact(tour, pos, n, (y + 1) % n, z, jour, jl)
    jl = _rev_exact(tour, pos, n, x, z, jour, jl)
    return jl


@nb.njit(cache=True)
def _try_three_opt(coords, tour, pos, neigh, n, t1, queue, inq, head, size, jour, jl):
    """First improving sequential 3-opt move from t1 (LK depth 3, full breadth).

    Remove (t1,t2), add (t2,t3), remove (t3,t4), add (t4,t5), remove (t5,t6),
    add (t6,t1), with t3 and t5 from the candidate lists and positive partial
    gains. Both t4 choices are searched: the 2-opt-valid one (then t6 keeps
    the tour one cycle on the t4 side of t5) and the other (then t5 must lie
    between t2 and t3, giving a segment swap or a double reversal), so pure
    3-opt segment moves of any length are found, which 2-opt and Or-opt miss.
    Returns (gain, size, jl).
    """
    k = neigh.shape[1]
    for s in (1, -1):
        t2 = _nxt(tour, pos, n, t1, s)
        d12 = _dist(coords, t1, t2)
        for a in range(k):
            t3 = neigh[t2, a]
            g1 = d12 - _dist(coords, t2, t3)
            if g1 <= EPS:
                break
            if t3 == t1 or t3 == _nxt(tour, pos, n, t2, s):
                continue
            for x4 in range(2):
                t4 = _nxt(tour, pos, n, t3, -s) if x4 == 0 else _nxt(tour, pos, n, t3, s)
                if t4 == t1 or t4 == t2:
                    continue
                g2 = g1 + _dist(coords, t3, t4)
                if x4 == 0 and g2 - _dist(coords, t4, t1) > EPS:
                    jl = _move2(tour, pos, n, t1, t2, t4, t3, jour, jl)
                    size = _push(queue, inq, head, size, n, t2)
                    size = _push(queue, inq, head, size, n, t3)
                    size = _push(queue, inq, head, size, n, t4)
                    return g2 - _dist(coords, t4, t1), size, jl
                for b in range(k):
                    t5 = neigh[t4, b]
                    g3 = g2 - _dist(coords, t4, t5)
                    if g3 <= EPS:
                        break
                    if t5 == t1 or t5 == t2 or t5 == t3:
                        continue
                    if x4 == 1:
                        if not _between(pos, n, t2, t5, t3, s):
                            continue
                        for x6 in range(2):
                            t6 = _nxt(tour, pos, n, t5, s if x6 == 0 else -s)
                            gain = g3 + _dist(coords, t5, t6) - _dist(coords, t6, t1)
                            if gain <= EPS:
                                continue
                            if x6 == 0:
                                # t1 [t2..t5][t6..t3] t4 -> t1 [t6..t3][t2..t5] t4.
                                if s == 1:
                                    jl = _swap_blocks(tour, pos, n, pos[t2], pos[t5], pos[t3],
                                                      jour, jl)
                                else:
                                    jl = _swap_blocks(tour, pos, n, pos[t3], pos[t6], pos[t2],
                                                      jour, jl)
                            else:
                                # t1 [t2..t6][t5..t3] t4 -> t1 [t6..t2][t3..t5] t4.
                                jl = _move2(tour, pos, n, t1, t2, t6, t5, jour, jl)
                                jl = _move2(tour, pos, n, t2, t5, t3, t4, jour, jl)
                            size = _push(queue, inq, head, size, n, t2)
                            size = _push(queue, inq, head, size, n, t3)
                            size = _push(queue, inq, head, size, n, t4)
                            size = _push(queue, inq, head, size, n, t5)
                            size = _push(queue, inq, head, size, n, t6)
                            return gain, size, jl
                    else:
                        # After the 2-opt flip the tour is t1 t4 ... t1; t6 must be
                        # t5's neighbour on the t4 side.
                        if _between(pos, n, t2, t5, t4, s):
                            t6 = _nxt(tour, pos, n, t5, s)
                        else:
                            t6 = _nxt(tour, pos, n, t5, -s)
                        if t6 == t4 or t6 == t1 or t6 == t2:
                            continue
                        gain = g3 + _dist(coords, t5, t6) - _dist(coords, t6, t1)
                        if gain > EPS:
                            jl = _move2(tour, pos, n, t1, t2, t4, t3, jour, jl)
                            jl = _move2(tour, pos, n, t1, t4, t6, t5, jour, jl)
                            size = _push(queue, inq, head, size, n, t2)
                            size = _push(queue, inq, head, size, n, t3)
                            size = _push(queue, inq, head, size, n, t4)
                            size = _push(queue, inq, head, size, n, t5)
                            size = _push(queue, inq, head, size, n, t6)
                            return gain, size, jl
    return 0.0, size, jl


@nb.njit(cache=True)
def _local_search(coords, tour, pos, neigh, queue, inq, head, size, or_opt, max_moves,
                  sweep, jour, jl, lk_depth=0, lk_breadth=0, three_opt=False):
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
        if g == 0.0 and three_opt:
            g, size, jl = _try_three_opt(coords, tour, pos, neigh, n, a, queue, inq, head,
                                         size, jour, jl)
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
def two_opt(coords, tour, neigh, max_moves, or_opt):
    """2-opt (and optionally Or-opt) with neighbour lists and don't-look bits.

    Args:
        coords: float64 (n, 2); tour: int32 (n,), improved in place;
        neigh: int32 (n, k) candidate neighbours, nearest first;
        max_moves: stop after this many improving moves (-1: none);
        or_opt: also try moving segments of 1-3 nodes (Or-opt).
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
    moves, _, _, _, _ = _local_search(coords, tour, pos, neigh, queue, inq, 0, n, or_opt,
                                      max_moves, True, none, 0)
    return moves


@nb.njit(cache=True, nogil=True)
def ils(coords, tour, best, best_len, neigh, kicks, seed, window, or_opt, jour, lk_depth,
        lk_breadth, accept, three_opt):
    """Iterated local search: local double-bridge kicks, each re-optimised locally.

    A kick is a double bridge confined to ``window`` consecutive positions, so
    it costs O(window), not O(n); only the eight nodes at its ends are re-activated for
    2-opt / Or-opt / LK. The result is kept when it is at most ``accept`` times
    the current length longer (threshold accepting: with 0 the walk stalls in
    the first deep local optimum), else the journal undoes it.

    Args:
        coords float64 (n, 2); tour int32 (n,), the current tour, changed in place;
        best int32 (n,), the best tour so far (updated in place) and its length
        ``best_len``; neigh int32 (n, k) nearest-first candidates; kicks: how many;
        seed: RNG seed; window: kick span in positions; jour: int64 (cap, 2);
        lk_depth / lk_breadth: LK chain depth (< 2: no LK) and first-level breadth;
        accept: relative worsening accepted per kick.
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
                                                size, or_opt, -1, False, jour, jl,
                                                lk_depth, lk_breadth, three_opt)
        for t in range(size):
            inq[queue[(head + t) % n]] = False
        new = cur + delta - gain
        if new <= cur * (1.0 + accept) + 1e-10:
            cur = new
            if cur < best_len - 1e-10:
                # Exact length: the incremental sum drifts over millions of kicks.
                cur = tour_length(coords, tour)
                if cur < best_len - 1e-10:
                    best_len = cur
                    best[:] = tour
                    better += 1
        else:
            _undo(tour, pos, n, jour, jl)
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
