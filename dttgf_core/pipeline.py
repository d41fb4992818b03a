"""``solve``: the whole DTTGF pipeline, stage by stage."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from dttgf_core import defaults
from dttgf_core._kernels import GAIN_EPS
from dttgf_core.cache import StageCache, graph_digest, heatmap_digest
from dttgf_core.callbacks import Callbacks, NullCallbacks, SearchContext
from dttgf_core.decoders import get_decoder
from dttgf_core.decoders.tours import tour_length as unit_tour_length
from dttgf_core.delaunay import delaunay_graph
from dttgf_core.errors import InvalidInputError
from dttgf_core.graph import EdgeSet, Heatmap
from dttgf_core.instance import TourExpander, make_instance, tour_length
from dttgf_core.merging import HeatmapMerger
from dttgf_core.params import build_params
from dttgf_core.routing import Fleet, Plan, RoutingParams, plan_routes, routing_share
from dttgf_core.sampling import SamplingParams, sample_subgraphs
from dttgf_core.subsolvers import OneStageSolver, SubSolver, get_subsolver
from dttgf_core.warmup import WarmupParams, WarmupResult, warm_up

R = TypeVar("R")

STAGES = ("delaunay", "sampling", "subsolve", "merge", "warmup", "decode", "route")

# Sub-graphs solved per sub-solver call: bounds the (k, s, s) sub-heatmap
# memory (2048 * 50 * 50 * 8 B = 41 MB) and lets a deadline or a cancel
# interrupt sub-solving between chunks.
SUBSOLVE_CHUNK = 2048

# When a time limit is set, the warm-up may use this share of what is left
# after the heatmap is built; the decoder gets the rest.
WARMUP_SHARE = 0.5


@dataclass(frozen=True)
class SolveStats:
    """Counts and flags of one :func:`solve` call.

    Attributes:
        n, n_unique: input points and distinct points.
        subgraphs: sub-graphs sampled; subgraphs_solved: those solved before a
            deadline or a cancel (all of them otherwise); subgraph_size: |Vsub|.
            All three are 0 when the heatmap came from the cache or the
            instance was trivial.
        heatmap_edges: edges with P > 0 in the merged heatmap.
        graph_cached, heatmap_cached: the Delaunay graph / merged heatmap came
            from the ``cache`` given to :func:`solve`.
        warmup: the warm-up ran; warmup_iterations / warmup_improvements: its
            edges tried and accepted; warmup_length: its best tour in input
            units (None when it did not run).
        cancelled: the callbacks asked to stop; time_limit_hit: the deadline passed.
        deterministic: no clock decided anything (deterministic mode, or no time
            limit): the same call gives the same tour, unless it was cancelled.
        elapsed_s: wall-clock seconds of the whole call.
    """

    n: int
    n_unique: int
    subgraphs: int = 0
    subgraphs_solved: int = 0
    subgraph_size: int = 0
    heatmap_edges: int = 0
    graph_cached: bool = False
    heatmap_cached: bool = False
    warmup: bool = False
    warmup_iterations: int = 0
    warmup_improvements: int = 0
    warmup_length: float | None = None
    cancelled: bool = False
    time_limit_hit: bool = False
    deterministic: bool = True
    elapsed_s: float = 0.0


@dataclass(frozen=True)
class HeatmapStats:
    """What :func:`build_heatmap` did: sub-graphs sampled and solved, |Vsub|,
    and the merged heatmap's edges with P > 0."""

    subgraphs: int
    subgraphs_solved: int
    subgraph_size: int
    heatmap_edges: int

    @property
    def complete(self) -> bool:
        """Every sampled sub-graph was solved (no deadline or cancel cut it short)."""
        return self.subgraphs_solved == self.subgraphs


@dataclass(frozen=True)
class SolveResult:
    """The outcome of :func:`solve`.

    Attributes:
        tour: int32 (n,), 0-based indices into the input coordinates.
        length: closed-tour length in input units.
        timings: seconds per stage (stages that did not run are absent).
        stats: counts and flags, see :class:`SolveStats`.
        heatmap: the final heatmap over the distinct points (unit square), or None
            when the instance was trivial.
        plan: the routes (:class:`~dttgf_core.routing.Plan`); without a fleet, one
            closed route from ``home`` through every site (``tour`` rotated to start
            there). ``tour`` and ``length`` are the giant tour the routes were split from.
    """

    tour: np.ndarray
    length: float
    solver: str
    decoder: str
    seed: int
    timings: dict[str, float]
    stats: SolveStats
    plan: Plan
    heatmap: Heatmap | None = None


class _Stages:
    """Times stages and reports their start and end."""

    def __init__(self, callbacks: Callbacks) -> None:
        self.callbacks = callbacks
        self.timings: dict[str, float] = {}

    def run(self, stage: str, fn: Callable[..., R], *args: Any, **kwargs: Any) -> R:
        self.callbacks.on_stage_start(stage)
        t = time.perf_counter()
        out = fn(*args, **kwargs)
        dt = time.perf_counter() - t
        self.timings[stage] = dt
        self.callbacks.on_stage_end(stage, dt)
        return out


def build_heatmap(unit: np.ndarray, graph: EdgeSet, solver: SubSolver, *,
                  sampling: SamplingParams | None = None, seed: int = 0,
                  ctx: SearchContext | None = None,
                  stages: _Stages | None = None) -> tuple[Heatmap, HeatmapStats]:
    """Sampling, sub-graph solving and merging (stages 3-5).

    unit: float64 (n, 2), distinct points on the unit square. Returns the merged,
    Delaunay-filtered heatmap and stage statistics.
    """
    st = stages or _Stages(NullCallbacks())
    sampling = sampling or SamplingParams()
    size = sampling.size or solver.subgraph_size
    batch = st.run("sampling", sample_subgraphs, graph, unit, size, sampling)

    merger = HeatmapMerger(graph)
    solved = 0

    def _solve() -> None:
        nonlocal solved
        for i, chunk in enumerate(batch.chunks(SUBSOLVE_CHUNK)):
            if i > 0 and ctx is not None and ctx.should_stop():
                break
            if isinstance(solver, OneStageSolver):
                merger.add_tours(chunk.nodes, solver.solve_tours(chunk, seed + i))
            else:
                merger.add_heatmaps(chunk.nodes, solver.solve_heatmaps(chunk, seed + i))
            solved += chunk.count

    # Solving and merging are interleaved per chunk for bounded memory;
    # their time is reported together as "subsolve", the final division as "merge".
    st.run("subsolve", _solve)
    heatmap = st.run("merge", merger.result)
    return heatmap, HeatmapStats(subgraphs=batch.count, subgraphs_solved=solved,
                                 subgraph_size=batch.size,
                                 heatmap_edges=int((heatmap.p > 0).sum()))


def solve(coords: object, *, solver: str = defaults.SOLVER, decoder: str = defaults.DECODER,
          warmup: bool | None = defaults.WARMUP, time_limit: float | None = defaults.TIME_LIMIT,
          seed: int = defaults.SEED,
          callbacks: Callbacks | None = None,
          solver_params: dict[str, Any] | None = None,
          decoder_params: dict[str, Any] | None = None,
          warmup_params: dict[str, Any] | None = None,
          sampling_params: dict[str, Any] | None = None,
          cache: StageCache | None = None, deterministic: bool = defaults.DETERMINISTIC,
          home: int = defaults.HOME, fleet: Fleet | None = None,
          routing_params: dict[str, Any] | None = None,
          hold_s: np.ndarray | None = None) -> SolveResult:
    """Plan a tour with DTTGF.

    Args:
        coords: array-like (n, 2) of finite coordinates in any units.
        solver: a name from ``SUBSOLVERS`` (``softdist``, ``heuristic``, ``insertion``, ...).
        decoder: a name from ``DECODERS`` (``sample2opt``, ``greedy``, ...).
        warmup: run the pseudo-RL warm-up before decoding. None (default) runs it
            for one-stage sub-solvers only: the paper tailors it to their sparse
            heatmaps, and on dense two-stage heatmaps it concentrates P on one
            tour and made our S+2-opt tours worse (see BENCHMARKS.md).
        time_limit: wall-clock seconds for the whole call. The result comes
            within it plus one local-search chunk (chunks are sized so the
            deadline is polled every few tens of milliseconds; at very large n
            one pass over the start tour can take longer), and numba's
            first-call load of compiled kernels, which the time limit does not
            cover.
        seed: the same seed gives the same tour (under a wall-clock time limit only
            as far as the clock allows; see ``deterministic``).
        deterministic: turn ``time_limit`` from a deadline into a work budget, so
            that the same call gives the same tour on any machine and any load:
            nothing reads the clock, sub-solving and the warm-up run to their work
            counts, and the decoder gets ``time_limit`` (less the warm-up's share when
            it runs) as nominal seconds, which it converts to kicks, samples or work
            units by a fixed rate parameter (``SearchContext.work_s``). The call can
            then take more or less wall time than ``time_limit``; a cancel still
            stops it. Without a time limit every call is deterministic already.
        callbacks: stage start/end, improvements and the cancel poll.
        home: the row of ``coords`` that routes start at unless a vehicle names its own
            start (without a fleet: where the one closed route starts).
        fleet: the vehicles and the objective (:class:`~dttgf_core.routing.Fleet`);
            None is one vehicle flying one closed route. With a fleet the giant tour
            gets ``1 - routing_share`` of the time limit and the routing stage (split,
            inter-route moves, per-route local search) the rest; for min_total the share
            grows with the routes the fleet is expected to need (docs/decisions.md §32).
        routing_params: :class:`~dttgf_core.routing.RoutingParams` fields.
        hold_s: float64 (n,) loiter seconds per site, for route durations (None: 0).
        cache: where the Delaunay graph and the merged heatmap are looked up
            before their stages run, and stored after (see
            :mod:`dttgf_core.cache`; e.g. a :class:`~dttgf_core.cache.MemoryCache`).
            A heatmap cut short by the deadline or a cancel is not stored.
    Returns:
        A :class:`SolveResult`; lengths are in input units.
    """
    cb = callbacks or NullCallbacks()
    t0 = time.monotonic()
    if time_limit is not None and not time_limit > 0:
        raise InvalidInputError("time_limit", f"must be > 0 seconds, got {time_limit}")
    inst = make_instance(coords)
    if isinstance(home, bool) or not 0 <= int(home) < inst.n:
        raise InvalidInputError("home", f"row {home!r} is not one of the {inst.n} sites")
    rparams = build_params(RoutingParams, "routing_params", routing_params or {})
    resolved = fleet.resolved(inst.n, int(home)) if fleet is not None else None
    share = routing_share(resolved, inst.coords, rparams) if resolved is not None else 0.0
    sub = get_subsolver(solver, **(solver_params or {}))
    dec = get_decoder(decoder, **(decoder_params or {}))
    wu_params = build_params(WarmupParams, "warmup_params", warmup_params or {})
    sp = build_params(SamplingParams, "sampling_params", sampling_params or {})
    deadline: float | None = None
    tour_deadline: float | None = None
    if time_limit is not None and not deterministic:
        deadline = t0 + time_limit
        # The giant tour's own deadline leaves the routing stage its share.
        tour_deadline = t0 + time_limit * (1.0 - share)
    if warmup is None:
        warmup = isinstance(sub, OneStageSolver)
    work_s = None
    if deterministic and time_limit is not None:
        work_s = time_limit * (1.0 - share) * (1.0 - WARMUP_SHARE if warmup else 1.0)
    # Best tours so far go to TourCallbacks as input rows (every row once, duplicates
    # next to their representative, as the final tour): O(n) a tour, and only when the
    # callbacks want one (TourCallbacks.wants_tour).
    expand = TourExpander(inst)
    ctx = SearchContext(seed=seed, deadline=tour_deadline, callbacks=cb,
                        length_scale=inst.scale, t0=t0, work_s=work_s, tour_map=expand)
    st = _Stages(cb)
    unit = inst.unit
    hstats = HeatmapStats(0, 0, 0, 0)
    graph_cached = heatmap_cached = False
    wres: WarmupResult | None = None

    def finish(unique_tour: np.ndarray, hm: Heatmap | None) -> SolveResult:
        tour = expand(unique_tour.astype(np.int32))
        rctx = SearchContext(seed=seed, deadline=deadline, callbacks=cb, stage="route",
                             length_scale=1.0, t0=t0,
                             work_s=None if not deterministic or time_limit is None
                             else time_limit * share)
        plan = st.run("route", plan_routes, inst.coords, tour, resolved, int(home), rctx,
                      rparams, hold_s=hold_s)
        ctx.cancelled = ctx.cancelled or rctx.cancelled
        stats = SolveStats(
            n=inst.n, n_unique=inst.n_unique, subgraphs=hstats.subgraphs,
            subgraphs_solved=hstats.subgraphs_solved, subgraph_size=hstats.subgraph_size,
            heatmap_edges=hstats.heatmap_edges, graph_cached=graph_cached,
            heatmap_cached=heatmap_cached, warmup=wres is not None,
            warmup_iterations=wres.iterations if wres else 0,
            warmup_improvements=wres.improvements if wres else 0,
            warmup_length=wres.length * inst.scale if wres else None,
            cancelled=ctx.cancelled,
            time_limit_hit=deadline is not None and time.monotonic() > deadline,
            deterministic=deadline is None, elapsed_s=time.monotonic() - t0)
        return SolveResult(tour=tour, length=tour_length(inst.coords, tour), solver=solver,
                           decoder=decoder, seed=seed, timings=st.timings, stats=stats,
                           plan=plan, heatmap=hm)

    if inst.n_unique <= 3:
        # Every order of at most three points is the same closed tour.
        return finish(np.arange(inst.n_unique, dtype=np.int32), None)

    graph: EdgeSet | None = None
    heatmap: Heatmap | None = None
    if cache is not None:
        gkey = graph_digest(unit)
        # The resolved params, so that an omitted default and the same value
        # given explicitly share one entry.
        hkey = heatmap_digest(unit, solver, getattr(sub, "params", solver_params or {}),
                              sub.version, sp)
        graph = cache.get_graph(gkey, unit)
        # A heatmap is stored only after its graph, so a graph miss is taken as
        # a heatmap miss: one lookup instead of two on the common cold path.
        if graph is not None:
            heatmap = cache.get_heatmap(hkey, unit)
        graph_cached, heatmap_cached = graph is not None, heatmap is not None
    if graph is None:
        graph = st.run("delaunay", delaunay_graph, unit)
        if cache is not None:
            cache.put_graph(gkey, graph)
    if heatmap is None:
        heatmap, hstats = build_heatmap(unit, graph, sub, sampling=sp, seed=seed, ctx=ctx,
                                        stages=st)
        # A heatmap cut short by the deadline or a cancel would be replayed
        # for calls that have the time to build the whole one.
        if cache is not None and hstats.complete:
            cache.put_heatmap(hkey, heatmap)
    else:
        hstats = HeatmapStats(0, 0, 0, int((heatmap.p > 0).sum()))

    fallback: np.ndarray | None = None
    fallback_len = np.inf
    if warmup:
        wctx = SearchContext(seed=seed, callbacks=cb, stage="warmup",
                             length_scale=inst.scale, t0=t0, tour_map=expand)
        if deadline is not None:
            wctx.deadline = time.monotonic() + WARMUP_SHARE * max(0.0, ctx.time_left())
        wres = st.run("warmup", warm_up, heatmap, unit, wctx, wu_params)
        ctx.cancelled = wctx.cancelled
        heatmap = wres.heatmap
        fallback, fallback_len = wres.tour, wres.length

    tour = st.run("decode", dec.decode, heatmap, unit, ctx)
    tour_len = unit_tour_length(unit, tour)
    if fallback is not None and fallback_len < tour_len - GAIN_EPS:
        # The warm-up's best S+2-opt tour is a valid answer too; never return worse.
        tour, tour_len = fallback, fallback_len
    # The decoded tour once more, after the stage ended: callbacks that throttle tours
    # (TourCallbacks.wants_tour) can take the final one here, so that even a short search
    # leaves a published best tour before the routing stage.
    ctx.offer_tour(tour, tour_len * inst.scale)
    return finish(tour, heatmap)


# Nominal seconds of a kernel-loading run (deterministic mode: a work count).
LOAD_WORK_S = 0.05


def load_kernels(*, n: int = 64, solver: str = defaults.SOLVER,
                 decoder: str = defaults.DECODER, warmup: bool | None = None,
                 solver_params: dict[str, Any] | None = None,
                 decoder_params: dict[str, Any] | None = None,
                 routing: bool = False, partition: bool = False) -> float:
    """Solve ``n`` random points once so that the numba kernels this configuration
    reaches are loaded (or compiled, on a cold cache) and learned models are in
    memory. Returns seconds.

    A process's first kernel call imports numba, starts its code generator and loads
    the kernel from the cache; callers with a time limit (the CLI, the workers) pay
    that here instead of inside it. The run is in deterministic mode with a budget
    of :data:`LOAD_WORK_S` nominal seconds: no deadline can cut it before it reaches
    a kernel, however long compiling takes, and its work is bounded by counts
    whatever the params (e.g. ``mcts`` with a long ``T`` and no patience).

    ``routing``: also plan a range-limited fleet and an open path over the same points,
    which reaches the split, inter-route and path-search kernels (the path kernels are
    a separate compilation of the search, see ``dttgf_core/_kernels/tour.py``).
    ``partition``: with the `ls` decoder, also run its cell-by-cell search (the one it
    uses above ``partition_n`` sites, docs/decisions.md §28) on a small instance.
    """
    t = time.perf_counter()
    pts = np.random.default_rng(0).random((n, 2))
    fleets: list[Fleet | None] = [None]
    if routing:
        from dttgf_core.routing import Vehicle

        # A range that forces a few closed routes, a waypoint cap that keeps each route
        # above the exact-enumeration size (so the search kernels run), an open path.
        reach = 2.0 * float(np.hypot(*(pts - pts[0]).T).max())
        fleets += [Fleet((Vehicle(start=0, max_distance=reach + 1.0),)),
                   Fleet((Vehicle(start=0, max_sites=max(12, n // 4)),)),
                   Fleet((Vehicle(start=0, end=None),))]
    for fleet in fleets:
        solve(pts, solver=solver, decoder=decoder, warmup=warmup, time_limit=LOAD_WORK_S,
              deterministic=True, solver_params=solver_params,
              decoder_params=decoder_params, fleet=fleet)
    if partition and decoder == "ls":
        # Two cells of the smallest size the params allow.
        cells = {"partition_n": 0, "cell_size": 100}
        solve(np.random.default_rng(1).random((240, 2)), solver=solver, decoder=decoder,
              warmup=warmup, time_limit=LOAD_WORK_S, deterministic=True,
              solver_params=solver_params, decoder_params={**(decoder_params or {}), **cells})
    return time.perf_counter() - t
