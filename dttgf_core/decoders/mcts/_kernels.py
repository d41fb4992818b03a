"""Numba kernels of the `mcts` decoder (private; driven by :mod:`dttgf_core.decoders.mcts`).

Shared layout (n nodes, ``cap`` candidate slots per node):

* ``cand`` int32 (n, cap): candidate neighbours of each node, highest P first,
  -1 past ``ncand[i]`` (int32 (n,)).
* ``twin`` int32 (n, cap): the slot of i in row ``cand[i, s]``, or -1 when the
  edge is a candidate of i only; lets the hot loop update both directions in O(1).
* ``W`` float64 (n, cap) edge weights, ``Wsum`` float64 (n,) their row sums,
  ``Q`` int32 (n, cap) edge visit counts, ``Qis`` float64 (n, cap) their
  1/sqrt(Q + 1), kept beside Q so the hot loop draws without a square root per
  candidate, ``M`` int64 (n,) node visit counts.
* Tours are int32 (n,) with an int64 (n,) position index (pos[tour[i]] = i).

Kernels that draw random numbers take an int64 (3,) RNG state
(:mod:`dttgf_core._kernels.rng`) that they advance in place, so each search owns its
stream and a result depends only on the arguments. W-biased tours are drawn by the
decoders' one sampler (:func:`dttgf_core.decoders._kernels.construct.sample_tour`) over
ravelled views of ``cand`` and ``W``; reversals are the shared
:func:`dttgf_core._kernels.tour.reverse`.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from dttgf_core._kernels import GAIN_EPS
from dttgf_core._kernels.rng import rand, randint
from dttgf_core._kernels.tour import dist, no_journal, reverse

# W / mean(W) of a row whose weights are all equal is 1 up to rounding; without
# the slack such rows would lose every candidate to the Z >= 1 filter.
Z_SLACK = 1e-9


@nb.njit(cache=True)
def _flip(tour, pos, n, i, j):
    """The shared shorter-side reversal of the cyclic range i..j, unjournaled. Returns
    the swaps made, which the chunk budget counts as work."""
    inner = (j - i) % n + 1
    reverse(tour, pos, n, i, j, no_journal(), 0)
    return min(inner, n - inner) // 2


@nb.njit(cache=True, nogil=True)
def build_candidates(indptr, indices, slot_p, knn, cap, min_cand, p_min):
    """Candidate lists from a heatmap CSR, padded with nearest neighbours.

    Args:
        indptr/indices: int32 CSR of the heatmap support; slot_p: float64 (2m,) P per slot;
        knn: int32 (n, k) nearest neighbours, nearest first; cap: row width;
        min_cand: rows with fewer heatmap candidates are padded up to this many
            from ``knn``; p_min: the smallest P that makes an edge a candidate.
    Returns (cand int32 (n, cap), ncand int32 (n,), p float64 (n, cap) the P of
    each slot (0 for padding outside the heatmap), twin int32 (n, cap)).
    """
    n = indptr.shape[0] - 1
    cand = np.full((n, cap), -1, dtype=np.int32)
    ncand = np.zeros(n, dtype=np.int32)
    p = np.zeros((n, cap), dtype=np.float64)
    want = min(min_cand, cap)
    for i in range(n):
        lo = indptr[i]
        hi = indptr[i + 1]
        cnt = 0
        for t in range(lo, hi):
            if slot_p[t] >= p_min:
                cnt += 1
        keys = np.empty(cnt, dtype=np.float64)
        slots = np.empty(cnt, dtype=np.int64)
        c = 0
        for t in range(lo, hi):
            if slot_p[t] >= p_min:
                keys[c] = -slot_p[t]
                slots[c] = t
                c += 1
        # Stable, so equal P keeps the CSR's nearest-first order.
        order = np.argsort(keys, kind="mergesort")
        k = 0
        for r in range(min(cnt, cap)):
            t = slots[order[r]]
            cand[i, k] = indices[t]
            p[i, k] = slot_p[t]
            k += 1
        for r in range(knn.shape[1]):
            if k >= want:
                break
            j = knn[i, r]
            dup = False
            for s in range(k):
                if cand[i, s] == j:
                    dup = True
                    break
            if dup:
                continue
            pj = 0.0
            for t in range(lo, hi):
                if indices[t] == j:
                    pj = slot_p[t]
                    break
            cand[i, k] = j
            p[i, k] = pj
            k += 1
        ncand[i] = k
    twin = np.full((n, cap), -1, dtype=np.int32)
    for i in range(n):
        for s in range(ncand[i]):
            j = cand[i, s]
            for t in range(ncand[j]):
                if cand[j, t] == i:
                    twin[i, s] = t
                    break
    return cand, ncand, p, twin


@nb.njit(cache=True, inline="always")
def _bump(cand, ncand, W, Wsum, x, y, inc):
    """Add ``inc`` to W on edge (x, y), in every row that lists it."""
    for s in range(ncand[x]):
        if cand[x, s] == y:
            W[x, s] += inc
            Wsum[x] += inc
            break
    for s in range(ncand[y]):
        if cand[y, s] == x:
            W[y, s] += inc
            Wsum[y] += inc
            break


@nb.njit(cache=True, nogil=True)
def two_opt_w(coords, cand, ncand, W, Wsum, tour, pos, queue, inq, qstate, length, beta,
              work_budget):
    """2-opt over the candidate lists; each move adds β(e^{Δ/L} − 1) to W on its new edges.

    ``tour``/``pos`` are improved in place. Candidate rows are sorted by P, not
    distance, so a row is scanned in full (no nearest-first cut-off). Nodes to
    scan wait in a FIFO (don't-look bits) that persists between calls, so a
    search cut into many small calls still makes progress:
    queue int64 (n,), inq bool (n,), qstate int64 (2,) = (head, size); start
    with every node queued (:func:`two_opt_queue`).
    Args:
        length: the closed length of ``tour``; work_budget: stop after about
            this many units (candidate scans plus reversal swaps).
    Returns (finished, new length, work done): finished is True at a 2-opt
    local optimum, False when the budget ran out first (call again to continue).
    """
    n = tour.shape[0]
    if n < 4:
        return True, length, 0
    head = qstate[0]
    size = qstate[1]
    work = 0
    L = length
    while size > 0:
        if work >= work_budget:
            qstate[0] = head
            qstate[1] = size
            return False, L, work
        a = queue[head]
        improved = False
        for direction in range(2):
            pa = pos[a]
            b = tour[(pa + 1) % n] if direction == 0 else tour[(pa - 1) % n]
            d_ab = dist(coords, a, b)
            work += ncand[a]
            for s in range(ncand[a]):
                c = cand[a, s]
                g1 = d_ab - dist(coords, a, c)
                if g1 <= GAIN_EPS:
                    continue
                pc = pos[c]
                d = tour[(pc + 1) % n] if direction == 0 else tour[(pc - 1) % n]
                if c == b or d == a:
                    continue
                delta = g1 + dist(coords, c, d) - dist(coords, b, d)
                if delta > GAIN_EPS:
                    inc = beta * (np.exp(delta / L) - 1.0)
                    if direction == 0:
                        work += _flip(tour, pos, n, pos[b], pos[c])
                    else:
                        work += _flip(tour, pos, n, pos[c], pos[b])
                    L -= delta
                    _bump(cand, ncand, W, Wsum, a, c, inc)
                    _bump(cand, ncand, W, Wsum, b, d, inc)
                    for x in (b, c, d):
                        if not inq[x]:
                            inq[x] = True
                            queue[(head + size) % n] = x
                            size += 1
                    improved = True
                    break
            if improved:
                break
        if not improved:
            head = (head + 1) % n
            size -= 1
            inq[a] = False
    qstate[0] = head
    qstate[1] = 0
    return True, L, work


@nb.njit(cache=True, nogil=True)
def two_opt_queue(tour, queue, inq, qstate):
    """Queue every node of ``tour`` for :func:`two_opt_w`."""
    n = tour.shape[0]
    for i in range(n):
        queue[i] = tour[i]
        inq[i] = True
    qstate[0] = 0
    qstate[1] = n


@nb.njit(cache=True, nogil=True)
def mcts_chunk(coords, cand, ncand, twin, W, Wsum, Q, Qis, M, tour, pos, step, length,
               alpha, beta, max_depth, step_samples, first_gain, both_ends, gain_prune,
               work_budget, state):
    """Sample k-opt actions on ``tour`` for about ``work_budget`` units of work.

    One action (Fu et al. 2021): pick a₁ at random and drop its tour edge
    (a₁, b₁), b₁ = succ(a₁) (or, with ``both_ends``, pred(a₁) half the time);
    from the free end bᵢ draw aᵢ₊₁ among bᵢ's candidates with potential
    Z = W/Ω + α·sqrt(ln(Mᵢ+1)/(Qᵢⱼ+1)) ≥ 1 (Ω: mean W of the n-entry row), ∝ Z; drop
    (bᵢ₊₁, aᵢ₊₁) with bᵢ₊₁ the neighbour that keeps a Hamiltonian path; closing
    (bᵢ₊₁, a₁) gives a tour at every depth. The action is evaluated on the
    unchanged tour through a list of virtual prefix reversals (all reversed
    ranges start right after a₁, so a node's position costs O(depth)), and the
    prefix with the best closing gain is applied with real reversals only when
    that gain is positive.

    A *step* draws actions until one improves, at most ``step_samples``; an
    improvement adds β(e^{Δ/L} − 1) to W on the added edges and starts a new
    step. ``step`` int64 (1,) carries the current step's draw count between calls.
    ``first_gain``: close the action at the first positive gain (Fu et al.'s
    code); otherwise keep extending while the open gain exceeds the best
    closing gain so far, up to ``max_depth``. ``gain_prune``: also stop once
    the open gain is <= 0 (Lin–Kernighan's gain criterion).

    ``state`` int64 (3,) is the search's RNG state, advanced in place.

    Returns (improvements, local_opt, new length, work done): local_opt is
    True when a whole step drew no improving action.
    """
    n = tour.shape[0]
    if n < 4:
        return 0, True, length, 0
    cap = cand.shape[1]
    seq = np.empty(2 * max_depth + 2, dtype=np.int64)
    ends = np.empty(max_depth, dtype=np.int64)
    zbuf = np.empty(cap, dtype=np.float64)
    sbuf = np.empty(cap, dtype=np.int64)
    work = 0
    improvements = 0
    L = length
    while work < work_budget:
        t1 = randint(state, n)
        p1 = pos[t1]
        # Which end of a₁'s tour edge is dropped: Fu et al. always take
        # succ(a₁); both ends double the actions reachable from a₁.
        dirn = 1
        if both_ends and rand(state) < 0.5:
            dirn = -1
        cur = tour[(p1 + dirn) % n]
        seq[0] = t1
        seq[1] = cur
        gain = dist(coords, t1, cur)
        k = 0
        best = -np.inf
        best_k = 0
        while k < max_depth:
            nc = ncand[cur]
            # Ω is the mean over the whole row of the n x n W (zero off the
            # candidates), as in Fu et al.: W/Ω ~ n·P then dominates the
            # exploration term, so actions follow the heatmap. A mean over the
            # candidate slots only makes W/Ω ~ 1 and the draws near uniform.
            wsum = Wsum[cur]
            inv_omega = (n - 1) / wsum if wsum > 0.0 else 0.0
            # M counts every expansion of a node, chosen or not: were it
            # counted only on a choice, a node whose above-average edges are
            # all tour edges (the usual case on a good tour) would never
            # choose, so its exploration term would stay 0 for ever.
            M[cur] += 1
            explore = alpha * np.sqrt(np.log(M[cur] + 1.0))
            tot = 0.0
            cnt = 0
            for s in range(nc):
                a = cand[cur, s]
                if a == t1:
                    continue
                z = explore * Qis[cur, s] + W[cur, s] * inv_omega
                if z < 1.0 - Z_SLACK:
                    continue
                zbuf[cnt] = z
                sbuf[cnt] = s
                cnt += 1
                tot += z
            work += nc + 1
            # The virtual succ(bᵢ) makes an empty move. At most one candidate
            # is it, so draw from all and redraw without it if it comes up:
            # the same distribution as excluding it first, but only the drawn
            # node pays for the position lookup through the k reversals.
            qa = -1
            pick = 0
            while cnt > 0:
                r0 = rand(state) * tot
                pick = cnt - 1
                acc = 0.0
                for c in range(cnt):
                    acc += zbuf[c]
                    if acc >= r0:
                        pick = c
                        break
                # Position of the drawn node relative to a₁ after the k
                # virtual reversals.
                q = dirn * (pos[cand[cur, sbuf[pick]]] - p1) - 1
                if q < 0:
                    q += n
                for r in range(k):
                    if q <= ends[r]:
                        q = ends[r] - q
                work += k + 1
                if q != 1:
                    qa = q
                    break
                tot -= zbuf[pick]
                cnt -= 1
                zbuf[pick] = zbuf[cnt]
                sbuf[pick] = sbuf[cnt]
            if qa < 0:
                break
            s = sbuf[pick]
            a = cand[cur, s]
            # bᵢ₊₁ sits just before a; map that position back to the real tour.
            q = qa - 1
            for r in range(k - 1, -1, -1):
                if q <= ends[r]:
                    q = ends[r] - q
            pb = p1 + dirn * (1 + q)
            if pb >= n:
                pb -= n
            elif pb < 0:
                pb += n
            bn = tour[pb]
            Q[cur, s] += 1
            Qis[cur, s] = 1.0 / np.sqrt(Q[cur, s] + 1.0)
            tw = twin[cur, s]
            if tw >= 0:
                Q[a, tw] += 1
                Qis[a, tw] = 1.0 / np.sqrt(Q[a, tw] + 1.0)
            gain += dist(coords, a, bn) - dist(coords, cur, a)
            close = gain - dist(coords, bn, t1)
            ends[k] = qa - 1
            seq[2 * k + 2] = a
            seq[2 * k + 3] = bn
            k += 1
            if close > best:
                best = close
                best_k = k
            cur = bn
            if best > GAIN_EPS and (first_gain or gain <= best):
                break
            # No closing can gain once the open gain is spent, though a deeper
            # step might win it back; LK gives that up, Fu et al. do not.
            if gain_prune and gain <= GAIN_EPS:
                break
        step[0] += 1
        if best > GAIN_EPS:
            for i in range(best_k):
                bi = seq[2 * i + 1]
                bi1 = seq[2 * i + 3]
                # A 2-opt move: drop (a₁, bᵢ), (bᵢ₊₁, aᵢ₊₁); the real tour may
                # read either way round after shorter-side reversals.
                if tour[(pos[t1] + 1) % n] == bi:
                    lo = pos[bi]
                    hi = pos[bi1]
                else:
                    lo = pos[bi1]
                    hi = pos[bi]
                work += _flip(tour, pos, n, lo, hi)
            inc = beta * (np.exp(best / L) - 1.0)
            for i in range(best_k):
                _bump(cand, ncand, W, Wsum, seq[2 * i + 1], seq[2 * i + 2], inc)
            _bump(cand, ncand, W, Wsum, seq[2 * best_k + 1], t1, inc)
            L -= best
            improvements += 1
            step[0] = 0
        elif step[0] >= step_samples:
            step[0] = 0
            return improvements, True, L, work
    return improvements, False, L, work
