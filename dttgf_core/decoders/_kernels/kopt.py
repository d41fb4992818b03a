"""Sequential k-opt moves (k <= 6), LKH's basis move.

A move is searched depth-first over the candidate lists with the positive-gain rule and
checked for feasibility only when it closes, so moves whose intermediate 2-opt steps would
not be tours (which LK chains of flips cannot reach) are found too. A found move is applied
by rewriting every segment but the longest, and journaled as a rewrite whose old contents
go to ``ubuf`` (int32; ubuf[0] holds the fill; see :mod:`dttgf_core._kernels.tour`).
"""

from __future__ import annotations

import numba as nb

from dttgf_core._kernels import GAIN_EPS
from dttgf_core._kernels.tour import dist, pred, succ, undo
from dttgf_core.decoders._kernels.moves import is_added, push


@nb.njit(cache=True)
def kopt_walk(tour, pos, n, t, k, slot, at_slot, key, seg_r, seg_fwd):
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
        key[i] = pos[a] if succ(tour, pos, n, a) == b else pos[b]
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
def kopt_apply(tour, pos, n, t, k, at_slot, seg_r, seg_fwd, ps, pe, jour, jl, ubuf):
    """Apply the feasible move of the last ``kopt_walk``. Returns jl, or -1 when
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
def kopt_dfs(coords, tour, pos, neigh, n, t1, t2, g0, depth, scratch, gbuf, tabu, ntabu,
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
    t1n = succ(tour, pos, n, t1)
    t1p = pred(tour, pos, n, t1)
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
            g1 = g[lev - 1] - dist(coords, a, t3)
            if g1 <= GAIN_EPS:
                idx[lev] = 2 * kc
                continue
            if t3 == succ(tour, pos, n, a) or t3 == pred(tour, pos, n, a):
                idx[lev] += 1
                continue
            g1s[lev] = g1
        else:
            g1 = g1s[lev]
        t4 = succ(tour, pos, n, t3) if x == 0 else pred(tour, pos, n, t3)
        dup = False
        for q in range(2 * lev):
            if t[q] == t3 or t[q] == t4:
                dup = True
                break
        if dup or (ntabu > 0 and is_added(tabu, ntabu, t3, t4)):
            continue
        t[2 * lev] = t3
        t[2 * lev + 1] = t4
        g[lev] = g1 + dist(coords, t3, t4)
        kk = lev + 1
        if t4 != t1n and t4 != t1p:
            gain = g[lev] - dist(coords, t4, t1)
            if gain > GAIN_EPS:
                if kopt_walk(tour, pos, n, t, kk, slot, at_slot, key, seg_r, seg_fwd) == kk:
                    return 1, gain, kk
            elif (want_best and kk == depth and g[lev] > best_g
                  and kopt_walk(tour, pos, n, t, kk, slot, at_slot, key, seg_r,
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
def try_kopt(coords, tour, pos, neigh, n, t1, depth, queue, inq, head, size, jour, jl,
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
        t2 = succ(tour, pos, n, t1) if direction == 0 else pred(tour, pos, n, t1)
        g0 = dist(coords, t1, t2)
        jl0 = jl
        ntabu = 0
        ntouch = 0
        steps = 0
        while True:
            status, val, kk = kopt_dfs(coords, tour, pos, neigh, n, t1, t2, g0, depth,
                                        scratch, gbuf, tabu, ntabu,
                                        can_chain and steps < chain)
            if status == 0:
                break
            kopt_walk(tour, pos, n, t, kk, slot, at_slot, key, seg_r, seg_fwd)
            jl2 = kopt_apply(tour, pos, n, t, kk, at_slot, seg_r, seg_fwd, ps, pe, jour, jl,
                              ubuf)
            if jl2 < 0:
                break
            jl = jl2
            for q in range(2 * kk):
                touch[ntouch] = t[q]
                ntouch += 1
            if status == 1:
                for q in range(ntouch):
                    size = push(queue, inq, head, size, n, touch[q])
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
            undo(tour, pos, n, jour, jl, ubuf, jl0)
            jl = jl0
    return 0.0, size, jl
