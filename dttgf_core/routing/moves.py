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
                       oropt: int = 0) -> SearchResult:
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
    """
    m = xy.shape[0]
    R = len(rs.routes)
    if m == 0 or R < 2:
        return SearchResult([r.copy() for r in rs.routes], np.zeros(R, bool), 0, 0, True)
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
    while qs[1] > 0 and evals < max_evals:
        chunk = min(CHUNK_EVALS, max_evals - evals)
        e, mv = _k.inter_search(X, Y, free, nxt, prv, rid, pos, cum, rlen, rsize, rveh, maxd,
                                maxs, W, touched, neigh, queue, inq, qs, buf1, buf2, mode,
                                on, int(intra), int(oropt), chunk, eps, RANGE_TOL,
                                float(lam) if mode == 0 else -1.0)
        evals += int(e)
        moves += int(mv)
        if ctx.should_stop() or (deadline is not None and time.monotonic() >= deadline):
            break
    out = np.empty(m, np.int32)
    offs = np.empty(R + 1, np.int64)
    _k.extract_routes(nxt, m, R, out, offs)
    routes = [out[offs[r]:offs[r + 1]].astype(np.int64) for r in range(R)]
    return SearchResult(routes, touched.astype(bool), moves, evals, bool(qs[1] == 0))
