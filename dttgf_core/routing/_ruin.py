"""Numba kernels of the routing stage's ruin-and-recreate search (docs/decisions.md §40).

Slack induction by string removals (SISR, Christiaens and Vanden Berghe 2020), on the
node arrays of :mod:`._kernels` (customers 0..m-1, route r's head ``m + 2r`` and tail
``m + 2r + 1``): an iteration removes a few strings of consecutive customers from routes
near a random customer, puts each removed customer back at its cheapest feasible place
next to one of its candidates (or alone in an empty route), re-runs the inter-route
search (:func:`._kernels.inter_search`) from the customers it moved only, and keeps the
result under a simulated-annealing threshold. Ranges and waypoint caps are hard
throughout, so every state is a feasible plan. An iteration costs O(strings x route +
removed x candidates) plus its local search, never O(m) except the two arrays copied to
undo it (O(N) memcpy).

Random numbers come from an explicit Taus88 state (:mod:`dttgf_core._kernels.rng`).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from dttgf_core._kernels.rng import rand, randint
from dttgf_core.routing._kernels import inter_search, nd, rebuild_route


@nb.njit(cache=True)
def _unlink_string(nxt, prv, u, L, removed, nrem, rem_list):
    """Remove up to L customers from u's route starting at u (following nxt), stopping at
    the tail; append them to rem_list; returns the new count."""
    m = removed.shape[0]
    p = u
    for _ in range(L):
        if p >= m:
            break
        q = nxt[p]
        a = prv[p]
        nxt[a] = q
        prv[q] = a
        removed[p] = 1
        rem_list[nrem] = p
        nrem += 1
        p = q
    return nrem


@nb.njit(cache=True)
def _strings(nxt, prv, rid, rsize, wide, removed, rstamp, st, c, n_str, max_len, state,
             nrem, rem_list):
    """Unlink up to ``n_str`` strings, one a route, from the routes of c and of its wide
    candidates in that order (routes stamped ``st`` are skipped and those ruined are
    stamped): a window of 1..max_len customers holding the candidate. Appends the
    customers to rem_list; returns the new count."""
    m = removed.shape[0]
    K = wide.shape[1]
    done = 0
    for j in range(K + 1):
        if done >= n_str:
            break
        v = c if j == 0 else wide[c, j - 1]
        if removed[v] != 0:
            continue
        r = rid[v]
        if rstamp[r] == st:
            continue
        rstamp[r] = st
        L = 1 + randint(state, min(max_len, rsize[r]))
        # A window of L customers holding v: start up to L - 1 before it.
        back = randint(state, L)
        u = v
        for _b in range(back):
            if prv[u] >= m:
                break
            u = prv[u]
        nrem = _unlink_string(nxt, prv, u, L, removed, nrem, rem_list)
        done += 1
    return nrem


@nb.njit(cache=True)
def _shuffle(a, n, state):
    """Fisher-Yates over a[:n]."""
    for i in range(n - 1, 0, -1):
        j = randint(state, i + 1)
        t = a[i]
        a[i] = a[j]
        a[j] = t


@nb.njit(cache=True)
def _insert_cost(X, Y, free, a, u, b):
    return nd(X, Y, free, a, u) + nd(X, Y, free, u, b) - nd(X, Y, free, a, b)


@nb.njit(cache=True)
def _place(X, Y, free, nxt, prv, rid, rlen, rsize, rmaxd, rmaxs, wide, removed, u, blink,
           scan, open_new, rstamp, st, tol, state):
    """The cheapest feasible place (a, b) for customer u: next to one of its wide
    candidates still in a route (each place skipped with chance ``blink``); with
    ``scan``, failing that, any place of any route with room (O(m)); failing that, alone
    in the cheapest empty route, any (``open_new`` 1) or one this iteration emptied
    (``rstamp[r] == st``, ``open_new`` 2). (-1, -1) when there is none."""
    m = wide.shape[0]
    K = wide.shape[1]
    R = rlen.shape[0]
    best = np.inf
    ba = -1
    bb = -1
    for j in range(K):
        w = wide[u, j]
        if removed[w] != 0:
            continue
        r = rid[w]
        if rsize[r] + 1 > rmaxs[r]:
            continue
        for side in range(2):
            a = prv[w] if side == 0 else w
            b = w if side == 0 else nxt[w]
            d = _insert_cost(X, Y, free, a, u, b)
            if d < best and rlen[r] + d <= rmaxd[r] * (1.0 + tol):
                if blink > 0.0 and rand(state) < blink:
                    continue
                best = d
                ba = a
                bb = b
    if ba < 0 and scan != 0:
        # Every place of every route with room, before a new route is opened.
        for r in range(R):
            if rsize[r] == 0 or rsize[r] + 1 > rmaxs[r]:
                continue
            a = m + 2 * r
            while a != m + 2 * r + 1:
                b = nxt[a]
                d = _insert_cost(X, Y, free, a, u, b)
                if d < best and rlen[r] + d <= rmaxd[r] * (1.0 + tol):
                    best = d
                    ba = a
                    bb = b
                a = b
    if ba < 0 and open_new != 0:
        # No place next to a candidate: an empty route, the cheapest.
        for r in range(R):
            if rsize[r] != 0 or (open_new == 2 and rstamp[r] != st):
                continue
            h = m + 2 * r
            # An empty route counts 0 (it is not flown), not its start-to-end
            # leg: with a fixed end the route's whole length is the cost.
            d = nd(X, Y, free, h, u) + nd(X, Y, free, u, h + 1)
            if d < best and d <= rmaxd[r] * (1.0 + tol) and rmaxs[r] >= 1:
                best = d
                ba = h
                bb = h + 1
    return ba, bb


@nb.njit(cache=True)
def lns(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize, rveh, rmaxd, rmaxs, W, touched,
        neigh, wide, queue, inq, qs, buf1, buf2, moves_on, intra, oropt, iters, temp, max_strings,
        max_len, blink, route_p, scan, ls_p, tol, eps, state, best_nxt, totals, stats, save_nxt,
        save_prv, removed, rem_list, rstamp, stamp):
    """``iters`` ruin-and-recreate iterations (see the module docstring) at temperature
    ``temp`` (a length; a worse plan is kept when its excess is below ``-temp ln U``).

    Args: the node and route arrays of :func:`._kernels.inter_search` (min_total, hard
        ranges), including empty routes to open; neigh int32 (m, k) the local search's
        candidates; wide int32 (m, K) the ruin's and the recreate's candidates (K >= k);
        moves_on, intra, oropt: the local search's moves, as in ``inter_search``;
        max_strings, max_len: up to that many strings of up to that many customers;
        blink: the chance of skipping a place while recreating (SISR's blinks);
        route_p: the chance that an iteration removes, instead, the whole of the
        smallest route among the random customer's (its own and its wide candidates');
        scan: 1 to look for a place in every route with room, all positions, before
        opening an empty route when no candidate's neighbourhood has one (O(m) then);
        ls_p: the chance that the recreated plan gets the local search;
        state int64 (3,) the RNG; best_nxt int32 (N,) receives the best plan's nxt;
        totals float64 (2,) [current, best], updated; stats int64 (3,) += [accepted,
        improving the best, failed recreates]; save_nxt, save_prv int32 (N,), removed
        int32 (m,) zeros, rem_list int32 (m,), rstamp int64 (R,), stamp int64 (1,):
        scratch kept between calls.
    """
    m = neigh.shape[0]
    k = neigh.shape[1]
    K = wide.shape[1]
    R = rlen.shape[0]
    for _ in range(iters):
        save_nxt[:] = nxt
        save_prv[:] = prv
        stamp[0] += 1
        st = stamp[0]
        # Ruin: strings from distinct routes, in the order of a random customer's wide
        # candidates (itself first).
        c = randint(state, m)
        n_str = 1 + randint(state, max_strings)
        nrem = 0
        if route_p > 0.0 and rand(state) < route_p:
            # Route removal: the one way the plan loses a route in a single step, which
            # string removals of <= max_len rarely reach when routes are long.
            br = rid[c]
            for j in range(K):
                r = rid[wide[c, j]]
                if rsize[r] < rsize[br]:
                    br = r
            rstamp[br] = st
            nrem = _unlink_string(nxt, prv, nxt[m + 2 * br], rsize[br], removed, nrem,
                                  rem_list)
            n_str = 0
        nrem = _strings(nxt, prv, rid, rsize, wide, removed, rstamp, st, c, n_str, max_len,
                        state, nrem, rem_list)
        for i in range(R):
            if rstamp[i] == st:
                rebuild_route(X, Y, free, nxt, rid, pos, cum, rlen, rsize, m, i)
        # Recreate: a random order, or the farthest from its start first.
        if rand(state) < 0.5:
            _shuffle(rem_list, nrem, state)
        else:
            # Route 0's head stands for every start (one start in the cases this serves).
            for i in range(1, nrem):
                x = rem_list[i]
                dx = nd(X, Y, free, m, x)
                j2 = i - 1
                while j2 >= 0 and nd(X, Y, free, m, rem_list[j2]) < dx:
                    rem_list[j2 + 1] = rem_list[j2]
                    j2 -= 1
                rem_list[j2 + 1] = x
        failed = False
        for i in range(nrem):
            u = rem_list[i]
            ba, bb = _place(X, Y, free, nxt, prv, rid, rlen, rsize, rmaxd, rmaxs, wide,
                            removed, u, blink, scan, 1, rstamp, st, tol, state)
            if ba < 0:
                failed = True
                break
            nxt[ba] = u
            prv[u] = ba
            nxt[u] = bb
            prv[bb] = u
            removed[u] = 0
            r = rid[ba] if ba < m else (ba - m) // 2
            rebuild_route(X, Y, free, nxt, rid, pos, cum, rlen, rsize, m, r)
            rstamp[r] = st
        if not failed and (ls_p >= 1.0 or rand(state) < ls_p):
            qs[0] = 0
            qs[1] = 0
            for i in range(nrem):
                u = rem_list[i]
                for x in (u, prv[u], nxt[u]):
                    if x < m and inq[x] == 0:
                        inq[x] = 1
                        queue[(qs[0] + qs[1]) % m] = x
                        qs[1] += 1
            for r in range(R):
                touched[r] = 0
            inter_search(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize, rveh, rmaxd,
                         rmaxs, W, touched, neigh, queue, inq, qs, buf1, buf2, 0,
                         moves_on, intra, oropt, 50 * (nrem + 1) * k, eps, tol, -1.0)
            while qs[1] > 0:
                inq[queue[qs[0]]] = 0
                qs[0] = (qs[0] + 1) % m
                qs[1] -= 1
            for r in range(R):
                if touched[r] != 0:
                    rstamp[r] = st
        total = 0.0
        for r in range(R):
            total += rlen[r]
        keep = False
        if not failed:
            if total < totals[0] - eps:
                keep = True
            elif temp > 0.0:
                keep = total - totals[0] < -temp * math.log(1.0 - rand(state))
        if keep:
            totals[0] = total
            stats[0] += 1
            if total < totals[1] - eps:
                totals[1] = total
                best_nxt[:] = nxt
                stats[1] += 1
        else:
            if failed:
                stats[2] += 1
            for i in range(nrem):
                removed[rem_list[i]] = 0
            nxt[:] = save_nxt
            prv[:] = save_prv
            for r in range(R):
                if rstamp[r] == st:
                    rebuild_route(X, Y, free, nxt, rid, pos, cum, rlen, rsize, m, r)
    return 0


@nb.njit(cache=True)
def fleet_min(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize, rmaxd, rmaxs, wide, iters,
              max_strings, max_len, blink, route_p, scan, tol, state, absn, pool, npool, best_nxt,
              stats, save_nxt, save_prv, save_pool, removed, rem_list, rstamp, stamp):
    """``iters`` iterations of fleet minimisation (SISR's, Christiaens and Vanden Berghe
    2020, section 6): customers left out of every route wait in a pool, an iteration
    ruins strings near a random customer (a pool customer half the time, to make room
    where it is lacking), or in a share ``route_p`` the smallest route near it, and
    recreates with the pool, opening no route but one it emptied, leaving out whom it
    cannot place. The result is kept when fewer customers are left out, or when
    the ones left out have been absent fewer iterations in all (absn, each pool
    customer's count, grows every iteration: the hard ones come to be placed first).
    When the pool empties the plan is the best so far (best_nxt, stats[0] += 1) and the
    route whose customers have the fewest absences (the fewest customers on a tie) goes
    to the pool.

    Args: the node and route arrays of :func:`lns`, with no empty route; wide int32
        (m, K) the candidates; absn int64 (m,), pool int32 (m,), npool int64 (1,): the
        absences and the pool, kept between calls; best_nxt int32 (N,) receives the
        best plan's nxt; stats int64 (2,) += [routes removed for good, accepted];
        save_nxt, save_prv int32 (N,), save_pool int32 (m,), removed int32 (m,) (1 for
        the pool's customers), rem_list int32 (m,), rstamp int64 (R,), stamp int64 (1,):
        scratch.
    """
    m = wide.shape[0]
    K = wide.shape[1]
    R = rlen.shape[0]
    for _ in range(iters):
        if npool[0] == 0:
            best_nxt[:] = nxt
            stats[0] += 1
            br = -1
            bs = 0
            bz = 0
            for r in range(R):
                if rsize[r] == 0:
                    continue
                s = 0
                p = nxt[m + 2 * r]
                while p < m:
                    s += absn[p]
                    p = nxt[p]
                if br < 0 or s < bs or (s == bs and rsize[r] < bz):
                    br = r
                    bs = s
                    bz = rsize[r]
            if br < 0:
                return 0
            n0 = _unlink_string(nxt, prv, nxt[m + 2 * br], rsize[br], removed, 0, rem_list)
            for i in range(n0):
                pool[i] = rem_list[i]
            npool[0] = n0
            rebuild_route(X, Y, free, nxt, rid, pos, cum, rlen, rsize, m, br)
        save_nxt[:] = nxt
        save_prv[:] = prv
        n_old = npool[0]
        old_abs = 0
        for i in range(n_old):
            save_pool[i] = pool[i]
            rem_list[i] = pool[i]
            old_abs += absn[pool[i]]
        stamp[0] += 1
        st = stamp[0]
        c = pool[randint(state, n_old)] if rand(state) < 0.5 else randint(state, m)
        n_str = 1 + randint(state, max_strings)
        nrem = n_old
        if route_p > 0.0 and rand(state) < route_p:
            # The smallest route near c, whole: the recreate may rebuild it around
            # another customer (it may reopen a route this iteration emptied), the one
            # way a far customer finds a route once the near ones are full.
            br = -1
            for j in range(K + 1):
                v = c if j == 0 else wide[c, j - 1]
                if removed[v] != 0:
                    continue
                r = rid[v]
                if br < 0 or rsize[r] < rsize[br]:
                    br = r
            if br >= 0:
                rstamp[br] = st
                nrem = _unlink_string(nxt, prv, nxt[m + 2 * br], rsize[br], removed, nrem,
                                      rem_list)
                n_str = 0
        nrem = _strings(nxt, prv, rid, rsize, wide, removed, rstamp, st, c, n_str, max_len,
                        state, nrem, rem_list)
        for i in range(R):
            if rstamp[i] == st:
                rebuild_route(X, Y, free, nxt, rid, pos, cum, rlen, rsize, m, i)
        # Recreate: a random order, or the longest absent first.
        if rand(state) < 0.5:
            _shuffle(rem_list, nrem, state)
        else:
            for i in range(1, nrem):
                x = rem_list[i]
                j2 = i - 1
                while j2 >= 0 and absn[rem_list[j2]] < absn[x]:
                    rem_list[j2 + 1] = rem_list[j2]
                    j2 -= 1
                rem_list[j2 + 1] = x
        n_new = 0
        new_abs = 0
        for i in range(nrem):
            u = rem_list[i]
            ba, bb = _place(X, Y, free, nxt, prv, rid, rlen, rsize, rmaxd, rmaxs, wide,
                            removed, u, blink, scan, 2, rstamp, st, tol, state)
            if ba < 0:
                pool[n_new] = u
                n_new += 1
                new_abs += absn[u]
                continue
            nxt[ba] = u
            prv[u] = ba
            nxt[u] = bb
            prv[bb] = u
            removed[u] = 0
            r = rid[ba]
            rebuild_route(X, Y, free, nxt, rid, pos, cum, rlen, rsize, m, r)
            rstamp[r] = st
        if n_new < n_old or new_abs < old_abs:
            npool[0] = n_new
            stats[1] += 1
        else:
            for i in range(nrem):
                removed[rem_list[i]] = 0
            for i in range(n_old):
                pool[i] = save_pool[i]
                removed[pool[i]] = 1
            npool[0] = n_old
            nxt[:] = save_nxt
            prv[:] = save_prv
            for r in range(R):
                if rstamp[r] == st:
                    rebuild_route(X, Y, free, nxt, rid, pos, cum, rlen, rsize, m, r)
        for i in range(npool[0]):
            absn[pool[i]] += 1
    return 0
