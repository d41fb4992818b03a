"""Numba kernels of the routing stage: the split DP, the min-max block DP and the
inter-route local search.

Customers are local indices 0..m-1 in the order of the (rotated) giant tour; ``cx, cy``
are their coordinates and ``P`` the prefix sums of the tour's legs between consecutive
customers (``P[0] = 0``, ``P[k] = P[k-1] + d(c[k-1], c[k])``), so the inner length of the
customers ``i..j-1`` is ``P[j-1] - P[i]``. A vehicle type is its start ``(sx, sy)``, its
end ``(ex, ey)``, an end kind (:data:`CLOSED`, :data:`FIXED`, :data:`OPEN`), a range
``maxd`` (inf: none) and a waypoint cap ``maxs``. A segment ``[i, j)`` flown by type t
costs ``d(start, c[i]) + P[j-1] - P[i] + tail(c[j-1])`` with ``tail`` the flight back
(closed), to the end (fixed end) or nothing (open path).

Every array is O(m) (or O(layers x m) for the min-max blocks): nothing is n x n.
"""

from __future__ import annotations

import numba as nb
import numpy as np

CLOSED = 0
FIXED = 1
OPEN = 2


@nb.njit(cache=True, inline="always")
def hyp(ax, ay, bx, by):
    dx = ax - bx
    dy = ay - by
    return np.sqrt(dx * dx + dy * dy)


@nb.njit(cache=True, inline="always")
def tail_cost(kind, sx, sy, ex, ey, x, y):
    if kind == CLOSED:
        return hyp(x, y, sx, sy)
    if kind == FIXED:
        return hyp(x, y, ex, ey)
    return 0.0


@nb.njit(cache=True, inline="always")
def soft_cost(length, maxd, lam):
    """A route's length plus lam per unit of length beyond its range."""
    over = length - maxd
    return length + lam * over if over > 0.0 else length


@nb.njit(cache=True)
def split_dp(cx, cy, P, tsx, tsy, tex, tey, tkind, tmaxd, tmaxs, tpen, tol, lam, reach):
    """The exact split of the sequence into routes minimising the sum of route costs
    plus ``tpen[t]`` per route of type t (Prins 2004, with one label per position).

    Types with a range are relaxed forward from each position while the inner length
    alone stays within the range (a segment's cost is at least its inner length), so a
    position costs O(route size); types without a range keep a monotone deque of the
    best predecessor over their ``tmaxs`` window (Vidal 2016), O(1) amortised.

    Args: cx, cy float64 (m,); P float64 (m,); type arrays (T,): tsx, tsy, tex, tey
        float64, tkind int32, tmaxd float64 (inf: no range), tmaxs int64 (>= 1), tpen
        float64; tol: relative slack on ranges; lam < 0: ranges are hard; lam >= 0: soft,
        a route may be up to ``reach`` x its range long and costs :func:`soft_cost`.
    Returns (V float64 (m+1,), pred int32 (m+1,), ptype int32 (m+1,)): V[j] is the best
        penalised cost of the first j customers, its last route [pred[j], j) of type
        ptype[j]; V[m] = inf when no feasible split exists.
    """
    m = cx.shape[0]
    T = tsx.shape[0]
    V = np.full(m + 1, np.inf)
    pred = np.full(m + 1, -1, dtype=np.int32)
    ptype = np.full(m + 1, -1, dtype=np.int32)
    V[0] = 0.0
    n_unr = 0
    for t in range(T):
        if not np.isfinite(tmaxd[t]):
            n_unr += 1
    dq = np.empty((max(n_unr, 1), m + 1 if n_unr > 0 else 1), dtype=np.int32)
    dqh = np.zeros(max(n_unr, 1), dtype=np.int64)
    dqt = np.zeros(max(n_unr, 1), dtype=np.int64)
    for i in range(m + 1):
        if i > 0:
            a = i - 1
            u = 0
            for t in range(T):
                if np.isfinite(tmaxd[t]):
                    continue
                if V[a] < np.inf:
                    ka = V[a] + hyp(tsx[t], tsy[t], cx[a], cy[a]) - P[a]
                    while dqt[u] > dqh[u]:
                        b = dq[u, dqt[u] - 1]
                        kb = V[b] + hyp(tsx[t], tsy[t], cx[b], cy[b]) - P[b]
                        if kb >= ka:
                            dqt[u] -= 1
                        else:
                            break
                    dq[u, dqt[u]] = a
                    dqt[u] += 1
                while dqt[u] > dqh[u] and dq[u, dqh[u]] < i - tmaxs[t]:
                    dqh[u] += 1
                if dqt[u] > dqh[u]:
                    b = dq[u, dqh[u]]
                    cost = (V[b] + hyp(tsx[t], tsy[t], cx[b], cy[b]) - P[b] + P[i - 1]
                            + tail_cost(tkind[t], tsx[t], tsy[t], tex[t], tey[t],
                                        cx[i - 1], cy[i - 1]) + tpen[t])
                    if cost < V[i]:
                        V[i] = cost
                        pred[i] = b
                        ptype[i] = t
                u += 1
        if i == m:
            break
        if V[i] == np.inf:
            continue
        for t in range(T):
            if not np.isfinite(tmaxd[t]):
                continue
            lim = tmaxd[t] * (1.0 + tol) if lam < 0.0 else tmaxd[t] * reach
            ds = hyp(tsx[t], tsy[t], cx[i], cy[i])
            if ds > lim:
                continue
            jmax = min(m, i + tmaxs[t])
            for j in range(i + 1, jmax + 1):
                inner = P[j - 1] - P[i]
                if ds + inner > lim:
                    break
                cost = ds + inner + tail_cost(tkind[t], tsx[t], tsy[t], tex[t], tey[t],
                                              cx[j - 1], cy[j - 1])
                if cost <= lim:
                    if lam >= 0.0:
                        cost = soft_cost(cost, tmaxd[t], lam)
                    c2 = V[i] + cost + tpen[t]
                    if c2 < V[j]:
                        V[j] = c2
                        pred[j] = i
                        ptype[j] = t
    return V, pred, ptype


@nb.njit(cache=True)
def block_dp(cx, cy, P, sx, sy, ex, ey, kind, maxd, maxs, i0, bound, layers, cap, V, pred,
             cnt, tol):
    """The longest block ``[i0, j)`` that one vehicle can fly within ``bound`` (the sum of
    its sorties' costs), and its best split into sorties.

    With ``layers`` >= 1 the split is exact with at most ``layers`` sorties (V[r, j]: the
    best cost of ``[i0, j)`` in exactly r sorties). With ``layers == 0`` one label per
    position (row 0) keeps the cheapest split and its sortie count ``cnt``, and the block
    ends where that count would pass ``cap`` (-1: no cap): a heuristic for caps too large
    for layers. The best split cost of ``[i0, j)`` never decreases with j (dropping the
    last customer never lengthens a route), so the block ends at the first j past the bound.

    Args: V float64 (L+1, m+1) and pred int32 (L+1, m+1) scratch with L = max(layers, 1)
        (only columns >= i0 are touched); cnt int32 (m+1,) scratch.
    Returns (j, r, cost): the block is [i0, j), its split ends in layer r (rebuild it
        from ``pred``), cost its split cost (0 for an empty block).
    """
    m = cx.shape[0]
    L = layers if layers >= 1 else 0
    rows = L + 1 if layers >= 1 else 1
    unr = not np.isfinite(maxd) and maxs >= m - i0
    lim = maxd * (1.0 + tol)
    # Split costs summed in different orders are monotone in j only up to rounding; the
    # slack keeps a block found under one bound within every bound at least its cost.
    bnd = bound * (1.0 + 1e-10)
    M = np.full(rows, np.inf)
    Marg = np.full(rows, -1, dtype=np.int64)
    frontier = i0
    for r in range(rows):
        V[r, i0] = np.inf
        pred[r, i0] = -1
    V[0, i0] = 0.0
    cnt[i0] = 0
    prev_r = 0
    prev_cost = 0.0
    for j in range(i0, m + 1):
        if j > frontier:
            for r in range(rows):
                V[r, j] = np.inf
                pred[r, j] = -1
            cnt[j] = 0
            frontier = j
        if j > i0 and unr:
            a = j - 1
            tl = tail_cost(kind, sx, sy, ex, ey, cx[a], cy[a])
            if layers >= 1:
                for r in range(L - 1, -1, -1):
                    if V[r, a] < np.inf:
                        k = V[r, a] + hyp(sx, sy, cx[a], cy[a]) - P[a]
                        if k < M[r]:
                            M[r] = k
                            Marg[r] = a
                    if M[r] < np.inf:
                        c = M[r] + P[a] + tl
                        if c < V[r + 1, j]:
                            V[r + 1, j] = c
                            pred[r + 1, j] = Marg[r]
            else:
                if V[0, a] < np.inf:
                    k = V[0, a] + hyp(sx, sy, cx[a], cy[a]) - P[a]
                    if k < M[0] or (k == M[0] and cnt[a] < cnt[Marg[0]]):
                        M[0] = k
                        Marg[0] = a
                if M[0] < np.inf:
                    c = M[0] + P[a] + tl
                    if c < V[0, j]:
                        V[0, j] = c
                        pred[0, j] = Marg[0]
                        cnt[j] = cnt[Marg[0]] + 1
        best = np.inf
        br = 0
        for r in range(rows):
            if V[r, j] < best:
                best = V[r, j]
                br = r
        if best == np.inf or best > bnd or (layers == 0 and cap >= 0 and cnt[j] > cap):
            return j - 1, prev_r, prev_cost
        prev_r = br
        prev_cost = best
        if j == m:
            return m, br, best
        if unr:
            continue
        ds = hyp(sx, sy, cx[j], cy[j])
        if ds > lim:
            continue
        jmax = min(m, j + maxs)
        for r in range(rows - 1 if layers >= 1 else 1):
            base = V[r, j]
            if base == np.inf:
                continue
            dst = r + 1 if layers >= 1 else 0
            for e in range(j + 1, jmax + 1):
                if e > frontier:
                    for rr in range(rows):
                        V[rr, e] = np.inf
                        pred[rr, e] = -1
                    cnt[e] = 0
                    frontier = e
                inner = P[e - 1] - P[j]
                if ds + inner > lim:
                    break
                cost = ds + inner + tail_cost(kind, sx, sy, ex, ey, cx[e - 1], cy[e - 1])
                if cost <= lim:
                    c2 = base + cost
                    if c2 > bnd:
                        continue
                    if layers >= 1:
                        if c2 < V[dst, e]:
                            V[dst, e] = c2
                            pred[dst, e] = j
                    elif c2 < V[0, e] or (c2 == V[0, e] and cnt[j] + 1 < cnt[e]):
                        V[0, e] = c2
                        pred[0, e] = j
                        cnt[e] = cnt[j] + 1
    return m, prev_r, prev_cost


# ---------------------------------------------------------------------------------------
# Inter-route local search.
#
# Nodes: customers 0..m-1, then per route r a head m + 2r (its start) and a tail
# m + 2r + 1 (its end; the start again when closed; "free", at distance 0 from
# everything, when the route is an open path). Routes are doubly linked lists head ->
# customers -> tail with, per node, its route, its position (head 0) and the length from
# the head (cum). An applied move rewrites the two routes it touches and recomputes their
# positions and lengths: O(route) per applied move, O(1) per evaluated one.
# ---------------------------------------------------------------------------------------


@nb.njit(cache=True, inline="always")
def nd(X, Y, free, a, b):
    # One test on the bitwise or: numba's short-circuit ``or`` here made every
    # evaluated move several times slower (BENCHMARKS.md, issue 15, 2026-12-23).
    if (free[a] | free[b]) != 0:
        return 0.0
    return hyp(X[a], Y[a], X[b], Y[b])


@nb.njit(cache=True)
def rebuild_route(X, Y, free, nxt, rid, pos, cum, rlen, rsize, m, r):
    h = m + 2 * r
    t = h + 1
    p = h
    cum[h] = 0.0
    pos[h] = 0
    rid[h] = r
    while p != t:
        q = nxt[p]
        cum[q] = cum[p] + nd(X, Y, free, p, q)
        pos[q] = pos[p] + 1
        rid[q] = r
        p = q
    rsize[r] = pos[t] - 1
    rlen[r] = cum[t] if rsize[r] > 0 else 0.0


@nb.njit(cache=True)
def rebuild_all(X, Y, free, nxt, rid, pos, cum, rlen, rsize, m):
    for r in range(rlen.shape[0]):
        rebuild_route(X, Y, free, nxt, rid, pos, cum, rlen, rsize, m, r)


@nb.njit(cache=True)
def extract_routes(nxt, m, R, out, offs):
    """Customers of every route in order: route r is out[offs[r]:offs[r+1]]."""
    k = 0
    for r in range(R):
        offs[r] = k
        h = m + 2 * r
        p = nxt[h]
        while p != h + 1:
            out[k] = p
            k += 1
            p = nxt[p]
    offs[R] = k


@nb.njit(cache=True)
def refresh_top(W, top):
    """The three heaviest vehicles (ties: lowest index), -1 where fewer exist."""
    for s in range(3):
        top[s] = -1
    for v in range(W.shape[0]):
        w = W[v]
        for s in range(3):
            if top[s] < 0 or w > W[top[s]]:
                for s2 in range(2, s, -1):
                    top[s2] = top[s2 - 1]
                top[s] = v
                break


@nb.njit(cache=True)
def accept(mode, rlen, rveh, W, top, r1, r2, new1, new2, eps, lam, rmaxd):
    """Whether replacing the lengths of routes r1, r2 by new1, new2 improves the plan:
    the total (mode 0) or (longest vehicle workload, total) lexicographically (mode 1).
    With a soft range (lam >= 0, mode 0 only) the total is of :func:`soft_cost`."""
    d1 = new1 - rlen[r1]
    d2 = new2 - rlen[r2]
    delta = d1 + d2
    if mode == 0:
        if lam >= 0.0:
            delta = soft_cost(new1, rmaxd[r1], lam) + soft_cost(new2, rmaxd[r2], lam) \
                - soft_cost(rlen[r1], rmaxd[r1], lam) - soft_cost(rlen[r2], rmaxd[r2], lam)
        return delta < -eps
    v1 = rveh[r1]
    v2 = rveh[r2]
    gmax = W[top[0]]
    if v1 == v2:
        nw1 = W[v1] + delta
        nw2 = nw1
    else:
        nw1 = W[v1] + d1
        nw2 = W[v2] + d2
    pair_new = max(nw1, nw2)
    if pair_new > gmax:
        return False
    if max(W[v1], W[v2]) < gmax:
        return delta < -eps
    others = 0.0
    for s in range(3):
        v = top[s]
        if v >= 0 and v != v1 and v != v2:
            others = W[v]
            break
    new_g = max(others, pair_new)
    if new_g < gmax - eps:
        return True
    return new_g <= gmax and delta < -eps


@nb.njit(cache=True)
def collect(nxt, prv, a, stop, forward, buf, k):
    """Append the nodes from a (included) to stop (excluded), following nxt (forward) or
    prv, to buf from index k; returns the new fill."""
    p = a
    while p != stop:
        buf[k] = p
        k += 1
        p = nxt[p] if forward else prv[p]
    return k


@nb.njit(cache=True)
def relink(nxt, prv, m, r, buf, k):
    h = m + 2 * r
    t = h + 1
    p = h
    for i in range(k):
        x = buf[i]
        nxt[p] = x
        prv[x] = p
        p = x
    nxt[p] = t
    prv[t] = p


@nb.njit(cache=True)
def relink_pair(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize, rveh, W, top, m, r1, r2,
                buf1, k1, buf2, k2):
    """Give routes r1 and r2 the node orders buf1[:k1] and buf2[:k2] (:func:`relink`), then
    their positions, lengths and sizes, their vehicles' workloads and the longest."""
    relink(nxt, prv, m, r1, buf1, k1)
    relink(nxt, prv, m, r2, buf2, k2)
    old1 = rlen[r1]
    old2 = rlen[r2]
    rebuild_route(X, Y, free, nxt, rid, pos, cum, rlen, rsize, m, r1)
    rebuild_route(X, Y, free, nxt, rid, pos, cum, rlen, rsize, m, r2)
    W[rveh[r1]] += rlen[r1] - old1
    W[rveh[r2]] += rlen[r2] - old2
    refresh_top(W, top)


@nb.njit(cache=True)
def fits(rmaxd, rmaxs, r, size, length, tol, lam):
    """The waypoint cap always; the range too unless it is soft (lam >= 0)."""
    if lam >= 0.0:
        return size <= rmaxs[r]
    return (size <= rmaxs[r]) & (length <= rmaxd[r] * (1.0 + tol))


@nb.njit(cache=True)
def intra_move(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize, m, u, v, moves_on, buf,
               eps):
    """The first improving move inside the route of u and v (same route): relocate u
    right after v or right before it (moves_on[0]), then 2-opt making u and v adjacent,
    on (u, nxt u)(v, nxt v) and on (prv u, u)(prv v, v) (moves_on[2]). Applies it and
    rebuilds the route; returns whether a move was applied.

    A move that shortens a feasible route keeps it feasible (same customers, shorter), so
    no range or cap check is needed; in min_max mode a shorter route never raises a
    workload either. The head and the tail never move: the 2-opt reverses customers only
    (a free tail, an open path's end, is at distance 0, so "end the path elsewhere" is a
    2-opt too).
    """
    r = rid[u]
    h = m + 2 * r
    t = h + 1
    pu = prv[u]
    qu = nxt[u]
    kind = -1
    a = -1
    b = -1
    if moves_on[0] != 0:
        gain_out = (cum[qu] - cum[pu]) - nd(X, Y, free, pu, qu)
        for side in range(2):
            a = v if side == 0 else prv[v]
            if (a == u) | (a == pu):
                continue
            w = nxt[a]
            delta = nd(X, Y, free, a, u) + nd(X, Y, free, u, w) - (cum[w] - cum[a]) \
                - gain_out
            if delta < -eps:
                kind = 0
                break
    if kind < 0 and moves_on[2] != 0:
        for side in range(2):
            aa = u if side == 0 else pu
            bb = v if side == 0 else prv[v]
            if pos[aa] > pos[bb]:
                aa, bb = bb, aa
            an = nxt[aa]
            if (aa == bb) | (an == bb):
                continue
            bn = nxt[bb]
            delta = nd(X, Y, free, aa, bb) + nd(X, Y, free, an, bn) \
                - (cum[an] - cum[aa]) - (cum[bn] - cum[bb])
            if delta < -eps:
                kind = 1
                a = aa
                b = bb
                break
    if kind < 0:
        return False
    k = 0
    if kind == 0:
        if a == h:
            buf[k] = u
            k += 1
        p = nxt[h]
        while p != t:
            if p != u:
                buf[k] = p
                k += 1
                if p == a:
                    buf[k] = u
                    k += 1
            p = nxt[p]
    else:
        k = collect(nxt, prv, nxt[h], nxt[a], True, buf, k)
        k = collect(nxt, prv, b, a, False, buf, k)
        k = collect(nxt, prv, nxt[b], t, True, buf, k)
    relink(nxt, prv, m, r, buf, k)
    rebuild_route(X, Y, free, nxt, rid, pos, cum, rlen, rsize, m, r)
    return True


@nb.njit(cache=True)
def segment_move(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize, rveh, rmaxd, rmaxs, W,
                 top, m, u, v, L, mode, eps, tol, lam, buf1, buf2):
    """Or-opt: the ``L`` consecutive customers from u (forward) moved right after v or
    right before it, in whichever orientation is shorter there, within u's route or to
    v's (first improvement; ranges, caps and the objective as the other moves). Applies
    it, rebuilds the routes and updates W; returns whether a move was applied.
    """
    r1 = rid[u]
    r2 = rid[v]
    x = u
    for _ in range(L - 1):
        x = nxt[x]
        if x >= m:
            return False
    same = r1 == r2
    if same & (pos[u] <= pos[v]) & (pos[v] <= pos[x]):
        return False
    pu = prv[u]
    qx = nxt[x]
    inner = cum[x] - cum[u]
    rem = nd(X, Y, free, pu, qx) - (cum[u] - cum[pu]) - (cum[qx] - cum[x])
    s1 = rsize[r1]
    s2 = rsize[r2]
    for side in range(2):
        a = v if side == 0 else prv[v]
        if same & ((a == pu) | ((pos[u] <= pos[a]) & (pos[a] <= pos[x]))):
            continue
        w = nxt[a]
        daw = cum[w] - cum[a]
        ins_f = nd(X, Y, free, a, u) + nd(X, Y, free, x, w) - daw
        ins_r = nd(X, Y, free, a, x) + nd(X, Y, free, u, w) - daw
        rev = ins_r < ins_f
        ins = ins_r if rev else ins_f
        if same:
            if not rem + ins < -eps:
                continue
        else:
            n1 = rlen[r1] + rem - inner if s1 > L else 0.0
            n2 = rlen[r2] + ins + inner
            if not (fits(rmaxd, rmaxs, r1, s1 - L, n1, tol, lam)
                    and fits(rmaxd, rmaxs, r2, s2 + L, n2, tol, lam)
                    and accept(mode, rlen, rveh, W, top, r1, r2, n1, n2, eps, lam, rmaxd)):
                continue
        # Apply: the segment in order (or reversed) into buf2[0:L] first.
        k = 0
        if rev:
            k = collect(nxt, prv, x, pu, False, buf2, k)
        else:
            k = collect(nxt, prv, u, qx, True, buf2, k)
        seg0 = 0
        h1 = m + 2 * r1
        h2 = m + 2 * r2
        old1 = rlen[r1]
        old2 = rlen[r2]
        if same:
            k1 = L
            if a == h1:
                for i in range(L):
                    buf2[k1] = buf2[seg0 + i]
                    k1 += 1
            p = nxt[h1]
            while p != h1 + 1:
                if pos[p] < pos[u] or pos[p] > pos[x]:
                    buf2[k1] = p
                    k1 += 1
                    if p == a:
                        for i in range(L):
                            buf2[k1] = buf2[seg0 + i]
                            k1 += 1
                p = nxt[p]
            for i in range(k1 - L):
                buf1[i] = buf2[L + i]
            relink(nxt, prv, m, r1, buf1, k1 - L)
            rebuild_route(X, Y, free, nxt, rid, pos, cum, rlen, rsize, m, r1)
            W[rveh[r1]] += rlen[r1] - old1
        else:
            k1 = collect(nxt, prv, nxt[h1], u, True, buf1, 0)
            k1 = collect(nxt, prv, qx, h1 + 1, True, buf1, k1)
            k2 = L
            if a == h2:
                for i in range(L):
                    buf2[k2] = buf2[seg0 + i]
                    k2 += 1
            p = nxt[h2]
            while p != h2 + 1:
                buf2[k2] = p
                k2 += 1
                if p == a:
                    for i in range(L):
                        buf2[k2] = buf2[seg0 + i]
                        k2 += 1
                p = nxt[p]
            relink(nxt, prv, m, r1, buf1, k1)
            # relink reads buf from index 0: shift route 2 past the segment copy.
            for i in range(k2 - L):
                buf2[i] = buf2[L + i]
            relink(nxt, prv, m, r2, buf2, k2 - L)
            rebuild_route(X, Y, free, nxt, rid, pos, cum, rlen, rsize, m, r1)
            rebuild_route(X, Y, free, nxt, rid, pos, cum, rlen, rsize, m, r2)
            W[rveh[r1]] += rlen[r1] - old1
            W[rveh[r2]] += rlen[r2] - old2
        refresh_top(W, top)
        return True
    return False


@nb.njit(cache=True)
def inter_search(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize, rveh, rmaxd, rmaxs, W,
                 touched, neigh, queue, inq, qs, buf1, buf2, mode, moves_on, intra,
                 oropt, max_evals, eps, tol, lam):
    """Relocate, swap and 2-opt* (both reconnections) between routes over candidate lists,
    first improvement, driven by a queue of active customers.

    Args: node arrays (N,) with N = m + 2R (X, Y float64; free, nxt, prv, rid, pos int32;
        cum float64); route arrays (R,) (rlen float64, rsize int32, rveh int32, rmaxd
        float64, rmaxs int64, touched int32); W float64 (V,) vehicle workloads; neigh int32
        (m, k); queue int32 (m,), inq int32 (m,), qs int64 (2,) [head, size] (kept between
        calls); buf1, buf2 int32 (m,) scratch; mode 0 min_total / 1 min_max; moves_on int32
        (3,) switches (relocate, swap, 2-opt*); intra: 1 to also try, when u and v share
        a route, :func:`intra_move` (relocate and 2-opt inside the route, under the
        relocate and 2-opt* switches); oropt: when no other move applies to (u, v), also
        :func:`segment_move` of 2..oropt customers from u (0 or 1: none); buf1, buf2 then
        need m + oropt entries; max_evals: (u, v) pairs to evaluate; lam < 0: the
        range is a hard constraint, lam >= 0 (min_total only): it is soft, a route may
        exceed it at ``lam`` per unit beyond (:func:`soft_cost`; HGS's penalised search).
    Returns (evaluations, applied moves). The queue state in ``qs`` says whether the
    search reached a local optimum (size 0).
    """
    m = neigh.shape[0]
    k = neigh.shape[1]
    top = np.empty(3, dtype=np.int64)
    refresh_top(W, top)
    evals = 0
    moves = 0
    while qs[1] > 0 and evals < max_evals:
        u = queue[qs[0]]
        qs[0] = (qs[0] + 1) % m
        qs[1] -= 1
        inq[u] = 0
        improved = True
        while improved and evals < max_evals:
            improved = False
            for kk in range(k):
                v = neigh[u, kk]
                r1 = rid[u]
                r2 = rid[v]
                if r1 == r2:
                    if intra == 0:
                        continue
                    evals += 1
                    pu = prv[u]
                    qu = nxt[u]
                    old1 = rlen[r1]
                    if intra_move(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize, m, u,
                                  v, moves_on, buf1, eps):
                        W[rveh[r1]] += rlen[r1] - old1
                        refresh_top(W, top)
                    else:
                        qx = qu
                        done = False
                        for L in range(2, oropt + 1):
                            if segment_move(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize,
                                            rveh, rmaxd, rmaxs, W, top, m, u, v, L, mode,
                                            eps, tol, lam, buf1, buf2):
                                done = True
                                break
                            if qx >= m:
                                break
                            qx = nxt[qx]
                        if not done:
                            continue
                        if qx < m and inq[qx] == 0:
                            inq[qx] = 1
                            queue[(qs[0] + qs[1]) % m] = qx
                            qs[1] += 1
                    touched[r1] = 1
                    moves += 1
                    for x in (pu, qu, v, prv[v], nxt[v], prv[u], nxt[u]):
                        if x < m and inq[x] == 0:
                            inq[x] = 1
                            queue[(qs[0] + qs[1]) % m] = x
                            qs[1] += 1
                    improved = True
                    break
                evals += 1
                h1 = m + 2 * r1
                t1 = h1 + 1
                h2 = m + 2 * r2
                t2 = h2 + 1
                s1 = rsize[r1]
                s2 = rsize[r2]
                pu = prv[u]
                qu = nxt[u]
                kind = -1
                a = -1
                b = -1
                if moves_on[0] != 0:
                    # Relocate u after v, then after prv[v] (u before v).
                    for side in range(2):
                        a = v if side == 0 else prv[v]
                        w = nxt[a]
                        raw1 = cum[t1] + nd(X, Y, free, pu, qu) - (cum[qu] - cum[pu])
                        n1 = raw1 if s1 > 1 else 0.0
                        n2 = cum[t2] + nd(X, Y, free, a, u) + nd(X, Y, free, u, w) \
                            - (cum[w] - cum[a])
                        if fits(rmaxd, rmaxs, r2, s2 + 1, n2, tol, lam) and \
                                fits(rmaxd, rmaxs, r1, s1 - 1, n1, tol, lam) and \
                                accept(mode, rlen, rveh, W, top, r1, r2, n1, n2, eps, lam, rmaxd):
                            kind = 0
                            break
                if kind < 0 and moves_on[1] != 0:
                    # Swap u with a neighbour of v, so that u lands next to v.
                    for side in range(2):
                        x = nxt[v] if side == 0 else prv[v]
                        if x >= m:
                            continue
                        px = prv[x]
                        qx = nxt[x]
                        n1 = cum[t1] - (cum[qu] - cum[pu]) \
                            + nd(X, Y, free, pu, x) + nd(X, Y, free, x, qu)
                        n2 = cum[t2] - (cum[qx] - cum[px]) \
                            + nd(X, Y, free, px, u) + nd(X, Y, free, u, qx)
                        if fits(rmaxd, rmaxs, r1, s1, n1, tol, lam) and \
                                fits(rmaxd, rmaxs, r2, s2, n2, tol, lam) and \
                                accept(mode, rlen, rveh, W, top, r1, r2, n1, n2, eps, lam, rmaxd):
                            kind = 1
                            a = x
                            break
                if kind < 0 and moves_on[2] != 0:
                    l1 = prv[t1]
                    l2 = prv[t2]
                    f2 = nxt[h2]
                    # 2-opt* keeping directions: (a, a') (b, b') -> (a, b') (b, a'), on
                    # (u, v) and on (prv u, prv v).
                    for side in range(2):
                        aa = u if side == 0 else pu
                        bb = v if side == 0 else prv[v]
                        an = nxt[aa]
                        bn = nxt[bb]
                        if ((an == t1) & (bn == t2)) | ((aa == h1) & (bb == h2)):
                            continue
                        if bn != t2:
                            raw1 = cum[aa] + nd(X, Y, free, aa, bn) + (cum[l2] - cum[bn]) \
                                + nd(X, Y, free, l2, t1)
                        else:
                            raw1 = cum[aa] + nd(X, Y, free, aa, t1)
                        if an != t1:
                            raw2 = cum[bb] + nd(X, Y, free, bb, an) + (cum[l1] - cum[an]) \
                                + nd(X, Y, free, l1, t2)
                        else:
                            raw2 = cum[bb] + nd(X, Y, free, bb, t2)
                        z1 = pos[aa] + (s2 - pos[bb])
                        z2 = pos[bb] + (s1 - pos[aa])
                        n1 = raw1 if z1 > 0 else 0.0
                        n2 = raw2 if z2 > 0 else 0.0
                        if fits(rmaxd, rmaxs, r1, z1, n1, tol, lam) and \
                                fits(rmaxd, rmaxs, r2, z2, n2, tol, lam) and \
                                accept(mode, rlen, rveh, W, top, r1, r2, n1, n2, eps, lam, rmaxd):
                            kind = 2
                            a = aa
                            b = bb
                            break
                    if kind < 0:
                        # 2-opt* reversing: (a, a') (b, b') -> (a, b) (a', b'): r1 becomes
                        # head1..a, b..first2 and r2 head2, last1..a', b'..last2.
                        for side in range(2):
                            aa = u if side == 0 else pu
                            bb = v if side == 0 else prv[v]
                            if bb >= m:
                                continue
                            an = nxt[aa]
                            bn = nxt[bb]
                            raw1 = cum[aa] + nd(X, Y, free, aa, bb) + (cum[bb] - cum[f2]) \
                                + nd(X, Y, free, f2, t1)
                            z1 = pos[aa] + pos[bb]
                            z2 = (s1 - pos[aa]) + (s2 - pos[bb])
                            if an != t1 and bn != t2:
                                raw2 = nd(X, Y, free, h2, l1) + (cum[l1] - cum[an]) \
                                    + nd(X, Y, free, an, bn) + (cum[l2] - cum[bn]) \
                                    + nd(X, Y, free, l2, t2)
                            elif an != t1:
                                raw2 = nd(X, Y, free, h2, l1) + (cum[l1] - cum[an]) \
                                    + nd(X, Y, free, an, t2)
                            elif bn != t2:
                                raw2 = nd(X, Y, free, h2, bn) + (cum[l2] - cum[bn]) \
                                    + nd(X, Y, free, l2, t2)
                            else:
                                raw2 = 0.0
                            n1 = raw1
                            n2 = raw2 if z2 > 0 else 0.0
                            if fits(rmaxd, rmaxs, r1, z1, n1, tol, lam) and \
                                    fits(rmaxd, rmaxs, r2, z2, n2, tol, lam) and \
                                    accept(mode, rlen, rveh, W, top, r1, r2, n1, n2, eps,
                                           lam, rmaxd):
                                kind = 3
                                a = aa
                                b = bb
                                break
                if kind < 0 and oropt >= 2:
                    qx = qu
                    for L in range(2, oropt + 1):
                        if segment_move(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize,
                                        rveh, rmaxd, rmaxs, W, top, m, u, v, L, mode, eps,
                                        tol, lam, buf1, buf2):
                            kind = 4
                            break
                        if qx >= m:
                            break
                        qx = nxt[qx]
                    if kind == 4:
                        touched[r1] = 1
                        touched[r2] = 1
                        moves += 1
                        for x in (pu, qu, qx, v, prv[v], nxt[v], prv[u], nxt[u]):
                            if x < m and inq[x] == 0:
                                inq[x] = 1
                                queue[(qs[0] + qs[1]) % m] = x
                                qs[1] += 1
                        improved = True
                        break
                if kind < 0:
                    continue
                # Apply: build both new customer sequences, then relink.
                k1 = 0
                k2 = 0
                if kind == 0:
                    k1 = collect(nxt, prv, nxt[h1], u, True, buf1, k1)
                    k1 = collect(nxt, prv, qu, t1, True, buf1, k1)
                    if a == h2:
                        buf2[k2] = u
                        k2 += 1
                    p = nxt[h2]
                    while p != t2:
                        buf2[k2] = p
                        k2 += 1
                        if p == a:
                            buf2[k2] = u
                            k2 += 1
                        p = nxt[p]
                elif kind == 1:
                    p = nxt[h1]
                    while p != t1:
                        buf1[k1] = a if p == u else p
                        k1 += 1
                        p = nxt[p]
                    p = nxt[h2]
                    while p != t2:
                        buf2[k2] = u if p == a else p
                        k2 += 1
                        p = nxt[p]
                elif kind == 2:
                    k1 = collect(nxt, prv, nxt[h1], nxt[a], True, buf1, k1)
                    k1 = collect(nxt, prv, nxt[b], t2, True, buf1, k1)
                    k2 = collect(nxt, prv, nxt[h2], nxt[b], True, buf2, k2)
                    k2 = collect(nxt, prv, nxt[a], t1, True, buf2, k2)
                else:
                    k1 = collect(nxt, prv, nxt[h1], nxt[a], True, buf1, k1)
                    k1 = collect(nxt, prv, b, h2, False, buf1, k1)
                    k2 = collect(nxt, prv, prv[t1], a, False, buf2, k2)
                    k2 = collect(nxt, prv, nxt[b], t2, True, buf2, k2)
                relink_pair(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize, rveh, W, top, m,
                            r1, r2, buf1, k1, buf2, k2)
                touched[r1] = 1
                touched[r2] = 1
                moves += 1
                for x in (pu, qu, v, prv[v], nxt[v], prv[u], nxt[u]):
                    if x < m and inq[x] == 0:
                        inq[x] = 1
                        queue[(qs[0] + qs[1]) % m] = x
                        qs[1] += 1
                improved = True
                break
    return evals, moves


# -- SWAP* (Vidal 2022; docs/decisions.md §30) -----------------------------------------
#
# Exchange u (route r1) and v (route r2), each inserted at its best place in the other
# route rather than in the other's position. Per pair of routes: the three cheapest
# insertions of every customer of one route into the other (O(|r1| x |r2|)), then every
# (u, v) in O(1): removing u invalidates at most the two insertion places next to it, so
# one of the three, or u's own place, is the best place for v in r1 without u.

SECTOR = 65536


@nb.njit(cache=True, inline="always")
def _pmod(a):
    return ((a % SECTOR) + SECTOR) % SECTOR


@nb.njit(cache=True)
def route_sectors(X, Y, nxt, m, R, sec):
    """sec int64 (R, 2): (start, extent) of the smallest arc (in 1/65536 of a turn,
    around the route's head) that the customers of route r span, grown customer by
    customer as HGS does; extent -1 for an empty route."""
    for r in range(R):
        h = m + 2 * r
        p = nxt[h]
        sec[r, 0] = 0
        sec[r, 1] = -1
        while p != h + 1:
            ang = np.arctan2(Y[p] - Y[h], X[p] - X[h])
            a = int(SECTOR * (ang + np.pi) / (2.0 * np.pi)) % SECTOR
            if sec[r, 1] < 0:
                sec[r, 0] = a
                sec[r, 1] = 0
            else:
                s = sec[r, 0]
                e = s + sec[r, 1]
                if _pmod(a - s) > sec[r, 1]:
                    grow_end = _pmod(a - e)
                    grow_start = _pmod(s - a)
                    if grow_end <= grow_start:
                        sec[r, 1] += grow_end
                    else:
                        sec[r, 0] = a
                        sec[r, 1] += grow_start
            p = nxt[p]


@nb.njit(cache=True, inline="always")
def sectors_overlap(sec, r1, r2):
    if sec[r1, 1] < 0 or sec[r2, 1] < 0:
        return False
    return (_pmod(sec[r2, 0] - sec[r1, 0]) <= sec[r1, 1]) \
        | (_pmod(sec[r1, 0] - sec[r2, 0]) <= sec[r2, 1])


@nb.njit(cache=True)
def top_insertions(X, Y, free, nxt, cum, m, c, dst, bc, bp):
    """The three cheapest places to insert customer c in route ``dst``: bc[c] float64
    (3,) the added lengths (ascending; inf when unused), bp[c] int32 (3,) the node it
    goes after."""
    hd = m + 2 * dst
    for s in range(3):
        bc[c, s] = np.inf
        bp[c, s] = -1
    a = hd
    while a != hd + 1:
        w = nxt[a]
        d = nd(X, Y, free, a, c) + nd(X, Y, free, c, w) - (cum[w] - cum[a])
        if d < bc[c, 2]:
            if d < bc[c, 1]:
                bc[c, 2] = bc[c, 1]
                bp[c, 2] = bp[c, 1]
                if d < bc[c, 0]:
                    bc[c, 1] = bc[c, 0]
                    bp[c, 1] = bp[c, 0]
                    bc[c, 0] = d
                    bp[c, 0] = a
                else:
                    bc[c, 1] = d
                    bp[c, 1] = a
            else:
                bc[c, 2] = d
                bp[c, 2] = a
        a = w


@nb.njit(cache=True, inline="always")
def _best_without(X, Y, free, nxt, prv, cum, bc, bp, c, u):
    """The cheapest place for c in u's route once u is removed: (added length, node to
    insert after); u's own place included."""
    pu = prv[u]
    qu = nxt[u]
    best = nd(X, Y, free, pu, c) + nd(X, Y, free, c, qu) - nd(X, Y, free, pu, qu)
    at = pu
    for s in range(3):
        a = bp[c, s]
        if a < 0:
            break
        if (a == u) | (a == pu):
            continue
        if bc[c, s] < best:
            best = bc[c, s]
            at = a
        break
    return best, at


@nb.njit(cache=True)
def swap_star_pair(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize, rveh, rmaxd, rmaxs, W,
                   top, m, r1, r2, mode, eps, tol, lam, bc, bp, stamp, tag, neigh, out):
    """The best SWAP* between routes r1 and r2 that :func:`accept` takes, over the pairs
    (u, v) of which one is a candidate neighbour of the other (granular, as the other
    moves): out int64 (4,) = (u, v, node after which v goes in r1, node after which u
    goes in r2); returns its change of the summed length (inf when none). A customer's
    top-3 insertions into the other route are computed when first needed: stamp int64
    (>= m,) holds the ``tag`` of the pair they were computed for (a tag used once).

    An insertion never shortens a route (triangle inequality; a free tail is at distance
    0 from everything, which keeps it true), so an exchange changes the total by at
    least its two removals: pairs whose removals gain less than the best so far are
    skipped before any insertion is looked at.
    """
    s1 = rsize[r1]
    s2 = rsize[r2]
    best = np.inf
    k = neigh.shape[1]
    for side in range(2):
        ra = r1 if side == 0 else r2
        rb = r2 if side == 0 else r1
        ha = m + 2 * ra
        c = nxt[ha]
        while c != ha + 1:
            rem_c = nd(X, Y, free, prv[c], nxt[c]) - (cum[nxt[c]] - cum[prv[c]])
            for kk in range(k):
                d = neigh[c, kk]
                if rid[d] != rb:
                    continue
                u = c if side == 0 else d
                v = d if side == 0 else c
                rem_d = nd(X, Y, free, prv[d], nxt[d]) - (cum[nxt[d]] - cum[prv[d]])
                if not rem_c + rem_d < min(best, -eps):
                    continue
                for x, dst in ((u, r2), (v, r1)):
                    if stamp[x] != tag:
                        top_insertions(X, Y, free, nxt, cum, m, x, dst, bc, bp)
                        stamp[x] = tag
                rem_u = rem_c if side == 0 else rem_d
                rem_v = rem_d if side == 0 else rem_c
                ins_v, at_v = _best_without(X, Y, free, nxt, prv, cum, bc, bp, v, u)
                ins_u, at_u = _best_without(X, Y, free, nxt, prv, cum, bc, bp, u, v)
                d1 = rem_u + ins_v
                d2 = rem_v + ins_u
                if d1 + d2 < best:
                    n1 = rlen[r1] + d1
                    n2 = rlen[r2] + d2
                    ok = fits(rmaxd, rmaxs, r1, s1, n1, tol, lam) \
                        & fits(rmaxd, rmaxs, r2, s2, n2, tol, lam)
                    if ok and accept(mode, rlen, rveh, W, top, r1, r2, n1, n2, eps, lam,
                                     rmaxd):
                        best = d1 + d2
                        out[0] = u
                        out[1] = v
                        out[2] = at_v
                        out[3] = at_u
            c = nxt[c]
    return best


@nb.njit(cache=True)
def _rebuilt(nxt, m, r, drop, add, after, buf):
    """Route r's customers with ``drop`` removed and ``add`` inserted after node
    ``after`` (its head: first), into buf; returns the count."""
    h = m + 2 * r
    k = 0
    if after == h:
        buf[k] = add
        k += 1
    p = nxt[h]
    while p != h + 1:
        if p != drop:
            buf[k] = p
            k += 1
        if p == after:
            buf[k] = add
            k += 1
        p = nxt[p]
    return k


@nb.njit(cache=True)
def swap_star(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize, rveh, rmaxd, rmaxs, W,
              touched, dirty, queue, inq, qs, neigh, same_head, mode, eps, tol, lam, bc, bp,
              buf1, buf2, sec, stamp):
    """One sweep of SWAP* over the pairs of routes with the same head whose polar sectors
    overlap and of which one is ``dirty`` (int32 (R,)); the best accepted exchange of a
    pair is applied at once (its routes then dirty, u, v and their candidates queued).
    same_head int32 (R,): a label per distinct head position; stamp int64 (m + 1,)
    scratch whose last entry counts the pairs tested so far (kept between calls).
    Clears ``dirty`` of the routes it tested; returns the number of exchanges applied."""
    m = neigh.shape[0]
    R = rlen.shape[0]
    top = np.empty(3, dtype=np.int64)
    refresh_top(W, top)
    route_sectors(X, Y, nxt, m, R, sec)
    out = np.empty(4, dtype=np.int64)
    moves = 0
    was = dirty.copy()
    for r in range(R):
        dirty[r] = 0
    for r1 in range(R):
        for r2 in range(r1 + 1, R):
            if (was[r1] | was[r2] | dirty[r1] | dirty[r2]) == 0:
                continue
            if same_head[r1] != same_head[r2] or rsize[r1] == 0 or rsize[r2] == 0:
                continue
            if not sectors_overlap(sec, r1, r2):
                continue
            d = swap_star_pair(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize, rveh,
                               rmaxd, rmaxs, W, top, m, r1, r2, mode, eps, tol, lam, bc, bp,
                               stamp, stamp[m] + 1, neigh, out)
            stamp[m] += 1
            if not d < -eps:
                continue
            u = out[0]
            v = out[1]
            k1 = _rebuilt(nxt, m, r1, u, v, out[2], buf1)
            k2 = _rebuilt(nxt, m, r2, v, u, out[3], buf2)
            relink_pair(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize, rveh, W, top, m, r1, r2,
                        buf1, k1, buf2, k2)
            touched[r1] = 1
            touched[r2] = 1
            dirty[r1] = 1
            dirty[r2] = 1
            moves += 1
            for c in (u, v):
                for kk in range(-1, neigh.shape[1]):
                    x = c if kk < 0 else neigh[c, kk]
                    if inq[x] == 0:
                        inq[x] = 1
                        queue[(qs[0] + qs[1]) % m] = x
                        qs[1] += 1
            # The sectors of r1 and r2 moved: recompute them for the later pairs.
            route_sectors(X, Y, nxt, m, R, sec)
    return moves
