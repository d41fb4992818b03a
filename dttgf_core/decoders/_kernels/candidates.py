"""Candidate lists for the local searches: heatmap-ranked and alpha-nearness (LKH).

Candidates ranked by alpha-nearness (Helsgaun 2000): alpha(i, j) is how much the minimum
1-tree grows when it is forced to contain (i, j), computed on node-penalised weights
d + pi_i + pi_j after a Held-Karp subgradient ascent. Everything runs on a sparse pool of
edges (Delaunay and k-nearest), whose minimum spanning tree is the Euclidean one because
that lies in the Delaunay graph. Lists come out sorted nearest first: the local searches
prune on distance order.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from dttgf_core._kernels.tour import dist
from dttgf_core.decoders._kernels.construct import find

# Weight of the length in the alpha sort key: equal alphas (every tree edge has 0) rank the
# shorter edge first, while distinct alphas, which differ by far more than 1e-9 of a
# length, keep their order.
TIE_BREAK = 1e-9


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
    dlen = np.empty(kk)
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
            dlen[s] = dist(coords, i, out[i, s])
        idx = np.argsort(dlen[:cnt])
        row = out[i, :cnt].copy()
        for s in range(cnt):
            out[i, s] = row[idx[s]]
    return out


@nb.njit(cache=True)
def kruskal(n, eu, ev, w, in_tree, deg):
    """Minimum spanning forest of the pool under weights w (float64 (m,)).
    Fills in_tree (bool (m,)) and deg (int64 (n,)). Returns (weight, edges)."""
    order = np.argsort(w)
    parent = np.arange(n)
    in_tree[:] = False
    deg[:] = 0
    total = 0.0
    cnt = 0
    for e in order:
        ru = find(parent, eu[e])
        rv = find(parent, ev[e])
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
def one_tree(n, eu, ev, w, in_tree, deg):
    """Minimum 1-tree in LKH's form: the spanning tree plus, at the leaf whose
    cheapest non-tree edge is the most expensive, that edge. Returns
    (weight, ok); ok is False when the pool is not connected."""
    total, cnt = kruskal(n, eu, ev, w, in_tree, deg)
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


# nogil: one chunk can run for seconds at 100k sites, and a worker's lease and heartbeat
# threads must keep running meanwhile (a held GIL let a lease lapse: the job ran twice).
@nb.njit(cache=True, nogil=True)
def ascent_rounds(n, eu, ev, d, rounds, decay, pi, vprev, best, track):
    """``rounds`` rounds of the Held-Karp subgradient ascent on the 1-tree bound.

    Resumable, so that the caller can run the ascent in chunks and fit it to a deadline:
    the state is pi (float64 (n,), the node penalties), vprev (float64 (n,), the previous
    subgradient), best (float64 (n,), the penalties of the best bound) and track (float64
    (2,): the step in length units, multiplied by ``decay`` every round, and the best
    bound, -inf at the start). Pool edges: eu, ev int32 (m,), lengths d float64 (m,).
    Returns (status, rounds done): status 0 when all ran, 1 when the 1-tree became a
    tour (the bound cannot rise: stop), -1 when the pool is not connected.
    """
    m = eu.shape[0]
    in_tree = np.zeros(m, dtype=np.bool_)
    deg = np.zeros(n, dtype=np.int64)
    w = np.empty(m)
    t = track[0]
    for r in range(rounds):
        for e in range(m):
            w[e] = d[e] + pi[eu[e]] + pi[ev[e]]
        total, ok = one_tree(n, eu, ev, w, in_tree, deg)
        if not ok:
            return -1, r
        bound = total - 2.0 * pi.sum()
        if bound > track[1]:
            track[1] = bound
            best[:] = pi
        norm = 0
        for i in range(n):
            norm += (deg[i] - 2) * (deg[i] - 2)
        if norm == 0:
            track[0] = t
            return 1, r + 1
        for i in range(n):
            v = deg[i] - 2.0
            pi[i] += t * (0.7 * v + 0.3 * vprev[i])
            vprev[i] = v
        t *= decay
    track[0] = t
    return 0, rounds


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
    kruskal(n, eu, ev, w, in_tree, deg)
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
            key[s] = alpha[e] + TIE_BREAK * d[e]
        order = np.argsort(key)[:k]
        dd = np.empty(order.shape[0])
        for s in range(order.shape[0]):
            dd[s] = d[slot_edge[lo + order[s]]]
        o2 = np.argsort(dd)
        for s in range(order.shape[0]):
            out[i, s] = indices[lo + order[o2[s]]]
    return out
