"""`ls` on very large instances: local search cell by cell (docs/decisions.md §28).

Above ``LSParams.partition_n`` nodes the `ls` decoder does not search the whole tour at
once. Its array tour makes a 2-opt move cost up to n/2 element moves, and the descent from
the greedy tour makes many long ones; the Held-Karp ascent over a million nodes' candidate
pool costs tens of seconds a round; and every new best tour of the iterated search is an
O(n) copy. Instead, as LKH's Karp partitioning, the points are cut into cells of at most
``cell_size`` nodes by a k-d split, and each cell is solved as a closed tour problem of its
own:

* its nodes, in the order the global tour visits them, fall into *pieces* (maximal runs of
  consecutive tour positions); each stretch of the tour between two pieces becomes one
  *fixed edge* from the exit of a piece to the entry of the next, measured as its chord
  less ``FIXED_BONUS`` (:func:`dttgf_core._kernels.tour.path_coords`), so no move breaks
  it. A piece of one node has two such edges: it stays part of its stretch.
* the sub-problem gets its own Delaunay graph and alpha-nearness candidates (each fixed
  partner first), and `ls`'s search (:func:`dttgf_core.decoders.ls.improve_tour`: descent,
  then kicks) for its share of the time;
* :func:`dttgf_core.decoders._kernels.partition.splice` writes the new order back: the new
  cycle over the cell's nodes, each fixed edge expanded into its stretch, walked forward or
  backward as the cycle crosses it. The result is always one tour over every node, never
  longer than before.

Successive rounds cut the points again with the split axes rotated (a golden-angle step
per round), so that a boundary of one round is inside a cell of the next. Without a
deadline (and in deterministic mode) the run is ``partition_rounds`` rounds; under a
deadline the rounds go on until it, the first ``partition_rounds`` planned together so that
each cell gets its share of the time left. The first round only descends; after each round
:func:`mend` searches the whole tour from its *strays* (edges in neither end's nearest
neighbours), the one place left where no cell can reach: an edge between far-apart cells.
With ``threads=2`` each round's cells are searched by two threads on two paths of the tour
(:class:`_Segment`).
"""

from __future__ import annotations

import itertools
import math
import threading
import time
from concurrent.futures import ThreadPoolExecutor, wait
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from dttgf_core._kernels import GAIN_EPS
from dttgf_core._lazy import lazy_module
from dttgf_core.callbacks import NullCallbacks, SearchContext
from dttgf_core.delaunay import delaunay_graph
from dttgf_core.graph import knn_lists

if TYPE_CHECKING:
    from dttgf_core.decoders.ls import LSParams

_part = lazy_module("dttgf_core.decoders._kernels.partition")
_search = lazy_module("dttgf_core.decoders._kernels.search")
_tour = lazy_module("dttgf_core._kernels.tour")

# Rotation of the split axes from one round to the next: an irrational turn, so no later
# round repeats an earlier one's boundaries.
GOLDEN_ANGLE = math.pi * (3.0 - math.sqrt(5.0))
# Cells with fewer sub-problem nodes than this are left as they are.
MIN_CELL = 8
# Nearest neighbours per node for the whole-tour search between rounds (:func:`mend`).
GLOBAL_K = 8
# A cell reuses the Held-Karp potentials of earlier cells when at least this share of its
# nodes has one (the others get 0); otherwise it runs its own ascent.
PI_REUSE = 0.9
# Moves per whole-tour search call between checks of the deadline and cancel.
_MEND_MOVES = 20_000
# How often the driver polls the caller's cancel while threads search (seconds).
_POLL_S = 0.05


def cells(unit: np.ndarray, cell_size: int, angle: float = 0.0) -> list[np.ndarray]:
    """Cut the points into cells of at most ``cell_size`` by median splits, each across
    the longer side of its box, in axes rotated by ``angle`` (radians).

    unit: float64 (n, 2). Returns the cells as int64 arrays of rows, in the k-d tree's
    leaf order (neighbouring cells mostly consecutive); every row is in exactly one.
    """
    n = unit.shape[0]
    if cell_size < 1:
        raise ValueError(f"cell_size must be >= 1, got {cell_size}")
    c, s = math.cos(angle), math.sin(angle)
    xy = unit @ np.array([[c, -s], [s, c]])
    out: list[np.ndarray] = []
    stack = [np.arange(n, dtype=np.int64)]
    while stack:
        idx = stack.pop()
        if idx.shape[0] <= cell_size:
            out.append(idx)
            continue
        pts = xy[idx]
        axis = int(np.argmax(pts.max(axis=0) - pts.min(axis=0)))
        half = idx.shape[0] // 2
        part = np.argpartition(pts[:, axis], half)
        # Popped last-in first-out: the lower half is pushed second to come out first.
        stack.append(idx[part[half:]])
        stack.append(idx[part[:half]])
    return out


def subproblem(tour: np.ndarray, pos: np.ndarray, members: np.ndarray,
               closed: bool = True) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The closed tour problem of one cell.

    Args:
        tour: int32 (n,) the global tour; pos: int64 (n,) its position index.
        members: int64 (c,) the cell's rows.
        closed: False when ``tour`` is a path whose closing edge, between nodes n - 1 and 0
            (adjacent in ``tour``), is fixed (a segment of a larger tour): that edge is
            then never inside a piece, so it stays.
    Returns (nodes int32 (m,), partner int64 (m,), is_exit bool (m,)): the global node of
    each sub-problem node in tour order (so ``arange(m)`` is the sub-problem's start
    cycle), its fixed partner (local index, -1 for none) and whether it is a piece's exit;
    None when no piece has two nodes. A cell that is the whole tour has no fixed edges.
    """
    n = tour.shape[0]
    p = np.sort(pos[members])
    c = p.shape[0]
    if c == n and closed:
        return (tour.astype(np.int32), np.full(n, -1, dtype=np.int64),
                np.zeros(n, dtype=bool))
    brk = (np.roll(p, -1) - p) % n != 1
    if not closed:
        # The closing edge joins nodes n - 1 and 0, wherever earlier splices put them.
        q = int(pos[0]) if (int(pos[n - 1]) - int(pos[0])) % n == 1 else int(pos[n - 1])
        at = np.searchsorted(p, q)
        if at < c and p[at] == q:
            brk[at] = True
    if not brk.any():
        return (tour[p].astype(np.int32), np.full(c, -1, dtype=np.int64),
                np.zeros(c, dtype=bool))
    # Start at a piece's first node, so that the last entry ends a piece.
    s = int(np.flatnonzero(brk)[0]) + 1
    p = np.roll(p, -s)
    brk = np.roll(brk, -s)
    ends = np.flatnonzero(brk)
    starts = np.concatenate([[0], ends[:-1] + 1])
    big = ends > starts
    if not big.any():
        return None
    starts, ends = starts[big], ends[big]
    lens = ends - starts + 1
    first = np.concatenate([[0], np.cumsum(lens)[:-1]])
    keep = np.repeat(starts - first, lens) + np.arange(int(lens.sum()))
    nodes = tour[p[keep]].astype(np.int32)
    m = nodes.shape[0]
    exits = first + lens - 1
    entries = np.roll(first, -1)
    partner = np.full(m, -1, dtype=np.int64)
    partner[exits] = entries
    partner[entries] = exits
    is_exit = np.zeros(m, dtype=bool)
    is_exit[exits] = True
    return nodes, partner, is_exit


def with_partners(neigh: np.ndarray, partner: np.ndarray) -> np.ndarray:
    """int32 (m, k): ``neigh`` with each node's fixed partner first (it is nearest by
    ``FIXED_BONUS``), the row's other candidates after it in their order, the last
    dropped if the partner was not among them."""
    out = np.ascontiguousarray(neigh, dtype=np.int32).copy()
    rows = np.flatnonzero(partner >= 0)
    if rows.shape[0] == 0 or out.shape[1] == 0:
        return out
    q = partner[rows]
    sub = out[rows]
    other = sub != q[:, None]
    order = np.argsort(~other, axis=1, kind="stable")
    rest = np.take_along_axis(sub, order, axis=1)[:, :out.shape[1] - 1]
    out[rows, 0] = q
    out[rows, 1:] = rest
    return out


def solve_cell(unit: np.ndarray, tour: np.ndarray, pos: np.ndarray, members: np.ndarray,
               ctx: SearchContext, p: LSParams, scratch: np.ndarray,
               pi: np.ndarray, closed: bool = True) -> float:
    """Search one cell's sub-problem and splice the result into ``tour``/``pos`` (in
    place). ``pi``: float64 (n,) each node's Held-Karp potential in ``unit``'s length
    units, NaN where none is known yet; a cell whose nodes mostly have one reuses them
    instead of running its own ascent, which then fills them in. Returns the gain in
    ``unit``'s length units (0.0 when nothing changed). ``closed``: as
    :func:`subproblem`."""
    from dttgf_core.decoders.ls import alpha_candidates_pi, improve_tour

    sub = subproblem(tour, pos, members, closed)
    if sub is None or sub[0].shape[0] < MIN_CELL:
        return 0.0
    nodes, partner, is_exit = sub
    m = nodes.shape[0]
    xy = unit[nodes]
    lo = xy.min(axis=0)
    span = float((xy.max(axis=0) - lo).max())
    if not span > 0.0:
        return 0.0
    local = np.ascontiguousarray((xy - lo) / span)
    coords = _tour.path_coords(local, partner)
    if p.candidates == "knn":
        neigh = knn_lists(local, p.k)
    else:
        known = pi[nodes]
        have = np.isfinite(known)
        reuse = have.mean() >= PI_REUSE
        neigh, pi_local = alpha_candidates_pi(
            local, delaunay_graph(local), p.k, p.ascent_iters, ctx.time_left(),
            np.where(have, known, 0.0) / span if reuse else None)
        if not reuse:
            pi[nodes] = pi_local * span
    neigh = with_partners(neigh, partner)
    start = np.arange(m, dtype=np.int32)
    before = float(_tour.tour_length(coords, start))
    fixed = partner > np.arange(m)
    chords = float(np.hypot(*(local[fixed] - local[partner[fixed]]).T).sum())
    offset = int(fixed.sum()) * _tour.FIXED_BONUS - chords
    best = improve_tour(coords, start, neigh, ctx, p, offset)
    after = float(_tour.tour_length(coords, best))
    if not after < before - GAIN_EPS:
        return 0.0
    w = _part.splice(tour, pos, nodes, np.ascontiguousarray(best, dtype=np.int32), partner,
                     is_exit, scratch)
    if w != tour.shape[0]:
        raise AssertionError(f"a cell's sub-problem did not splice back ({w} of "
                             f"{tour.shape[0]} nodes)")
    return (before - after) * span


class _Stop(NullCallbacks):
    """A cell's callbacks: the driver's stop flag, none of the cell's own progress (the
    driver reports the whole tour's length; cells may run on worker threads, which must
    not call the caller's callbacks)."""

    def __init__(self, flag: threading.Event) -> None:
        self.flag = flag

    def should_stop(self) -> bool:
        return self.flag.is_set()


class _Segment:
    """One thread's part of a round: a path of the tour (or the whole tour), in local
    indices 0..L-1, searched cell by cell.

    nodes: int32 (L,) global node of each local index, in tour order; the local tour
    starts as 0..L-1. ``closed``: the whole tour; else its closing edge (L-1, 0) is fixed,
    so the path's ends stay where they are and the parts join back in order.
    """

    def __init__(self, unit: np.ndarray, nodes: np.ndarray, closed: bool,
                 pi: np.ndarray) -> None:
        m = nodes.shape[0]
        self.nodes = nodes
        self.closed = closed
        self.unit = np.ascontiguousarray(unit[nodes])
        self.tour = np.arange(m, dtype=np.int32)
        self.pos = np.arange(m, dtype=np.int64)
        self.scratch = np.empty(m, dtype=np.int32)
        self.pi = pi[nodes]
        self.gain = 0.0

    def run(self, groups: list[np.ndarray], local_of: np.ndarray, ctx: SearchContext,
            p: LSParams, deadline: float | None, work_s: float | None, stop: threading.Event,
            seed: int, first: bool) -> None:
        """Search this segment's share of every cell, in ``groups`` order; ``local_of``:
        int64 (n,) each global node's local index here, -1 outside. Each cell gets its
        node count's share of the time to ``deadline`` (or of ``work_s``)."""
        cell_ctx = SearchContext(seed=seed, callbacks=_Stop(stop), stage=ctx.stage,
                                 t0=ctx.t0)
        # The first round only descends: kicks are wasted while the edges between far
        # cells (improve_partitioned) are still in the tour; its unused share of the time
        # goes to later rounds.
        params = replace(p, max_kicks=0) if first else p
        mine = [loc[loc >= 0] for loc in (local_of[g] for g in groups)]
        left = float(sum(c.shape[0] for c in mine))
        for i, members in enumerate(mine):
            if stop.is_set() or (deadline is not None and time.monotonic() >= deadline):
                return
            if members.shape[0] == 0:
                continue
            share = members.shape[0] / left
            left -= members.shape[0]
            cell_ctx.seed = seed * 7919 + i
            if deadline is not None:
                cell_ctx.deadline = time.monotonic() + share * (deadline - time.monotonic())
            elif work_s is not None:
                cell_ctx.work_s = work_s * share
                work_s -= cell_ctx.work_s
            self.gain += solve_cell(self.unit, self.tour, self.pos, members, cell_ctx,
                                    params, self.scratch, self.pi, self.closed)

    def local_of(self, n: int) -> np.ndarray:
        """int64 (n,): each of the n global nodes' local index here, -1 elsewhere."""
        out = np.full(n, -1, dtype=np.int64)
        out[self.nodes] = np.arange(self.nodes.shape[0])
        return out

    def path(self) -> np.ndarray:
        """The global nodes in the local tour's order, from local 0 (and, for a path, to
        local L-1)."""
        t = self.tour
        at = int(self.pos[0])
        order = np.concatenate([t[at:], t[:at]])
        if not self.closed and order.shape[0] > 1 and order[1] == order.shape[0] - 1:
            order[1:] = order[1:][::-1].copy()
        return self.nodes[order]


def strays(tour: np.ndarray, neigh: np.ndarray) -> np.ndarray:
    """int64: the ends of every edge of int32 (n,) ``tour`` that is in neither end's row of
    int32 (n, k) ``neigh`` (nearest neighbours): where a tour that cells made locally
    optimal can still be improved by a move over the whole tour."""
    nxt = np.roll(tour, -1)
    near = (neigh[tour] == nxt[:, None]).any(axis=1) | (neigh[nxt] == tour[:, None]).any(axis=1)
    return np.unique(np.concatenate([tour[~near], nxt[~near]])).astype(np.int64)


def mend(unit: np.ndarray, tour: np.ndarray, neigh: np.ndarray, ctx: SearchContext,
         kopt: int) -> np.ndarray:
    """A copy of int32 (n,) ``tour`` after the whole-tour search (2-opt, Or-opt, k-opt up
    to ``kopt`` over ``neigh``) started at its :func:`strays` and spreading from there,
    in bounded calls between checks of ``ctx``."""
    out = np.ascontiguousarray(tour, dtype=np.int32).copy()
    while not ctx.should_stop():
        start = strays(out, neigh)
        if start.shape[0] == 0:
            break
        moves = _search.two_opt_from(unit, out, neigh, start, _MEND_MOVES, True, kopt)
        if moves < _MEND_MOVES:
            break
    return out


def improve_partitioned(unit: np.ndarray, tour: np.ndarray, ctx: SearchContext,
                        p: LSParams) -> np.ndarray:
    """Improve int32 (n,) ``tour`` over float64 (n, 2) ``unit`` cell by cell (module
    docstring) until ``ctx``'s deadline or work budget, or else ``p.partition_rounds``
    rounds. Returns a new int32 (n,) tour, never longer; reports each gain to ``ctx``.

    With ``p.threads`` = 2 each round cuts the tour into two paths at positions that move
    from round to round, and two threads search their own path's part of every cell (each
    path's ends stay put, so the two join back into one tour); the descent over the whole
    tour between rounds runs on one thread.
    """
    n = tour.shape[0]
    if p.restart_stall is None:
        # A cell's search is short and its walk is not stuck when it ends; a restart
        # would spend its last kicks on the shake (docs/decisions.md §34).
        p = replace(p, restart_stall=0)
    tour = np.ascontiguousarray(tour, dtype=np.int32).copy()
    pi = np.full(n, np.nan)
    length = float(_tour.tour_length(unit, tour))
    ctx.improved(length, tour)
    plan = p.partition_rounds
    timed = ctx.deadline is not None and ctx.work_s is None
    parts = p.threads if n >= 2 * p.cell_size else 1
    pool = ThreadPoolExecutor(max_workers=parts) if parts > 1 else None
    stop = threading.Event()
    global_neigh: np.ndarray | None = None
    r = 0
    try:
        while not ctx.should_stop() and (timed or r < plan):
            groups = cells(unit, p.cell_size, r * GOLDEN_ANGLE)
            deadline = work_s = None
            if timed:
                # The rounds still planned share the time left (at least this one).
                deadline = time.monotonic() + ctx.time_left() / max(plan - r, 1)
            elif ctx.work_s is not None:
                work_s = ctx.work_s / plan
            if parts == 1:
                segs = [_Segment(unit, tour, True, pi)]
            else:
                cut = int(r * n * (GOLDEN_ANGLE / (2 * math.pi))) % n
                rolled = np.roll(tour, -cut)
                bounds = np.linspace(0, n, parts + 1).astype(np.int64)
                segs = [_Segment(unit, rolled[a:b], False, pi)
                        for a, b in itertools.pairwise(bounds)]
            seeds = [ctx.seed * 104729 + r * parts + j for j in range(parts)]
            if pool is None:
                segs[0].run(groups, segs[0].local_of(n), ctx, p, deadline, work_s, stop,
                            seeds[0], r == 0)
            else:
                share = None if work_s is None else work_s / parts
                futs = [pool.submit(sg.run, groups, sg.local_of(n), ctx, p, deadline, share,
                                    stop, seeds[j], r == 0) for j, sg in enumerate(segs)]
                while not all(f.done() for f in futs):
                    wait(futs, timeout=_POLL_S)
                    if ctx.should_stop():
                        stop.set()
                for f in futs:
                    f.result()
            tour = np.ascontiguousarray(np.concatenate([sg.path() for sg in segs]),
                                        dtype=np.int32)
            for sg in segs:
                pi[sg.nodes] = sg.pi
            gained = sum(sg.gain for sg in segs)
            if gained > 0.0:
                length -= gained
                ctx.improved(length, tour)
            if ctx.should_stop():
                break
            # No cell holds both ends of an edge between far-apart cells (the greedy
            # tour's fragment joins): only a search over the whole tour can remove it.
            if global_neigh is None:
                global_neigh = knn_lists(unit, GLOBAL_K)
            tour = mend(unit, tour, global_neigh, ctx, p.kopt)
            new = float(_tour.tour_length(unit, tour))
            if new < length - GAIN_EPS:
                length = new
                ctx.improved(length, tour)
            r += 1
    finally:
        stop.set()
        if pool is not None:
            pool.shutdown()
    return tour
