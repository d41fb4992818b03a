"""Per-route optimisation: closed tours, open paths and paths with a fixed end.

:func:`optimise_route` improves one route, in place of its order, by the `ls` decoder's
search (:func:`dttgf_core.decoders.ls.improve_tour`: 2-opt, Or-opt and LKH-style k-opt over
alpha-nearness candidates, then iterated local search with double-bridge kicks), run on the
path problem itself rather than on a closed tour cut open afterwards:

* A path s -> e with a fixed end is the closed tour over its sites in which the edge (e, s)
  is *fixed*: the kernels measure it as its length minus ``FIXED_BONUS``
  (:func:`dttgf_core._kernels.tour.path_coords`), more than any move can gain, so no
  improving move breaks it and the best tour always has it. The input order, read as a
  cycle, already has it; each end is the other's first candidate.
* An open path from s with a free end adds a dummy node at distance 0 from every site and
  fixed to s (as LKH does for paths): the cycle s ... x, dummy, s is the path s ... x,
  and every site has the dummy as a candidate, so "end the path here instead" is an
  ordinary 2-opt / Or-opt / k-opt move, found by the same gain rule as any other.
* A closed route is the closed tour problem, on the plain kernels of `ls`.

Before the search the route's own points are deduplicated (duplicates are visited right
after their representative, at zero cost; a fixed end's duplicates right before it) and
scaled to the unit square like :func:`dttgf_core.instance.make_instance` (the kernels'
tolerances assume that scale). Up to ``EXACT_MAX`` distinct points the optimum is found
by enumeration. Above, the search starts from the given order or from a greedy tour (the
fixed edge inserted first), whichever is shorter: after the fleet split the order comes
from the giant tour and is good, but a caller's arbitrary order would cost the descent
time and end in a worse local optimum (0.6% at 10,000 random points).

The budget is the context's: its deadline, its deterministic work (``work_s`` at `ls`'s
kick rate, then the result depends only on the inputs and the seed) or its cancel flag;
without either, `ls`'s own kick and stall counts end the search.
Improvements are not reported to the context's callbacks: a route's length is not the
length of the plan that the stage reports.
"""

from __future__ import annotations

import itertools
from functools import lru_cache

import numpy as np

from dttgf_core._lazy import lazy_module
from dttgf_core.callbacks import SearchContext
from dttgf_core.decoders.base import grid_side
from dttgf_core.decoders.ls import LSParams, alpha_candidates, improve_tour
from dttgf_core.delaunay import delaunay_graph
from dttgf_core.errors import InvalidInputError
from dttgf_core.graph import EdgeSet
from dttgf_core.routing.model import route_length

_construct = lazy_module("dttgf_core.decoders._kernels.construct")
_tour = lazy_module("dttgf_core._kernels.tour")

# Distinct points up to which the optimum is enumerated ((EXACT_MAX - 1)! orders at most,
# 40,320 for 9): below about ten points the kernels' kicks have too little room to be sure
# of the optimum, and enumeration is cheaper than building candidate lists.
EXACT_MAX = 9
# The search's parameters: `ls`'s defaults, whose speed and quality are benchmarked.
PATH_PARAMS = LSParams()


def optimise_route(coords: np.ndarray, sites: np.ndarray, *, closed: bool, fixed_end: bool,
                   ctx: SearchContext) -> np.ndarray:
    """Reorder one route's sites to shorten it; ``sites[0]`` stays first.

    Args:
        coords: float64 (n, 2), input units; only the rows in ``sites`` are read.
        sites: int32 (m,), m >= 1, distinct rows of ``coords`` in flying order.
        closed: a closed route (the return to ``sites[0]`` is implied); ``fixed_end`` is
            then ignored.
        fixed_end: for an open route, ``sites[-1]`` is its fixed end and stays last;
            else the path may end at any site.
        ctx: the deadline, deterministic work budget (``work_s``) and cancel flag of this
            call, and its seed.
    Returns int32 (m,): the same rows reordered, never longer than the input order
    (closed length for a closed route, else path length, in input units).

    Raises:
        InvalidInputError: coords is not float64 (n, 2), or sites is empty, out of range,
            not distinct, or names a non-finite point.
    """
    coords, sites = _check(coords, sites)
    m = sites.shape[0]
    if m <= 2 or (closed and m <= 3) or ctx.should_stop():
        return sites.copy()
    fixed = fixed_end and not closed
    pts = coords[sites]
    uniq, first, inverse = np.unique(pts, axis=0, return_index=True, return_inverse=True)
    group = inverse.reshape(-1).astype(np.int64)
    k = uniq.shape[0]
    g_s = int(group[0])
    g_e = int(group[m - 1]) if fixed else -1
    # A fixed end on the start's point makes the route a closed tour over the points,
    # flown back to that point (the end, last).
    closed_groups = closed or g_e == g_s
    # Each point's place in the input order is its first visit, but the fixed end's is
    # its own, last: dropping the later visits of a point shortens the order or keeps it
    # (triangle inequality), so the search starts no longer than the input.
    at = first.astype(np.int64)
    if fixed and not closed_groups:
        at[g_e] = m - 1
    start_order = np.argsort(at, kind="stable").astype(np.int32)

    if k == 1:
        order = start_order
    else:
        lo = uniq.min(axis=0)
        unit = np.ascontiguousarray((uniq - lo) / float((uniq.max(axis=0) - lo).max()))
        end = -1 if closed_groups or not fixed else g_e
        if closed_groups and k <= 3:
            order = start_order
        elif k <= EXACT_MAX:
            order = exact_order(unit, g_s, end, closed=closed_groups)
        else:
            order = search_order(unit, start_order, closed=closed_groups, fixed_end=end >= 0,
                                 ctx=_quiet(ctx))

    rank = np.empty(k + 1, dtype=np.int64)
    rank[order] = np.arange(k)
    rank[k] = k
    elem = rank[group]
    if fixed and closed_groups:
        elem[m - 1] = k
    # Within a point, input order: the start is its point's first row and the fixed end
    # its point's last.
    out = sites[np.lexsort((np.arange(m), elem))]
    if route_length(coords, out, closed=closed) > route_length(coords, sites, closed=closed):
        # Only rounding of the unit-square scaling can get here: the search never
        # accepts a longer order.
        return sites.copy()
    return out


def search_order(unit: np.ndarray, order: np.ndarray, *, closed: bool, fixed_end: bool,
                 ctx: SearchContext, params: LSParams = PATH_PARAMS) -> np.ndarray:
    """The `ls` search on a closed tour, a fixed-end path or a free-end path.

    Args:
        unit: float64 (k, 2), distinct points on the unit square, k >= 5.
        order: int32 (k,), the start order: order[0] is the start; for ``fixed_end`` (not
            ``closed``) order[-1] is the fixed end. The search starts from it or from
            :func:`greedy_order`, whichever is shorter.
        ctx: budget, cancel flag and seed (improvements are reported to it in path
            length, unit-square units).
    Returns int32 (k,), a permutation with the same first (and fixed last) entry, never
    longer than ``order``.
    """
    k = unit.shape[0]
    if unit.dtype != np.float64 or unit.shape != (k, 2) or k < 5:
        raise ValueError("unit must be float64 (k, 2) with k >= 5")
    if np.asarray(order).shape != (k,):
        raise ValueError(f"order must have shape ({k},)")
    order = np.ascontiguousarray(order, dtype=np.int32)
    s = int(order[0])
    graph = delaunay_graph(unit)
    neigh = alpha_candidates(unit, graph, params.k, params.ascent_iters, ctx.time_left())
    greedy = greedy_order(unit, graph, s, int(order[-1]) if fixed_end and not closed else -1,
                          closed=closed)
    if route_length(unit, greedy, closed=closed) < route_length(unit, order, closed=closed):
        order = greedy
    if closed:
        best = improve_tour(unit, order, neigh, ctx, params)
        return _rotate(best, s)
    if fixed_end:
        e = int(order[-1])
        mark = np.full(k, -1, dtype=np.int64)
        mark[s] = e
        mark[e] = s
        coords = _tour.path_coords(unit, mark)
        neigh = _with_partner(neigh, s, e)
        neigh = _with_partner(neigh, e, s)
        offset = _tour.FIXED_BONUS - float(np.hypot(*(unit[s] - unit[e])))
        tour = order
        tail = e
    else:
        # The dummy sits on s (so that its fixed edge has length 0) and has every site
        # as a neighbour at distance 0.
        dummy = k
        xy = np.vstack([unit, unit[s:s + 1]])
        mark = np.full(k + 1, -1, dtype=np.int64)
        mark[s] = dummy
        mark[dummy] = _tour.FREE_MARK - s
        coords = _tour.path_coords(xy, mark)
        neigh = _with_dummy(unit, neigh, s)
        offset = _tour.FIXED_BONUS
        tour = np.append(order, np.int32(dummy))
        tail = dummy
    best = _rotate(improve_tour(coords, tour, neigh, ctx, params, offset), s)
    if best[1] == tail:
        best[1:] = best[1:][::-1].copy()
    if best[-1] != tail:
        # Unreachable while FIXED_BONUS outweighs every gain; never hand out a broken end.
        return order.copy()
    return best if fixed_end else best[:-1].copy()


def greedy_order(unit: np.ndarray, graph: EdgeSet, start: int, end: int, *,
                 closed: bool) -> np.ndarray:
    """A start order from greedy edge insertion over the Delaunay ``graph`` (shortest
    edges first, fragments joined by nearest ends), as `ls`'s ``greedy`` tour.

    unit: float64 (k, 2); start: the first node; end: the fixed last node (the edge
    (start, end) goes in first, so the tour has it), or -1: for a path, the tour loses
    the longer of the start's two edges. Returns int32 (k,).
    """
    k = unit.shape[0]
    eu = graph.u.astype(np.int32)
    ev = graph.v.astype(np.int32)
    ranked = np.argsort(graph.length, kind="stable").astype(np.int64)
    if end >= 0:
        eu = np.concatenate([np.array([start], dtype=np.int32), eu])
        ev = np.concatenate([np.array([end], dtype=np.int32), ev])
        ranked = np.concatenate([np.zeros(1, dtype=np.int64), ranked + 1])
    tour = _rotate(_construct.greedy_tour(unit, eu, ev, ranked, grid_side(k)), start)
    if end >= 0:
        flip = tour[1] == end
    elif closed:
        flip = False
    else:
        flip = bool(np.hypot(*(unit[tour[1]] - unit[start]))
                    > np.hypot(*(unit[tour[-1]] - unit[start])))
    if flip:
        tour[1:] = tour[1:][::-1].copy()
    return tour


def exact_order(unit: np.ndarray, start: int, end: int, *, closed: bool) -> np.ndarray:
    """The optimal order by enumeration (k <= ``EXACT_MAX`` points).

    unit: float64 (k, 2); start: the first node; end: the fixed last node, or -1 for a
    free end (ignored when ``closed``). Returns int32 (k,); ties go to the first order in
    lexicographic order of the nodes between the ends.
    """
    k = unit.shape[0]
    if k > EXACT_MAX:
        raise ValueError(f"enumeration is for k <= {EXACT_MAX}, got {k}")
    fixed = end >= 0 and not closed
    inner = np.array([v for v in range(k) if v != start and not (fixed and v == end)],
                     dtype=np.int64)
    seqs = inner[_permutations(inner.shape[0])]
    cols = [np.full((seqs.shape[0], 1), start), seqs]
    if fixed:
        cols.append(np.full((seqs.shape[0], 1), end))
    if closed:
        cols.append(np.full((seqs.shape[0], 1), start))
    full = np.hstack(cols)
    d = np.hypot(*(unit[full[:, 1:]] - unit[full[:, :-1]]).transpose(2, 0, 1)).sum(axis=1)
    best = full[int(np.argmin(d))]
    return (best[:-1] if closed else best).astype(np.int32)


@lru_cache(maxsize=EXACT_MAX)
def _permutations(r: int) -> np.ndarray:
    """int64 (r!, r), every permutation of range(r) in lexicographic order."""
    if r == 0:
        return np.zeros((1, 0), dtype=np.int64)
    return np.array(list(itertools.permutations(range(r))), dtype=np.int64).reshape(-1, r)


def _with_partner(neigh: np.ndarray, x: int, partner: int) -> np.ndarray:
    """``neigh`` with ``partner`` first in row x (it is nearest: its distance is less
    than any other's by ``FIXED_BONUS``), in place of the farthest if it was missing."""
    out = neigh.copy()
    row = [int(v) for v in neigh[x] if v != partner]
    out[x] = [partner, *row[:neigh.shape[1] - 1]]
    return out


def _with_dummy(unit: np.ndarray, neigh: np.ndarray, s: int) -> np.ndarray:
    """int32 (k + 1, c + 1): the dummy (row k) first in every site's row, and as the
    dummy's row, s (its fixed partner) then the c sites farthest from their second
    candidate.

    The dummy's row is searched only inside k-opt moves that reach it, where its next
    edge makes a new end; a site whose near neighbours are all far is where a short path
    likes to end, since ending there drops one of its long edges.
    """
    k, c = neigh.shape
    out = np.empty((k + 1, c + 1), dtype=np.int32)
    out[:k, 0] = k
    out[:k, 1:] = neigh
    second = np.hypot(*(unit[neigh[:, min(1, c - 1)]] - unit).T)
    second[s] = -1.0
    far = np.argsort(-second, kind="stable")[:c]
    out[k, 0] = s
    out[k, 1:] = far
    return out


def _rotate(tour: np.ndarray, s: int) -> np.ndarray:
    at = int(np.flatnonzero(tour == s)[0])
    return np.ascontiguousarray(np.roll(tour, -at), dtype=np.int32)


class _StopOnly:
    """Callbacks that pass cancels through to the caller's context and drop progress."""

    def __init__(self, ctx: SearchContext) -> None:
        self.ctx = ctx

    def on_stage_start(self, stage: str) -> None:
        pass

    def on_stage_end(self, stage: str, seconds: float) -> None:
        pass

    def on_improvement(self, stage: str, length: float, elapsed: float) -> None:
        pass

    def should_stop(self) -> bool:
        return self.ctx.should_stop()


def _quiet(ctx: SearchContext) -> SearchContext:
    return SearchContext(seed=ctx.seed, deadline=ctx.deadline, callbacks=_StopOnly(ctx),
                         stage=ctx.stage, t0=ctx.t0, work_s=ctx.work_s)


def _check(coords: object, sites: object) -> tuple[np.ndarray, np.ndarray]:
    arr = np.asarray(coords)
    if arr.dtype != np.float64 or arr.ndim != 2 or arr.shape[1] != 2:
        raise InvalidInputError("coords", f"expected float64 (n, 2), got {arr.dtype} "
                                f"{arr.shape}")
    idx = np.asarray(sites)
    if idx.ndim != 1 or idx.shape[0] < 1 or not np.issubdtype(idx.dtype, np.integer):
        raise InvalidInputError("sites", f"expected a non-empty int (m,) array, got "
                                f"{idx.dtype} {idx.shape}")
    n = arr.shape[0]
    if idx.min() < 0 or idx.max() >= n:
        raise InvalidInputError("sites", f"rows must be in [0, {n})")
    if np.unique(idx).shape[0] != idx.shape[0]:
        raise InvalidInputError("sites", "rows must be distinct")
    if not np.isfinite(arr[idx]).all():
        raise InvalidInputError("coords", "a route's point is not finite")
    return arr, idx.astype(np.int32)
