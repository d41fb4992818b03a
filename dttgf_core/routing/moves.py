"""Inter-route local search: relocate, swap and 2-opt* between routes; relocate and 2-opt
inside a route, and or-opt of 2..3 customers (docs/decisions.md §27).

Moves are evaluated over k-nearest candidate lists of the customers (``knn_lists``, never
n x n), first improvement, from a queue of active customers: a customer's scan is O(k),
an applied move rewrites its two routes (O(route)). Every route keeps its start and end
(a head and a tail node); 2-opt* exchanges route tails in both orientations (keeping
directions, and reversing: ``head1..a, b..first2`` and ``head2, last1..a', b'..last2``),
which also moves customers between the sorties of one vehicle. Ranges and waypoint caps
are checked exactly on every move. A move is applied when it lowers the objective:
``min_total`` the sum of route lengths, ``min_max`` (longest vehicle workload, total)
lexicographically. A route that loses its last customer costs 0 (it is not flown).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from dttgf_core._lazy import lazy_module
from dttgf_core.callbacks import SearchContext
from dttgf_core.graph import knn_lists
from dttgf_core.routing.split import OPEN, RANGE_TOL

_k = lazy_module("dttgf_core.routing._kernels")

# Pairs evaluated per kernel call between deadline and cancel polls.
CHUNK_EVALS = 200_000


@dataclass
class RouteSet:
    """Routes over local customers 0..m-1, as the search holds them.

    routes: list of int64 arrays of customers in flying order (one per route, may be
    empty); start_xy, end_xy: float64 (R, 2) (the end is the start again when closed,
    unused when open); kind: int32 (R,) end kind; maxd: float64 (R,) (inf: none); maxs:
    int64 (R,); vehicle: int32 (R,); n_vehicles: V.
    """

    routes: list[np.ndarray]
    start_xy: np.ndarray
    end_xy: np.ndarray
    kind: np.ndarray
    maxd: np.ndarray
    maxs: np.ndarray
    vehicle: np.ndarray
    n_vehicles: int


@dataclass(frozen=True)
class SearchResult:
    """routes: the improved customer sequences (list of int64 arrays, same route order);
    touched: bool (R,) the routes a move changed; moves, evals: applied and evaluated
    moves; local_optimum: the queue emptied (no move left)."""

    routes: list[np.ndarray]
    touched: np.ndarray
    moves: int
    evals: int
    local_optimum: bool


def inter_route_search(xy: np.ndarray, rs: RouteSet, *, objective: str, k: int,
                       switches: tuple[bool, bool, bool], max_evals: int,
                       deadline: float | None, ctx: SearchContext,
                       eps: float, intra: bool = False,
                       neigh: np.ndarray | None = None, lam: float = -1.0,
                       oropt: int = 0, swap_star: bool = False) -> SearchResult:
    """Improve ``rs`` by inter-route moves until a local optimum, ``max_evals`` evaluated
    pairs, the ``deadline`` (monotonic) or a cancel.

    xy: float64 (m, 2), the customers. switches: relocate, swap, 2-opt*. intra: also
    relocate and 2-opt inside a route when a candidate pair shares one (under the
    relocate and 2-opt* switches), so that a route freed of a customer is re-ordered
    before the next inter-route move is judged on it. neigh: int32 (m, >= 1) candidate
    lists to use (None: the ``k`` nearest, built here); a caller that searches the same
    customers many times passes them once. lam: < 0, ranges are hard; >= 0 (min_total
    only), they are soft: a move may lengthen a route past its range, the excess costing
    ``lam`` per unit (the routes may then come back infeasible; waypoint caps stay hard).
    oropt: also move segments of 2..oropt consecutive customers (either orientation)
    after or before a candidate, within a route (with ``intra``) or to another (0: no).
    swap_star: at each local optimum of those moves, a sweep of SWAP* (Vidal 2022: u and
    v of two routes with the same start whose polar sectors overlap exchanged, each at
    its best place in the other route; docs/decisions.md §30) over the route pairs
    changed since the last sweep; the search goes on while it applies one.
    """
    m = xy.shape[0]
    R = len(rs.routes)
    if m == 0 or R < 2:
        return SearchResult([r.copy() for r in rs.routes], np.zeros(R, bool), 0, 0, True)
    X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize = _nodes(xy, rs)
    rveh = np.ascontiguousarray(rs.vehicle, dtype=np.int32)
    W = np.bincount(rveh, weights=rlen, minlength=rs.n_vehicles).astype(np.float64)
    touched = np.zeros(R, np.int32)
    if neigh is None:
        neigh = knn_lists(np.ascontiguousarray(xy, dtype=np.float64), k)
    neigh = np.ascontiguousarray(neigh, dtype=np.int32)
    if neigh.shape[1] == 0:
        return SearchResult([r.copy() for r in rs.routes], np.zeros(R, bool), 0, 0, True)
    queue = np.arange(m, dtype=np.int32)
    inq = np.ones(m, np.int32)
    qs = np.array([0, m], np.int64)
    # Or-opt builds a route plus a copy of its segment: m + oropt entries at most.
    buf1 = np.empty(m + max(oropt, 0) + 1, np.int32)
    buf2 = np.empty(m + max(oropt, 0) + 1, np.int32)
    on = np.array(switches, dtype=np.int32)
    maxd = np.ascontiguousarray(rs.maxd, dtype=np.float64)
    maxs = np.ascontiguousarray(rs.maxs, dtype=np.int64)
    mode = 1 if objective == "min_max" else 0
    evals = moves = 0
    lam_ = float(lam) if mode == 0 else -1.0
    star = _SwapStar(rs, m, R) if swap_star else None
    stopped = False
    while True:
        while qs[1] > 0 and evals < max_evals:
            chunk = min(CHUNK_EVALS, max_evals - evals)
            e, mv = _k.inter_search(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize, rveh,
                                    maxd, maxs, W, touched, neigh, queue, inq, qs, buf1, buf2,
                                    mode, on, int(intra), int(oropt), chunk, eps, RANGE_TOL,
                                    lam_)
            evals += int(e)
            moves += int(mv)
            if ctx.should_stop() or (deadline is not None and time.monotonic() >= deadline):
                stopped = True
                break
        if star is None or stopped or qs[1] > 0:
            break
        star.dirty |= (rlen != star.last_len).astype(np.int32)
        mv = _k.swap_star(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize, rveh, maxd, maxs,
                          W, touched, star.dirty, queue, inq, qs, neigh, star.head, mode, eps,
                          RANGE_TOL, lam_, star.bc, star.bp, buf1, buf2, star.sec,
                          star.stamp)
        star.last_len[:] = rlen
        moves += int(mv)
        if mv == 0:
            break
    out = np.empty(m, np.int32)
    offs = np.empty(R + 1, np.int64)
    _k.extract_routes(nxt, m, R, out, offs)
    routes = [out[offs[r]:offs[r + 1]].astype(np.int64) for r in range(R)]
    return SearchResult(routes, touched.astype(bool), moves, evals, bool(qs[1] == 0))


def _nodes(xy: np.ndarray, rs: RouteSet) -> tuple[np.ndarray, ...]:
    """The kernels' node arrays of ``rs`` (see :mod:`._kernels`): X, Y float64 (N,),
    free, nxt, prv, rid, pos int32 (N,), cum float64 (N,), rlen float64 (R,), rsize
    int32 (R,), with N = m + 2R."""
    m = xy.shape[0]
    R = len(rs.routes)
    N = m + 2 * R
    X = np.empty(N)
    Y = np.empty(N)
    X[:m] = xy[:, 0]
    Y[:m] = xy[:, 1]
    X[m::2] = rs.start_xy[:, 0]
    Y[m::2] = rs.start_xy[:, 1]
    X[m + 1::2] = rs.end_xy[:, 0]
    Y[m + 1::2] = rs.end_xy[:, 1]
    free = np.zeros(N, np.int32)
    free[m + 1::2] = (rs.kind == OPEN).astype(np.int32)
    nxt = np.empty(N, np.int32)
    prv = np.empty(N, np.int32)
    for r, seq in enumerate(rs.routes):
        h = m + 2 * r
        chain = np.concatenate([[h], seq, [h + 1]]).astype(np.int32)
        nxt[chain[:-1]] = chain[1:]
        prv[chain[1:]] = chain[:-1]
    rid = np.empty(N, np.int32)
    pos = np.empty(N, np.int32)
    cum = np.empty(N)
    rlen = np.empty(R)
    rsize = np.empty(R, np.int32)
    _k.rebuild_all(X, Y, free, nxt, rid, pos, cum, rlen, rsize, m)
    return X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize


def swap_star_best(xy: np.ndarray, rs: RouteSet, r1: int, r2: int, neigh: np.ndarray, *,
                   lam: float = -1.0, eps: float = 0.0) -> tuple[float, int, int]:
    """The best SWAP* between routes r1 and r2 of ``rs`` that min_total accepts, over
    the pairs that ``neigh`` (int32 (m, k) candidates) links: (change of the summed
    length, u, v); (inf, -1, -1) when none. For tests and probes: the search runs the
    same kernel on the route pairs it sweeps."""
    m = xy.shape[0]
    X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize = _nodes(xy, rs)
    rveh = np.ascontiguousarray(rs.vehicle, dtype=np.int32)
    W = np.bincount(rveh, weights=rlen, minlength=rs.n_vehicles).astype(np.float64)
    top = np.empty(3, np.int64)
    out = np.full(4, -1, np.int64)
    d = _k.swap_star_pair(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize, rveh,
                          np.ascontiguousarray(rs.maxd, dtype=np.float64),
                          np.ascontiguousarray(rs.maxs, dtype=np.int64), W, top, m, r1, r2,
                          0, eps, RANGE_TOL, float(lam), np.empty((m, 3)),
                          np.empty((m, 3), np.int32), np.zeros(m + 1, np.int64), 1,
                          np.ascontiguousarray(neigh, dtype=np.int32), out)
    return float(d), int(out[0]), int(out[1])


class _SwapStar:
    """Scratch of the SWAP* sweeps of one search: a label per distinct start position
    (int32 (R,)), the routes changed since the last sweep, the route lengths then, the
    top-3 insertions (float64 / int32 (m, 3)), the sectors (int64 (R, 2)) and the
    stamps of the insertions (int64 (m + 1,))."""

    def __init__(self, rs: RouteSet, m: int, R: int) -> None:
        _, inv = np.unique(np.asarray(rs.start_xy, dtype=np.float64), axis=0,
                           return_inverse=True)
        self.head = np.ascontiguousarray(inv.reshape(-1), dtype=np.int32)
        self.dirty = np.ones(R, np.int32)
        self.last_len = np.full(R, np.nan)
        self.bc = np.empty((m, 3))
        self.bp = np.empty((m, 3), np.int32)
        self.sec = np.empty((R, 2), np.int64)
        self.stamp = np.zeros(m + 1, np.int64)
