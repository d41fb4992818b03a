"""`ls`: iterated local search, the strong decoder.

1. A greedy tour on the heatmap (edges by decreasing P), improved to a local
   optimum of 2-opt + Or-opt + k-opt over candidate lists.
2. Iterated local search until the time limit: a double-bridge kick (a
   non-sequential 4-opt move) confined to ``window`` consecutive tour
   positions, re-optimised only around the eight nodes it touched (don't-look
   bits) by 2-opt, Or-opt and LKH-style sequential k-opt moves (``kopt``, up
   to 6 exchanged edges, searched depth-first under the positive-gain rule and
   checked for feasibility only when they close; when none gains, the best
   non-gainful 5-opt move is applied and the search goes on from its end for
   up to ``kopt_chain`` more steps, as LKH's LK loop), kept when it is not longer
   than the current tour plus ``accept`` mean edges, undone from a journal
   otherwise. Optionally each node also tries a Lin-Kernighan chain of 2-opt
   flips (``lk_depth`` >= 3).

:func:`improve_tour` is steps 1 (from the local optimum on) and 2 on any given tour; it
also takes a path problem's coordinates (fixed edges, a free end:
:func:`dttgf_core._kernels.tour.path_coords`), on which :mod:`dttgf_core.routing.paths`
runs the same search.

Candidates (``k`` per node, nearest first) are the least alpha-near edges of a
Delaunay + 10-nearest pool after a Held-Karp subgradient ascent
(``candidates="alpha"``, as LKH), the top-k heatmap edges topped up from the
k nearest (``"heatmap"``), or the k nearest (``"knn"``). The tour is an array
with a position index; a 2-opt move reverses the shorter side, a k-opt move
rewrites every segment but the longest, and kicks cost O(window), not O(n).

Threads: with ``threads=2`` two walks run in parallel (numba releases the GIL); after
every chunk their best tours are merged by partition crossover (:func:`crossover`,
docs/decisions.md §31), so that the improvements each made in its own places all reach
the next chunk, and both go on from the child (or, when it gains nothing, the worse adopts
the better's tour).
One walk restarts when it is stuck: after ``restart_stall`` kicks without a new best of
its own, its best is merged into an elite by the same partition crossover and it goes on
from the elite moved by ``restart_shake`` x n kicks kept whatever their length
(docs/decisions.md §34); two walks merge after every chunk instead.
Under a deadline a chunk's size follows the measured kick rate, so which walk
wins a chunk depends on the machine's load, and the deadline ends the run
wherever the clock says: not reproducible. Without one (no time limit, or
deterministic mode) a chunk is a fixed kick count, so the same seed gives the
same tour on one thread or two whenever the run ends by kick count or stall.

Deadlines: numba cannot read the clock, so the kicks run in chunks between deadline and
cancel checks, sized without a deadline by n alone (reproducible) and under one by the
kick rate measured on the run's own first, small chunk. The Held-Karp ascent likewise runs
in chunks of rounds and, under a deadline, fits itself to a share of the time left from the
measured time per round; no machine-measured constant drives a budget.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from dttgf_core._kernels import GAIN_EPS
from dttgf_core._lazy import lazy_module
from dttgf_core.callbacks import SearchContext
from dttgf_core.decoders.base import DECODERS, grid_side
from dttgf_core.graph import EdgeSet, Heatmap, knn_lists
from dttgf_core.params import bounded, build_params, host_only

_cand = lazy_module("dttgf_core.decoders._kernels.candidates")
_cross = lazy_module("dttgf_core.decoders._kernels.crossover")
_partition = lazy_module("dttgf_core.decoders.partition")
_construct = lazy_module("dttgf_core.decoders._kernels.construct")
_search = lazy_module("dttgf_core.decoders._kernels.search")
_rng = lazy_module("dttgf_core._kernels.rng")
_tour = lazy_module("dttgf_core._kernels.tour")

# What the kernels take as coordinates: plain points or a path problem's (xy, mark).
Coords = np.ndarray | tuple[np.ndarray, np.ndarray]

_JOURNAL_ROWS = 1 << 16
# Under a deadline: the first chunk's kicks, from which the kick rate is measured, and the
# wall time a chunk aims at (the poll interval of deadline and cancel).
_PROBE_KICKS = 10
_CHUNK_S = 0.02
# Share of the time left that the Held-Karp ascent may take under a deadline.
_ASCENT_SHARE = 0.3
# Components of the two walks' merge that are tried on the child (an O(n) walk each).
_MERGE_TESTS = 64
# Kicks without a new best of the walk, per node, before it restarts (restart_stall None).
_RESTART_STALL = 0.15
# The most nodes for which restart_stall None restarts: they helped at 500 and 1,000 nodes
# and cost at 10,000, where a walk's stall is not a stuck walk (docs/decisions.md §34).
_RESTART_MAX_N = 2_000
# The acceptance threshold of a restart's shake: every kick is kept.
_ACCEPT_ALL = 1e300
# kopt_chain None: its value below and from _LONG_CHAIN_N nodes. Longer chains cost a kick
# more and paid at 10,000 nodes, not at 1,000 (docs/decisions.md §39).
_CHAIN = 3
_LONG_CHAIN = 5
_LONG_CHAIN_N = 5_000
# Moves per descent kernel call between cancel checks (as tours.two_opt).
_DESCENT_MOVES = 20_000


def chunk_kicks(n: int) -> int:
    """Kicks per kernel call between cancel checks without a deadline: inversely
    proportional to n (a kick's re-optimisation grows with n), clamped to 50..2000.

    Fixed by n, not adapted to measured time, so that a run stopped by a kick
    count is reproducible.
    """
    return max(50, min(2000, 2_000_000 // max(n, 1)))


@dataclass(frozen=True)
class LSParams:
    """Parameters of the `ls` decoder.

    k: candidates per node. candidates: "alpha", "heatmap" or "knn".
    kopt: most edges a sequential k-opt move exchanges (0: off, else 3..6).
    kopt_chain: when no k-opt move gains, apply the best non-gainful one and go
    on from its end for up to this many more steps (LKH's LK loop; 0: off; None: 3 below
    5,000 nodes, 5 from there, docs/decisions.md §39).
    ascent_iters: Held-Karp subgradient rounds for "alpha" candidates.
    window: kick span in tour positions (None: min(n, 400)).
    accept: how much longer than the current tour a kicked tour may be kept,
    in mean edge lengths (L / n), so the threshold means the same at every n.
    lk_depth: Lin-Kernighan chain depth (0: off, else >= 3); lk_breadth: first-level
    alternatives. threads: 1 or 2 parallel walks.
    max_kicks: kicks in all (None: unlimited with a deadline, else
    min(10 n, 100000)). stall_kicks: without a deadline, also stop after this many
    kicks without a new best (None: 2 n); together they bound a call without a time
    limit.
    time_budget: seconds to search when the call has no deadline (None: none
    beyond the kick counts). kick_rate: kicks per nominal second in deterministic
    mode (``SearchContext.work_s``), which then replaces the deadline, the stall
    limit and ``time_budget`` (an explicit ``max_kicks`` still caps it); a fixed
    rate of the order of this project's dev machine, so that a deterministic run
    takes roughly its time limit there.
    restart_stall: with one walk, after this many kicks without a new best of the walk
    its best is merged into an elite tour by partition crossover and the walk starts again
    from the elite moved by ``restart_shake`` x n kicks that are all kept (None:
    0.15 n up to 2,000 nodes, else never, nor in the partitioned search's cells; 0: never;
    docs/decisions.md §34).
    partition_n: above this many nodes the search runs cell by cell
    (:mod:`dttgf_core.decoders.partition`, docs/decisions.md §28) on cells of at most
    cell_size nodes, partition_rounds rounds without a deadline (under one, rounds go on
    until it); 0: always.
    """

    k: int = bounded(20, default=5)
    candidates: Literal["alpha", "heatmap", "knn"] = "alpha"
    kopt: int = bounded(6, default=5)
    kopt_chain: int | None = bounded(10, default=None)
    ascent_iters: int = bounded(10_000, default=300)
    window: int | None = bounded(10_000, default=None)
    accept: float = bounded(10.0, default=0.05)
    lk_depth: int = bounded(20, default=0)
    lk_breadth: int = bounded(10, default=3)
    threads: int = host_only(default=1)
    time_budget: float | None = bounded(3_600.0, default=None)
    stall_kicks: int | None = bounded(10_000_000, default=None)
    max_kicks: int | None = bounded(10_000_000, default=None)
    kick_rate: float = bounded(200_000.0, default=2000.0)
    restart_stall: int | None = bounded(10_000_000, default=None)
    restart_shake: float = bounded(1.0, default=0.2)
    partition_n: int = bounded(100_000_000, default=200_000)
    cell_size: int = bounded(1_000_000, default=10_000)
    partition_rounds: int = bounded(100, default=3)

    def __post_init__(self) -> None:
        if self.k < 2:
            raise ValueError(f"k must be >= 2, got {self.k}")
        if self.candidates not in ("alpha", "heatmap", "knn"):
            raise ValueError("candidates must be 'alpha', 'heatmap' or 'knn', "
                             f"got {self.candidates!r}")
        if self.kopt != 0 and not 3 <= self.kopt <= 6:
            raise ValueError(f"kopt must be 0 or in 3..6, got {self.kopt}")
        if self.kopt_chain is not None and not 0 <= self.kopt_chain <= 10:
            raise ValueError(f"kopt_chain must be in 0..10, got {self.kopt_chain}")
        if self.ascent_iters < 1:
            raise ValueError(f"ascent_iters must be >= 1, got {self.ascent_iters}")
        if self.window is not None and self.window < 4:
            raise ValueError(f"window must be >= 4, got {self.window}")
        if not 0.0 <= self.accept <= 10.0:
            raise ValueError(f"accept must be in [0, 10] mean edges, got {self.accept}")
        if self.lk_depth != 0 and not 3 <= self.lk_depth <= 20:
            raise ValueError(f"lk_depth must be 0 or in 3..20, got {self.lk_depth}")
        if self.lk_breadth < 1:
            raise ValueError(f"lk_breadth must be >= 1, got {self.lk_breadth}")
        if self.threads not in (1, 2):
            raise ValueError(f"threads must be 1 or 2, got {self.threads}")
        if self.time_budget is not None and not self.time_budget > 0:
            raise ValueError(f"time_budget must be > 0, got {self.time_budget}")
        if not self.kick_rate > 0:
            raise ValueError(f"kick_rate must be > 0, got {self.kick_rate}")
        if self.cell_size < 100:
            raise ValueError(f"cell_size must be >= 100, got {self.cell_size}")
        if self.partition_rounds < 1:
            raise ValueError(f"partition_rounds must be >= 1, got {self.partition_rounds}")
        if self.partition_n < 0:
            raise ValueError(f"partition_n must be >= 0, got {self.partition_n}")
        if self.restart_stall is not None and self.restart_stall < 0:
            raise ValueError(f"restart_stall must be >= 0, got {self.restart_stall}")
        if not 0.0 < self.restart_shake <= 1.0:
            raise ValueError(f"restart_shake must be in (0, 1], got {self.restart_shake}")
        for name in ("stall_kicks", "max_kicks"):
            val = getattr(self, name)
            if val is not None and val < 0:
                raise ValueError(f"{name} must be >= 0, got {val}")


def candidate_lists(heatmap: Heatmap, coords: np.ndarray, k: int,
                    source: str = "heatmap", ascent_iters: int = 300,
                    time_left: float = float("inf")) -> np.ndarray:
    """int32 (n, min(k, n-1)) candidate neighbours, nearest first."""
    e = heatmap.edges
    if source == "alpha":
        # Builds its own, wider k-nearest pool.
        return alpha_candidates(coords, e, k, ascent_iters, time_left)
    knn = knn_lists(coords, k)
    if source == "knn":
        return knn
    return _cand.heatmap_candidates(coords, e.indptr, e.indices, heatmap.slot_p(), knn, k)


def alpha_candidates(coords: np.ndarray, graph: EdgeSet, k: int,
                     ascent_iters: int = 300,
                     time_left: float = float("inf")) -> np.ndarray:
    """int32 (n, min(k, n-1)): the k least alpha-near neighbours, nearest first.

    The pool is ``graph`` (the Delaunay edges) plus the 10 nearest neighbours,
    so every node has at least k pool edges. Falls back to the k nearest when
    the pool is not connected (alpha needs a spanning tree). The ascent gets
    ``_ASCENT_SHARE`` of ``time_left`` seconds at most (:func:`held_karp_pi`; fewer
    rounds, down to one: alpha on plain lengths), so a short deadline at large n is
    still kept.
    """
    return alpha_candidates_pi(coords, graph, k, ascent_iters, time_left)[0]


def alpha_candidates_pi(coords: np.ndarray, graph: EdgeSet, k: int,
                        ascent_iters: int = 300, time_left: float = float("inf"),
                        pi: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`alpha_candidates`, and the Held-Karp potentials it used: float64 (n,).

    With ``pi`` given, no ascent runs: alpha is measured with those potentials (the
    partitioned search keeps each node's potential from its first cell, docs/decisions.md
    §28, and reuses it in later cells).
    """
    n = coords.shape[0]
    kk = min(k, n - 1)
    knn = knn_lists(coords, max(kk, 10))
    zero = np.zeros(n)
    if n < 4:
        return knn[:, :kk], zero
    pairs = np.concatenate([
        np.stack([graph.u, graph.v], axis=1).astype(np.int64),
        np.stack([np.repeat(np.arange(n), knn.shape[1]), knn.ravel()], axis=1)])
    pool = EdgeSet.from_pairs(n, pairs, coords)
    if pi is None:
        step = 0.2 * float(pool.length.mean()) if pool.m else 0.0
        pi, bound = held_karp_pi(pool, ascent_iters, step, _ASCENT_SHARE * time_left)
        if not np.isfinite(bound):
            return knn[:, :kk], zero
    alpha = _cand.alpha_values(n, pool.u, pool.v, pool.length,
                               np.ascontiguousarray(pi, dtype=np.float64))
    return (_cand.alpha_candidates(n, pool.indptr, pool.indices, pool.slot_edge,
                                   pool.length, alpha, kk), pi)


def held_karp_pi(pool: EdgeSet, iters: int, step: float,
                 budget: float = float("inf")) -> tuple[np.ndarray, float]:
    """Held-Karp subgradient ascent on the 1-tree bound over the edges of ``pool``.

    Runs ``iters`` rounds (fewer once the 1-tree is a tour), the step decaying
    geometrically from ``step`` (length units) to 1% of it. With a finite ``budget``
    (seconds) the rounds run in chunks of doubling size; after each chunk the measured time
    per round decides how many of the remaining rounds fit, and when that changes the plan
    the decay is steepened so that the step still ends at 1%. The first round always runs.
    Without a budget the result depends only on the arguments.
    Returns (pi float64 (n,), the best bound); (zeros, -inf) when the pool is not connected.
    """
    n = pool.n
    pi = np.zeros(n)
    vprev = np.zeros(n)
    best = np.zeros(n)
    track = np.array([step, -np.inf])
    decay = 0.01 ** (1.0 / max(iters, 1))
    timed = np.isfinite(budget)
    t_start = time.monotonic()
    plan = iters
    done = 0
    chunk = 1 if timed else iters
    while done < plan:
        todo = min(chunk, plan - done)
        t_chunk = time.monotonic()
        status, r = _cand.ascent_rounds(n, pool.u, pool.v, pool.length, todo, decay, pi,
                                        vprev, best, track)
        if status < 0:
            return np.zeros(n), -np.inf
        done += r
        if status > 0:
            break
        if timed:
            now = time.monotonic()
            per_round = max(now - t_chunk, 1e-9) / todo
            fit = int((budget - (now - t_start)) / per_round)
            new_plan = min(iters, done + max(fit, 0))
            if new_plan != plan:
                plan = new_plan
                if plan > done and track[0] > 0.0:
                    decay = (0.01 * step / track[0]) ** (1.0 / (plan - done))
            # Doubling, but about a second a chunk at most: the budget is re-planned
            # that often and a chunk never runs long past it.
            chunk = max(1, min(chunk * 2, int(1.0 / per_round)))
    return best, float(track[1])


def crossover(coords: Coords, a: np.ndarray, b: np.ndarray,
              max_tests: int = 64) -> tuple[np.ndarray, float]:
    """Partition crossover of two tours (docs/decisions.md §31): ``a`` with every part in
    which ``b`` is shorter, and can be swapped in on its own, taken from ``b``.

    Args:
        coords: as :func:`improve_tour` (points, or a path problem's ``(xy, mark)``).
        a, b: int32 (n,) tours over the same n nodes; ``a`` is the base.
        max_tests: components that a parent visits in several runs tried at most (each
            costs a walk of the child).
    Returns (child int32 (n,), gain float = length(a) - length(child) >= 0).
    """
    a = np.ascontiguousarray(a, dtype=np.int32)
    b = np.ascontiguousarray(b, dtype=np.int32)
    if a.ndim != 1 or a.shape != b.shape:
        raise ValueError(f"tours must be two (n,) arrays, got {a.shape} and {b.shape}")
    n = a.shape[0]
    rows = (coords[0] if isinstance(coords, tuple) else coords).shape[0]
    if rows != n:
        raise ValueError(f"tours have {n} nodes, coords {rows} rows")
    for name, t in (("a", a), ("b", b)):
        ok = n == 0 or (int(t.min()) >= 0 and int(t.max()) < n
                        and bool((np.bincount(t, minlength=n) == 1).all()))
        if not ok:
            raise ValueError(f"tour {name} is not a permutation of 0..{n - 1}")
    out = np.empty(n, dtype=np.int32)
    if n < 4:
        out[:] = a
        return out, 0.0
    gain, _, _ = _cross.partition_crossover(coords, a, b, out, max_tests)
    return out, float(gain)


class _Walk:
    """The state of one ILS walk: current tour, best tour, RNG state, journal."""

    def __init__(self, tour: np.ndarray, length: float, seed: int, stream: int) -> None:
        self.tour = tour.copy()
        self.best = tour.copy()
        self.best_len = length
        # One stream per walk, advanced in place by every chunk of kicks.
        self.state = _rng.seed_state(np.int64(seed), np.int64(stream))
        self.journal = np.empty((_JOURNAL_ROWS, 2), dtype=np.int64)
        self.ubuf = np.zeros(max(_JOURNAL_ROWS, 8 * tour.shape[0]) + 1, dtype=np.int32)

    def run(self, coords: Coords, neigh: np.ndarray, kicks: int, p: LSParams,
            window: int, accept: float) -> int:
        _, self.best_len, better = _search.ils(
            coords, self.tour, self.best, self.best_len, neigh, kicks,
            self.state, window, True, self.journal,
            p.lk_depth, p.lk_breadth, accept, p.kopt, self.ubuf, p.kopt_chain)
        return int(better)

    def shake(self, coords: Coords, neigh: np.ndarray, kicks: int, p: LSParams,
              window: int, tour: np.ndarray, length: float
              ) -> tuple[np.ndarray, float] | None:
        """Go on from ``tour`` moved by ``kicks`` kicks that are all kept (each still
        re-optimised): a restart near it, whose best is then its own. Returns a tour
        shorter than ``tour`` that the shake passed through, with its length, or None."""
        self.take(tour, length)
        cur, self.best_len, better = _search.ils(
            coords, self.tour, self.best, self.best_len, neigh, kicks,
            self.state, window, True, self.journal,
            p.lk_depth, p.lk_breadth, _ACCEPT_ALL, p.kopt, self.ubuf, p.kopt_chain)
        found = (self.best.copy(), float(self.best_len)) if better else None
        self.best[:] = self.tour
        self.best_len = float(cur)
        return found

    def adopt(self, other: _Walk) -> None:
        self.take(other.best, other.best_len)

    def take(self, tour: np.ndarray, length: float) -> None:
        self.tour[:] = tour
        self.best[:] = tour
        self.best_len = length


class LS:
    name = "ls"

    def __init__(self, params: LSParams) -> None:
        self.params = params

    def decode(self, heatmap: Heatmap, coords: np.ndarray, ctx: SearchContext) -> np.ndarray:
        p = self.params
        n = coords.shape[0]
        e = heatmap.edges
        order = np.lexsort((e.length, -heatmap.p)).astype(np.int64)
        tour = _construct.greedy_tour(coords, e.u, e.v, order, grid_side(n))
        if n < 4:
            return tour
        if n > p.partition_n and n > p.cell_size:
            # Too large for one search over the whole tour: docs/decisions.md §28.
            return _partition.improve_partitioned(coords, tour, ctx, p)
        neigh = candidate_lists(heatmap, coords, p.k, p.candidates, p.ascent_iters,
                                ctx.time_left())
        return improve_tour(coords, tour, neigh, ctx, p)


def improve_tour(coords: Coords, tour: np.ndarray, neigh: np.ndarray, ctx: SearchContext,
                 p: LSParams, offset: float = 0.0) -> np.ndarray:
    """Improve a given tour as `ls` does after its construction: the whole tour to a
    2-opt + Or-opt + k-opt local optimum, then the iterated local search until ``ctx``'s
    deadline or work budget, or else ``p``'s kick and stall counts.

    Args:
        coords: float64 (n, 2) on the unit square, or a path problem's ``(xy, mark)``
            (:func:`dttgf_core._kernels.tour.path_coords`; n nodes, dummy included).
        tour: int32 (n,), not modified; n >= 4.
        neigh: int32 (n, k) candidates, nearest first by the same distance as the
            kernels (a fixed partner first).
        offset: added to the kernels' closed length to give the length reported to
            ``ctx.improved`` and used for the mean edge of ``accept`` (a path problem's
            ``FIXED_BONUS`` less the fixed edge's own length).
    Returns the best int32 (n,) tour found (never longer than ``tour``).
    """
    n = tour.shape[0]
    if p.kopt_chain is None:
        p = replace(p, kopt_chain=_LONG_CHAIN if n >= _LONG_CHAIN_N else _CHAIN)
    # The whole tour goes to a k-opt local optimum first: kicks only wake the
    # nodes they touch, so a region never kicked would keep its 2-opt flaws.
    tour = descend(coords, tour, neigh, ctx, p.kopt)
    length = float(_tour.tour_length(coords, tour))
    ctx.improved(length + offset, tour)
    if n < 8 or ctx.should_stop():
        return tour

    t_end = None
    stall_limit = None
    max_kicks = p.max_kicks
    if ctx.work_s is not None:
        # Deterministic mode: the nominal seconds become a kick count, used in full.
        budget = max(1, round(ctx.work_s * p.kick_rate))
        max_kicks = budget if max_kicks is None else min(max_kicks, budget)
    elif ctx.deadline is None:
        if p.time_budget is not None:
            t_end = time.monotonic() + p.time_budget
        stall_limit = p.stall_kicks if p.stall_kicks is not None else 2 * n
        if max_kicks is None:
            max_kicks = min(10 * n, 100_000)
    window = p.window if p.window is not None else min(n, 400)
    accept = p.accept * (length + offset) / n
    walks = [_Walk(tour, length, ctx.seed, w) for w in range(p.threads)]
    pool = ThreadPoolExecutor(max_workers=p.threads) if p.threads > 1 else None
    child = np.empty(n, dtype=np.int32) if pool is not None else None
    kicks = chunk_kicks(n)
    # Restarts of one walk near an elite (docs/decisions.md §34): off with two walks,
    # which merge after every chunk instead.
    if pool is not None:
        restart = 0
    elif p.restart_stall is not None:
        restart = p.restart_stall
    else:
        restart = max(1, round(_RESTART_STALL * n)) if n <= _RESTART_MAX_N else 0
    shake = max(1, round(p.restart_shake * n))
    elite: np.ndarray | None = None
    elite_len = float("inf")
    walk_best = length
    walk_stall = 0
    per_kick: float | None = None
    done = 0
    stall = 0
    best_len = length
    try:
        while True:
            if ctx.should_stop() or (t_end is not None and time.monotonic() >= t_end):
                break
            if ctx.deadline is not None:
                # Under a deadline the run is not reproducible anyway, so the chunk
                # follows the kick rate measured on this run, first on a small probe:
                # about _CHUNK_S of work, and never much past the deadline.
                if per_kick is None:
                    kicks = min(chunk_kicks(n), _PROBE_KICKS)
                else:
                    left = ctx.time_left()
                    kicks = max(1, min(chunk_kicks(n),
                                       int(min(_CHUNK_S, left) / per_kick)))
            if restart:
                # A stall is counted by chunks: a chunk of half the limit at most.
                kicks = min(kicks, max(1, restart // 2))
            if max_kicks is not None:
                kicks = min(kicks, max_kicks - done)
                if kicks <= 0:
                    break
            t_chunk = time.monotonic()
            if pool is None:
                walks[0].run(coords, neigh, kicks, p, window, accept)
            else:
                list(pool.map(
                    lambda w, kk=kicks: w.run(coords, neigh, kk, p, window, accept), walks))
            done += kicks
            per_kick = max((time.monotonic() - t_chunk) / kicks, 1e-7)
            if restart:
                w = walks[0]
                if w.best_len < walk_best - GAIN_EPS:
                    walk_best = w.best_len
                    walk_stall = 0
                else:
                    walk_stall += kicks
                if walk_stall >= restart:
                    # The walk is stuck: its best joins the elite, and it starts again
                    # near the elite (docs/decisions.md §34).
                    elite, elite_len = _merge_elite(coords, elite, elite_len, w.best,
                                                    w.best_len)
                    # Under a deadline the shake fits the time left at the measured rate.
                    kk = shake if ctx.deadline is None else max(
                        1, min(shake, int(ctx.time_left() / per_kick)))
                    found = w.shake(coords, neigh, kk, p, window, elite, elite_len)
                    if found is not None:
                        elite, elite_len = found
                    done += kk
                    walk_best = w.best_len
                    walk_stall = 0
            lead = min(walks, key=lambda w: w.best_len)
            if child is not None:
                # Each walk improved its own places since the last merge: the child of
                # the two bests keeps both where they do not overlap (§31).
                other = walks[1] if lead is walks[0] else walks[0]
                gain, _, _ = _cross.partition_crossover(coords, lead.best, other.best, child,
                                                        _MERGE_TESTS)
                if gain > GAIN_EPS:
                    merged = float(_tour.tour_length(coords, child))
                    for w in walks:
                        w.take(child, merged)
            for w in walks:
                if w is not lead and w.best_len > lead.best_len + GAIN_EPS:
                    w.adopt(lead)
            top, top_len = _shortest(lead, elite, elite_len)
            if top_len < best_len - GAIN_EPS:
                best_len = top_len
                stall = 0
                # The lead walk's best: read (mapped or not) before the next chunk.
                ctx.improved(best_len + offset, top)
            else:
                stall += kicks
                if stall_limit is not None and stall >= stall_limit:
                    break
    finally:
        if pool is not None:
            pool.shutdown()
    return _shortest(min(walks, key=lambda w: w.best_len), elite, elite_len)[0].copy()


def _shortest(lead: _Walk, elite: np.ndarray | None, elite_len: float
              ) -> tuple[np.ndarray, float]:
    """The shorter of the lead walk's best and the elite (when there is one)."""
    if elite is not None and elite_len < lead.best_len:
        return elite, elite_len
    return lead.best, lead.best_len


def _merge_elite(coords: Coords, elite: np.ndarray | None, elite_len: float,
                 tour: np.ndarray, length: float) -> tuple[np.ndarray, float]:
    """The elite after a restarted walk's best ``tour`` (int32 (n,), ``length``) meets
    it: the partition crossover of the shorter with the longer (never longer than
    either), or a copy of ``tour`` when there is no elite yet."""
    if elite is None:
        return tour.copy(), length
    base, other = (elite, tour) if elite_len <= length else (tour, elite)
    child, gain = crossover(coords, base, other, _MERGE_TESTS)
    if gain > GAIN_EPS:
        return child, float(_tour.tour_length(coords, child))
    return base.copy(), min(elite_len, length)


def descend(coords: Coords, tour: np.ndarray, neigh: np.ndarray, ctx: SearchContext | None,
            kopt: int) -> np.ndarray:
    """2-opt + Or-opt (+ k-opt up to ``kopt``) of a copy of int32 (n,) ``tour`` to a local
    optimum over ``neigh``, or until ``ctx`` says stop; ``coords`` as
    :func:`improve_tour`. The same kernel calls as :func:`dttgf_core.decoders.tours.two_opt`
    with ``or_opt=True``, which takes plain points only."""
    out = np.ascontiguousarray(tour, dtype=np.int32).copy()
    nb_ = np.ascontiguousarray(neigh)
    while True:
        moves = _search.two_opt(coords, out, nb_, _DESCENT_MOVES, True, kopt)
        if moves < _DESCENT_MOVES or (ctx is not None and ctx.should_stop()):
            return out


@DECODERS.register(
    "ls", params_class=LSParams, kind="decoder",
    stops="the time limit; without one, max_kicks (min(10 n, 100000)) or stall_kicks (2 n) "
          "kicks without a new best, or time_budget seconds; in deterministic mode "
          "time limit x kick_rate kicks; an explicit max_kicks ends it earlier in any mode; "
          "above partition_n (200000) sites, which it searches cell by cell, the same per "
          "cell, and without a time limit or in deterministic mode after partition_rounds "
          "(3) rounds of cells")
def _make(**params: object) -> LS:
    return LS(build_params(LSParams, "decoder_params", params))
