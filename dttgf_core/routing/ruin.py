"""Ruin and recreate over a fleet's routes: string removals under simulated annealing
(SISR, Christiaens and Vanden Berghe 2020; docs/decisions.md §40).

min_total with hard ranges and waypoint caps: every iteration removes a few strings of
consecutive customers from routes near a random customer, puts each back at its cheapest
feasible place next to one of its ``wide_k`` nearest customers (or alone in an empty
route); a few iterations remove a whole route instead, and a customer with no room near
its candidates looks in every route before a new one is opened (§41). It then runs the
inter-route search (relocate, swap, 2-opt*, or-opt, intra-route moves) from the
customers it moved. The result is kept when it is shorter, or longer by
less than ``-T ln U`` (T the temperature, falling geometrically from ``hot`` to
``cold`` over the budget). The best plan seen is returned. Each iteration is local, so
many thousands of them fit where the genetic search makes a few hundred children
(:func:`~dttgf_core.routing.fleet.plan_fleet` picks one of the two); the kernels are in
:mod:`._ruin`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from dttgf_core._lazy import lazy_module
from dttgf_core.callbacks import SearchContext
from dttgf_core.graph import knn_lists
from dttgf_core.routing.moves import RouteSet, _nodes
from dttgf_core.routing.split import RANGE_TOL

_k = lazy_module("dttgf_core.routing._kernels")
_r = lazy_module("dttgf_core.routing._ruin")
_rng = lazy_module("dttgf_core._kernels.rng")

# Iterations per kernel call between deadline and cancel polls.
CHUNK = 200


@dataclass(frozen=True)
class RuinResult:
    """routes: the best plan's customer sequences (int64 arrays, the route order of the
    input, some possibly empty); total: its summed length; iterations, accepted,
    improved (the best), failed (a customer found no feasible place; undone)."""

    routes: list[np.ndarray]
    total: float
    iterations: int
    accepted: int
    improved: int
    failed: int


def ruin_recreate(xy: np.ndarray, rs: RouteSet, *, iters: int | None,
                  deadline: float | None, ctx: SearchContext, eps: float, k: int = 12,
                  wide_k: int = 40, hot: float = 0.0, cold: float = 0.0,
                  strings: int = 3, length: int = 10, blink: float = 0.01,
                  route_share: float = 0.0, scan: bool = False, ls_share: float = 1.0,
                  switches: tuple[bool, bool, bool] = (True, True, True),
                  intra: bool = True, oropt: int = 0, seed: int = 0) -> RuinResult:
    """Improve ``rs`` (min_total, hard limits) by ruin and recreate until ``iters``
    iterations, the ``deadline`` (monotonic) or a cancel, whichever comes first (at
    least one of ``iters`` and ``deadline`` must be given).

    xy: float64 (m, 2), the customers. ``rs``'s routes must meet their limits and should
    include a few empty routes for the recreate to open (the caller's choice of how
    many). hot, cold: the temperatures (lengths) at the start and at the end of the
    budget; 0 accepts improvements only. strings, length: up to that many strings of up
    to that many customers each are removed; blink: the chance of skipping a place in the
    recreate. route_share: the share of iterations that remove, instead of strings, the
    smallest route near a random customer. scan: when no place next to a customer's
    candidates has room, look in every route with room before opening an empty one.
    ls_share: the share of iterations whose recreated plan gets the local search.
    switches, intra, oropt: the local search's moves, as in
    :func:`~dttgf_core.routing.moves.inter_route_search`. seed: the kernel's RNG stream
    (the same arguments and ``iters`` give the same routes).
    """
    if iters is None and deadline is None:
        raise ValueError("ruin_recreate needs iters or a deadline")
    if strings < 1 or length < 1 or not 0.0 <= blink < 1.0 \
            or not 0.0 <= route_share <= 1.0 or not 0.0 <= ls_share <= 1.0:
        raise ValueError(f"strings and length must be >= 1, blink in [0, 1), route_share "
                         f"and ls_share in [0, 1], got {strings}, {length}, {blink}, "
                         f"{route_share}, {ls_share}")
    if hot < 0.0 or cold < 0.0 or (hot > 0.0) != (cold > 0.0):
        raise ValueError(f"hot and cold must both be > 0 or both 0, got {hot}, {cold}")
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    m = xy.shape[0]
    R = len(rs.routes)
    if m < 2 or R < 1:
        return RuinResult([r.copy() for r in rs.routes], 0.0, 0, 0, 0, 0)
    X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize = _nodes(xy, rs)
    rveh = np.ascontiguousarray(rs.vehicle, dtype=np.int32)
    maxd = np.ascontiguousarray(rs.maxd, dtype=np.float64)
    maxs = np.ascontiguousarray(rs.maxs, dtype=np.int64)
    W = np.bincount(rveh, weights=rlen, minlength=rs.n_vehicles).astype(np.float64)
    kk = min(k, m - 1)
    # One k-d tree query: the local search's candidates are the nearest of the wide ones.
    wide = knn_lists(xy, max(kk, min(wide_k, m - 1)))
    neigh = np.ascontiguousarray(wide[:, :kk])
    N = nxt.shape[0]
    total = float(rlen.sum())
    totals = np.array([total, total])
    best_nxt = nxt.copy()
    stats = np.zeros(3, np.int64)
    state = _rng.seed_state(np.int64(seed), np.int64(7))
    scratch = (np.empty(N, np.int32), np.empty(N, np.int32), np.zeros(m, np.int32),
               np.empty(m, np.int32), np.zeros(R, np.int64), np.zeros(1, np.int64))
    queue = np.zeros(m, np.int32)
    inq = np.zeros(m, np.int32)
    qs = np.zeros(2, np.int64)
    buf1 = np.empty(m + max(oropt, 0) + 1, np.int32)
    buf2 = np.empty(m + max(oropt, 0) + 1, np.int32)
    on = np.array(switches, dtype=np.int32)
    touched = np.zeros(R, np.int32)
    begin = time.monotonic()
    span = None if deadline is None else max(deadline - begin, 1e-9)
    done = 0
    while not ctx.should_stop():
        if iters is not None and done >= iters:
            break
        now = time.monotonic()
        if deadline is not None and now >= deadline:
            break
        # The budget's share spent so far: by the clock when there is a deadline.
        frac = (now - begin) / span if span is not None else done / max(iters or 1, 1)
        temp = hot * (cold / hot) ** min(frac, 1.0) if hot > 0.0 else 0.0
        n_it = CHUNK if iters is None else min(CHUNK, iters - done)
        _r.lns(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize, rveh, maxd, maxs, W,
               touched, neigh, wide, queue, inq, qs, buf1, buf2, on, int(intra), int(oropt), n_it,
               float(temp), int(strings), int(length), float(blink),
               float(route_share), int(scan), float(ls_share), RANGE_TOL, float(eps),
               state, best_nxt, totals, stats, *scratch)
        done += n_it
    out = np.empty(m, np.int32)
    offs = np.empty(R + 1, np.int64)
    _k.extract_routes(best_nxt, m, R, out, offs)
    routes = [out[offs[r]:offs[r + 1]].astype(np.int64) for r in range(R)]
    return RuinResult(routes, float(totals[1]), done, int(stats[0]), int(stats[1]),
                      int(stats[2]))


@dataclass(frozen=True)
class FleetMinResult:
    """routes: the plan with the fewest routes that served every customer (int64
    customer sequences, the route order of the input, some possibly empty); removed:
    routes it did without, against the input; iterations, accepted."""

    routes: list[np.ndarray]
    removed: int
    iterations: int
    accepted: int


def fleet_minimise(xy: np.ndarray, rs: RouteSet, *, iters: int | None,
                   deadline: float | None, ctx: SearchContext, wide_k: int = 40,
                   strings: int = 3, length: int = 10, blink: float = 0.01,
                   route_share: float = 0.0, scan: bool = False, stall: int | None = None,
                   seed: int = 0) -> FleetMinResult:
    """Take routes out of ``rs`` (hard limits) by SISR's fleet minimisation
    (:func:`._ruin.fleet_min`) until ``iters`` iterations, the ``deadline`` (monotonic) or
    a cancel, whichever comes first (at least one of ``iters`` and ``deadline``).

    xy: float64 (m, 2), the customers; ``rs``'s routes must meet their limits. The length
    plays no part beyond the recreate's cheapest places: the plan returned is the last
    that served every customer, for :func:`ruin_recreate` to shorten. strings, length,
    blink, route_share, scan: as in :func:`ruin_recreate`. stall: stop after that many
    iterations (rounded up to the kernel's chunk) without a route taken out, as the
    pool then rarely empties again and the time is worth more to the ruin and
    recreate (None: no such stop). seed: the kernel's RNG stream (the same
    arguments and ``iters`` give the same routes).
    """
    if iters is None and deadline is None:
        raise ValueError("fleet_minimise needs iters or a deadline")
    if strings < 1 or length < 1 or not 0.0 <= blink < 1.0 \
            or not 0.0 <= route_share <= 1.0:
        raise ValueError(f"strings and length must be >= 1, blink in [0, 1) and "
                         f"route_share in [0, 1], got {strings}, {length}, {blink}, "
                         f"{route_share}")
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    m = xy.shape[0]
    R = len(rs.routes)
    before = sum(1 for r in rs.routes if r.shape[0] > 0)
    if m < 2 or before < 2:
        return FleetMinResult([r.copy() for r in rs.routes], 0, 0, 0)
    X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize = _nodes(xy, rs)
    maxd = np.ascontiguousarray(rs.maxd, dtype=np.float64)
    maxs = np.ascontiguousarray(rs.maxs, dtype=np.int64)
    wide = knn_lists(xy, max(1, min(wide_k, m - 1)))
    N = nxt.shape[0]
    best_nxt = nxt.copy()
    stats = np.zeros(2, np.int64)
    state = _rng.seed_state(np.int64(seed), np.int64(11))
    absn = np.zeros(m, np.int64)
    pool = np.zeros(m, np.int32)
    npool = np.zeros(1, np.int64)
    scratch = (np.empty(N, np.int32), np.empty(N, np.int32), np.empty(m, np.int32),
               np.zeros(m, np.int32), np.empty(m, np.int32), np.zeros(R, np.int64),
               np.zeros(1, np.int64))
    done = 0
    last = (0, 0)  # (routes taken out, at iteration)
    while not ctx.should_stop():
        if iters is not None and done >= iters:
            break
        if deadline is not None and time.monotonic() >= deadline:
            break
        if stats[0] > last[0]:
            last = (int(stats[0]), done)
        elif stall is not None and done - last[1] >= stall:
            break
        n_it = CHUNK if iters is None else min(CHUNK, iters - done)
        _r.fleet_min(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize, maxd, maxs, wide,
                     n_it, int(strings), int(length), float(blink), float(route_share),
                     int(scan), RANGE_TOL,
                     state, absn, pool, npool, best_nxt, stats, *scratch)
        done += n_it
    if npool[0] == 0:
        best_nxt[:] = nxt
        stats[0] += 1
    out = np.empty(m, np.int32)
    offs = np.empty(R + 1, np.int64)
    _k.extract_routes(best_nxt, m, R, out, offs)
    routes = [out[offs[r]:offs[r + 1]].astype(np.int64) for r in range(R)]
    after = sum(1 for r in routes if r.shape[0] > 0)
    return FleetMinResult(routes, before - after, done, int(stats[1]))
