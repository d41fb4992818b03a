"""`mcts`: the Monte Carlo tree search decoder of Fu, Qiu & Zha (AAAI 2021).

Candidates are each node's heatmap edges with P >= ``p_min``, highest P first, at most
``candidates`` a node; rows with fewer than ``min_candidates`` are padded with k-nearest
neighbours. Weights W start at 100·P; Q (per candidate slot) and M (per node) count
visits. All of them live on the (n, candidates) slots, never n x n.

One restart: a W-biased sampled tour (the decoders' one sampler, reading W in place),
2-opt over the candidates, then MCTS steps of up to H·n sampled k-opt actions (depth <=
``max_depth``), each step applying the first improving action, until a step finds none
(a local optimum). Every improvement Δ on a tour of length L adds β(e^{Δ/L} − 1) to W on
its new edges, so later actions and restarts lean towards edges that paid off. The next
restart continues from the best tour if no search has restarted from it yet, else draws
a new tour from the learned W.

Decisions where the paper leaves room (the measurements behind them are in BENCHMARKS.md):

* Ω_i, the row mean in Z = W/Ω + α·sqrt(ln(M+1)/(Q+1)), is over the whole n-entry row
  (zero off the candidates), as in Fu et al.'s code: W/Ω ~ n·P then dominates the
  exploration term and the draws follow the heatmap, where a mean over the candidate
  slots would make W/Ω ~ 1 and the draws near uniform.
* M_i counts every expansion of node i, chosen or not, so Z >= 1 cannot starve a node.
* An action drops either tour edge of a₁ (``both_ends``; Fu et al. take succ(a₁) only),
  doubling the actions reachable from a₁.
* H stays at the paper's 10 by default. At n in the thousands a restart with H = 10 ends
  its MCTS phase early and a fresh W-biased restart rarely catches up with the best tour,
  so long runs at large n should pass a much larger H (BENCHMARKS.md gives the values
  used at TSP-10000).
* Which heatmap suits mcts depends on n and budget (BENCHMARKS.md compares ``softdist``
  with ``gcn`` + warm-up).

Stopping: a time limit the caller gives is a budget to use, so under a deadline (or a
deterministic work budget) only that budget and a cancel end the search by default. The
two bounds of its own, ``T`` (a time budget of T·n seconds) and ``patience`` (that many
consecutive restarts that did not improve the best tour), default to ``"auto"``: the
paper's :data:`AUTO_T` seconds a node and :data:`AUTO_PATIENCE` stale restarts for a
call without a time limit, so that such a call ends once the search stalls, and neither
under one, where twenty stale restarts in a row come well before convergence and T·n is
shorter than the limit at small n (0.1 s a node is 3 s for 30 sites). A number given
explicitly applies in every mode; ``None`` turns the bound off. ``max_restarts`` ends
the search after that many restarts in all (None: no limit).

Wall clock: numba cannot read the clock, so the search runs in chunks of a bounded
amount of work (``_CHUNK_WORK``); between chunks Python checks the deadline and the
cancel flag and reports improvements of the best tour. A valid tour is always returned:
with an expired deadline, the first sampled tour.

Threads: ``threads`` independent searches (own W, Q, M, numpy Generator and kernel RNG
state, derived from ``ctx.seed`` and the search's index) run their chunks in parallel in
Python threads on ``nogil`` kernels, in lock-step rounds; only the main thread touches
the context. After each round the best tour is taken over all searches, and a search
that ends a restart takes the best tour as its next start if no search has started from
it yet. Because rounds are lock-step and chunks are sized in work, not time, nothing
depends on thread timing: a given seed and thread count give the same tour on every run
(though not the same tour for one thread and two) as long as no deadline, T·n budget or
cancel cuts the search; when one does, the result depends on how many rounds fitted,
which depends on the machine's load. Lock-step rounds cost some idle time when the
other core is busy: the faster search waits for the slower at each round.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import Literal

import numpy as np

from dttgf_core._kernels import GAIN_EPS
from dttgf_core._lazy import lazy_module
from dttgf_core.callbacks import SearchContext
from dttgf_core.decoders.base import DECODERS, grid_side
from dttgf_core.decoders.tours import sample_tour, tour_length
from dttgf_core.graph import Heatmap, knn_lists
from dttgf_core.params import bounded, build_params, host_only

_kernels = lazy_module("dttgf_core.decoders.mcts._kernels")
_rng = lazy_module("dttgf_core._kernels.rng")

# Work units (candidate scans plus reversal swaps) per round: a few milliseconds
# on one core, so deadlines and cancels are seen within that, and a search that
# ends its restart early in a round leaves the other thread alone only briefly.
_CHUNK_WORK = 1_000_000
# Stale restarts, and seconds per node, that end a search without a deadline
# (``patience="auto"``, ``T="auto"``; the paper's T).
AUTO_PATIENCE = 20
AUTO_T = 0.1
# Work charged per node for drawing a tour.
_SAMPLE_WORK = 10

_NEW, _TWO_OPT, _MCTS, _DONE = range(4)


@dataclass(frozen=True)
class MCTSParams:
    """T: seconds per node, a budget of T·n (None: only the time limit, patience and
    max_restarts stop; "auto": AUTO_T without a time limit, none under one).
    alpha: weight of the exploration term of Z. beta: scale of the W update.
    H: an MCTS step draws up to H·n actions.
    max_depth: the deepest k-opt action. candidates: candidate slots per node;
    min_candidates: pad rows up to this many with nearest neighbours; p_min:
    the smallest P of a heatmap candidate. patience: stop after this many
    consecutive restarts without a new best (None: never; "auto": AUTO_PATIENCE
    without a deadline, never under one). max_restarts: stop
    after this many restarts (None: never). first_gain: close an action at its
    first positive gain, as Fu et al.'s code does (False: extend it while the
    open gain exceeds the best closing gain; measured worse, BENCHMARKS.md). both_ends:
    drop either tour edge of a₁ (False: succ(a₁) only). gain_prune: stop
    extending an action once its open gain (removed minus added length) is
    <= 0, Lin–Kernighan's gain criterion; not in Fu et al., so off by default.
    threads: parallel searches. work_rate: work units (candidate scans plus reversal
    swaps) per nominal second and search in deterministic mode
    (``SearchContext.work_s``), where the budget is that many lock-step rounds."""

    T: float | Literal["auto"] | None = bounded(10.0, default="auto")
    alpha: float = 1.0
    beta: float = 10.0
    H: int = bounded(100, default=10)
    max_depth: int = bounded(50, default=10)
    candidates: int = bounded(50, default=10)
    min_candidates: int = bounded(50, default=5)
    p_min: float = 1e-4
    patience: int | Literal["auto"] | None = bounded(1_000_000, default="auto")
    max_restarts: int | None = bounded(1_000_000, default=None)
    first_gain: bool = True
    both_ends: bool = True
    gain_prune: bool = False
    threads: int = host_only(default=2)
    work_rate: float = bounded(2e10, default=2e8)

    def __post_init__(self) -> None:
        if isinstance(self.T, str):
            if self.T != "auto":
                raise ValueError(f"T must be a number > 0, 'auto' or None, got {self.T!r}")
        elif self.T is not None and not self.T > 0:
            raise ValueError(f"T must be > 0 (or None), got {self.T}")
        if not self.alpha >= 0:
            raise ValueError(f"alpha must be >= 0, got {self.alpha}")
        if not self.work_rate > 0:
            raise ValueError(f"work_rate must be > 0, got {self.work_rate}")
        if not self.beta >= 0:
            raise ValueError(f"beta must be >= 0, got {self.beta}")
        for name in ("H", "max_depth", "candidates", "min_candidates", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name} must be >= 1, got {getattr(self, name)}")
        if self.min_candidates > self.candidates:
            raise ValueError(f"min_candidates must be <= candidates ({self.candidates}), "
                             f"got {self.min_candidates}")
        if not (self.p_min >= 0 and np.isfinite(self.p_min)):
            raise ValueError(f"p_min must be a finite number >= 0, got {self.p_min}")
        if isinstance(self.patience, str) and self.patience != "auto":
            raise ValueError(f"patience must be an integer >= 1, 'auto' or None, "
                             f"got {self.patience!r}")
        for name in ("patience", "max_restarts"):
            v = getattr(self, name)
            if isinstance(v, int) and v < 1:
                raise ValueError(f"{name} must be >= 1 (or None), got {v}")


@dataclass(frozen=True)
class Candidates:
    """cand int32 (n, cap), ncand int32 (n,), twin int32 (n, cap) (see _kernels);
    w0 float64 (n, cap) the initial W = 100·P; row_start / row_end int64 (n,) the slot
    range of each row in ``cand.ravel()``, for the shared sampler."""

    cand: np.ndarray
    ncand: np.ndarray
    twin: np.ndarray
    w0: np.ndarray
    row_start: np.ndarray
    row_end: np.ndarray


def build_candidates(heatmap: Heatmap, coords: np.ndarray, params: MCTSParams) -> Candidates:
    """Candidate lists of ``heatmap`` over float64 (n, 2) ``coords``."""
    e = heatmap.edges
    knn = knn_lists(coords, 2 * params.min_candidates)
    cand, ncand, p, twin = _kernels.build_candidates(
        e.indptr, e.indices, heatmap.slot_p(), knn, params.candidates,
        params.min_candidates, params.p_min)
    row_start = np.arange(cand.shape[0], dtype=np.int64) * cand.shape[1]
    return Candidates(cand, ncand, twin, 100.0 * p, row_start, row_start + ncand)


def search_seed(seed: int, k: int) -> np.random.Generator:
    """The RNG of search ``k`` under context seed ``seed``."""
    return np.random.default_rng(np.random.SeedSequence([seed, k]))


class Search:
    """One independent search: its own W, Q, M, RNG and current tour.

    ``rng`` draws the start nodes of sampled tours; the kernels draw from ``state``
    (int64 (3,), taken from ``rng`` once), which they advance in place.

    ``advance`` does a bounded amount of work through the phases of a restart
    (new tour -> 2-opt -> MCTS -> done); ``tour`` int32 (n,) / ``pos`` int64
    (n,) / ``length`` are the current tour, valid once the first is drawn.
    """

    def __init__(self, coords: np.ndarray, cands: Candidates, params: MCTSParams,
                 rng: np.random.Generator) -> None:
        self.coords = coords
        self.c = cands
        self.params = params
        self.rng = rng
        self.state = _rng.state_from(rng)
        n = coords.shape[0]
        self.g = grid_side(n)
        self.W = cands.w0.copy()
        self.Wsum = self.W.sum(axis=1)
        self.Q = np.zeros(cands.cand.shape, dtype=np.int32)
        self.Qis = np.ones(cands.cand.shape, dtype=np.float64)
        self.M = np.zeros(n, dtype=np.int64)
        self.step = np.zeros(1, dtype=np.int64)
        self.queue = np.empty(n, dtype=np.int64)
        self.inq = np.empty(n, dtype=np.bool_)
        self.qstate = np.zeros(2, dtype=np.int64)
        self.tour = np.arange(n, dtype=np.int32)
        self.pos = np.arange(n, dtype=np.int64)
        self.length = np.inf
        self.phase = _NEW
        # Driver bookkeeping: has this restart improved the best tour?
        self.improved = False

    def _set_tour(self, tour: np.ndarray) -> None:
        self.tour = np.ascontiguousarray(tour, dtype=np.int32)
        self.pos = np.empty(self.tour.shape[0], dtype=np.int64)
        self.pos[self.tour] = np.arange(self.tour.shape[0])
        self.length = tour_length(self.coords, self.tour)
        self.step[0] = 0

    def new_tour(self) -> None:
        n = self.coords.shape[0]
        start = int(self.rng.integers(n))
        # Ravelled views: the sampler reads the live W without a copy.
        tour = sample_tour(self.coords, self.c.row_start, self.c.row_end,
                           self.c.cand.ravel(), self.W.ravel(), start, self.g, self.state)
        self._set_tour(tour)
        _kernels.two_opt_queue(self.tour, self.queue, self.inq, self.qstate)
        self.phase = _TWO_OPT

    def adopt(self, tour: np.ndarray) -> None:
        """Continue from ``tour`` (copied): MCTS straight away, it is 2-opt already."""
        self._set_tour(tour.copy())
        self.phase = _MCTS

    def advance(self, work: int = _CHUNK_WORK) -> None:
        """Run the phases in order for about ``work`` units, or until the restart ends.

        Phases chain within one call so that, in lock-step rounds, a search
        idles only after the end of a restart, not at every phase change.
        """
        p = self.params
        c = self.c
        n = self.coords.shape[0]
        left = work
        while left > 0 and self.phase != _DONE:
            if self.phase == _NEW:
                self.new_tour()
                left -= _SAMPLE_WORK * n
            elif self.phase == _TWO_OPT:
                done, self.length, used = _kernels.two_opt_w(
                    self.coords, c.cand, c.ncand, self.W, self.Wsum, self.tour, self.pos,
                    self.queue, self.inq, self.qstate, self.length, p.beta, left)
                left -= used
                if done:
                    self.phase = _MCTS
            else:
                _, local_opt, self.length, used = _kernels.mcts_chunk(
                    self.coords, c.cand, c.ncand, c.twin, self.W, self.Wsum, self.Q, self.Qis,
                    self.M, self.tour, self.pos, self.step, self.length, p.alpha, p.beta,
                    p.max_depth, p.H * n, p.first_gain, p.both_ends, p.gain_prune, left,
                    self.state)
                left -= used
                if local_opt:
                    self.phase = _DONE


class MCTS:
    name = "mcts"

    def __init__(self, params: MCTSParams) -> None:
        self.params = params

    def decode(self, heatmap: Heatmap, coords: np.ndarray, ctx: SearchContext) -> np.ndarray:
        p = self.params
        t_start = time.monotonic()
        coords = np.ascontiguousarray(coords, dtype=np.float64)
        n = coords.shape[0]
        if n < 4:
            return np.arange(n, dtype=np.int32)
        stop_at = np.inf if ctx.deadline is None else ctx.deadline
        # A time limit (a deadline, or deterministic mode's work budget) is the budget;
        # the "auto" bounds stand in for it only when the caller gave none.
        budgeted = ctx.deadline is not None or ctx.work_s is not None
        patience = p.patience
        if patience == "auto":
            patience = None if budgeted else AUTO_PATIENCE
        T = p.T
        if T == "auto":
            T = None if budgeted else AUTO_T
        if T is not None:
            stop_at = min(stop_at, t_start + T * n)
        max_rounds: int | None = None
        if ctx.work_s is not None:
            # Deterministic mode: the nominal seconds (capped by an explicit T·n) become a
            # count of lock-step rounds, used in full; no clock is read.
            nominal = ctx.work_s if T is None else min(ctx.work_s, T * n)
            max_rounds = max(1, math.ceil(nominal * p.work_rate / _CHUNK_WORK))
            stop_at = np.inf

        def out_of_time() -> bool:
            return ctx.should_stop() or time.monotonic() >= stop_at

        cands = build_candidates(heatmap, coords, p)
        searches = [Search(coords, cands, p, search_seed(ctx.seed, k)) for k in range(p.threads)]
        searches[0].new_tour()
        best = searches[0].tour.copy()
        best_len = searches[0].length
        version = 1
        ctx.improved(best_len, best)
        if out_of_time():
            return best

        pool = ThreadPoolExecutor(max_workers=p.threads - 1) if p.threads > 1 else None
        restarts = 0
        rounds = 0
        stale = 0
        handed = 0
        try:
            while True:
                if pool is None:
                    searches[0].advance()
                else:
                    futs = [pool.submit(s.advance) for s in searches[1:]]
                    searches[0].advance()
                    for f in futs:
                        f.result()
                for s in searches:
                    if s.length < best_len - GAIN_EPS:
                        best = s.tour.copy()
                        best_len = tour_length(coords, best)
                        version += 1
                        s.improved = True
                        stale = 0
                        ctx.improved(best_len, best)
                finished = False
                for s in searches:
                    if s.phase != _DONE:
                        continue
                    restarts += 1
                    stale = 0 if s.improved else stale + 1
                    s.improved = False
                    if ((patience is not None and stale >= patience)
                            or (p.max_restarts is not None and restarts >= p.max_restarts)):
                        finished = True
                        break
                    if handed < version:
                        handed = version
                        s.adopt(best)
                    else:
                        s.phase = _NEW
                rounds += 1
                if finished or out_of_time() or (max_rounds is not None
                                                 and rounds >= max_rounds):
                    break
        finally:
            if pool is not None:
                pool.shutdown(wait=True)
        return best


@DECODERS.register(
    "mcts", params_class=MCTSParams, kind="decoder",
    stops="the time limit, used in full; without one, after 20 restarts in a row "
          "without a new best (patience \"auto\") or T*n seconds (T \"auto\": 0.1 s a "
          "node); in deterministic mode time limit x work_rate work units; an explicit "
          "T, patience or max_restarts ends it earlier in any mode")
def _make(**params: object) -> MCTS:
    return MCTS(build_params(MCTSParams, "decoder_params", params))
