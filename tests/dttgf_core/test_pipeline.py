import time

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import dttgf_core
from dttgf_core import DECODERS, SUBSOLVERS, InvalidInputError, UnknownNameError, solve
from dttgf_core.instance import make_instance
from dttgf_core.pipeline import load_kernels
from dttgf_core.subsolvers import OneStageSolver
from tests.naive import brute_force_tour, is_permutation, tour_length


class Recorder:
    def __init__(self, stop_after: float | None = None) -> None:
        self.events: list[tuple] = []
        self.t0 = time.monotonic()
        self.stop_after = stop_after

    def on_stage_start(self, stage):
        self.events.append(("start", stage))

    def on_stage_end(self, stage, seconds):
        self.events.append(("end", stage, seconds))

    def on_improvement(self, stage, length, elapsed):
        self.events.append(("improve", stage, length))

    def should_stop(self):
        return self.stop_after is not None and time.monotonic() - self.t0 > self.stop_after


@pytest.mark.parametrize("solver", SUBSOLVERS.names())
@pytest.mark.parametrize("decoder", DECODERS.names())
def test_every_solver_decoder_pair_plans_a_valid_tour(solver, decoder):
    c = np.random.default_rng(7).random((260, 2)) * 1000.0
    res = solve(c, solver=solver, decoder=decoder, seed=2,
                solver_params={"subgraph_size": 40})
    assert res.tour.dtype == np.int32 and is_permutation(res.tour, 260)
    assert res.length == pytest.approx(tour_length(c, res.tour))
    assert res.stats.warmup == isinstance(dttgf_core.get_subsolver(solver), OneStageSolver)
    assert res.stats.subgraphs >= 260 * 5 // 40


@pytest.mark.parametrize("n", [1, 2, 3])
def test_trivial_instances(n):
    c = np.random.default_rng(n).random((n, 2))
    res = solve(c)
    assert sorted(res.tour.tolist()) == list(range(n))
    assert res.length == pytest.approx(tour_length(c, res.tour))


@settings(max_examples=25, deadline=None)
@given(pts=st.lists(st.tuples(st.integers(-3, 3), st.integers(-3, 3)), min_size=4, max_size=60),
       collinear=st.booleans(), seed=st.integers(0, 50))
def test_random_and_degenerate_inputs(pts, collinear, seed):
    c = np.array([(x, -x if collinear else y) for x, y in pts], float) * 123.4
    # At most three distinct points skip every stage (test_trivial_instances and
    # test_duplicates_of_at_most_three_points); here the pipeline must run.
    assume(make_instance(c).n_unique > 3)
    res = solve(c, seed=seed)
    assert is_permutation(res.tour, len(pts))
    assert res.length == pytest.approx(tour_length(c, res.tour), abs=1e-9)


@pytest.mark.parametrize("pts", [[[2.0, 2.0]] * 5,
                                 [[0.0, 0.0], [1.0, 3.0], [0.0, 0.0], [1.0, 3.0]],
                                 [[0.0, 0.0], [4.0, 0.0], [0.0, 1.0], [4.0, 0.0], [0.0, 0.0]]])
def test_duplicates_of_at_most_three_points(pts):
    c = np.array(pts)
    res = solve(c)
    assert is_permutation(res.tour, len(pts))
    assert res.length == pytest.approx(tour_length(c, res.tour))
    # Duplicates are visited next to each other, so the tour is the distinct points' tour.
    distinct = np.unique(c, axis=0)
    assert res.length == pytest.approx(tour_length(distinct, np.arange(len(distinct))))


@settings(max_examples=15, deadline=None)
@given(n=st.integers(4, 8), seed=st.integers(0, 1000))
def test_small_instances_are_solved_optimally(n, seed):
    c = np.random.default_rng(seed).random((n, 2))
    _, best = brute_force_tour(c)
    res = solve(c, solver="heuristic", seed=seed)
    # Warm-up + S+2-opt on n <= 8 over a heuristic heatmap should find the optimum;
    # allow a hair for ties in floating point.
    assert res.length <= best * (1 + 1e-9)


def test_same_seed_same_tour():
    c = np.random.default_rng(0).random((700, 2))
    a = solve(c, seed=5)
    b = solve(c, seed=5)
    assert np.array_equal(a.tour, b.tour)


def test_callbacks_report_stages_and_improvements():
    rec = Recorder()
    solve(np.random.default_rng(1).random((500, 2)), solver="insertion", callbacks=rec)
    starts = [e[1] for e in rec.events if e[0] == "start"]
    ends = [e[1] for e in rec.events if e[0] == "end"]
    assert starts == ends == ["delaunay", "sampling", "subsolve", "merge", "warmup", "decode",
                              "route"]
    improvements = [e[2] for e in rec.events if e[0] == "improve" and e[1] == "decode"]
    assert improvements and all(np.diff(improvements) < 0)


@pytest.mark.parametrize("decoder", DECODERS.names())
def test_time_limit_is_honoured(decoder: str) -> None:
    # Default params: under a deadline no decoder but greedy has a work bound of its own.
    c = np.random.default_rng(2).random((20_000, 2))
    t = time.monotonic()
    res = solve(c, decoder=decoder, time_limit=1.5)
    elapsed = time.monotonic() - t
    assert is_permutation(res.tour, 20_000)
    # Stated margin: one local-search chunk plus result assembly.
    assert elapsed < 1.5 + 1.0
    # greedy ends at its local optimum, which may come first; the others search on.
    assert res.stats.time_limit_hit or decoder == "greedy"


@pytest.mark.parametrize("n", [8, 300])
@pytest.mark.parametrize("decoder", DECODERS.names())
def test_a_time_limit_is_a_budget_to_use(decoder: str, n: int) -> None:
    # Small instances, where every decoder's own bound (kicks, samples, stale restarts,
    # mcts's T·n = 0.8 s at 8 sites) ends long before the limit: under a time limit only
    # the limit may end the search. greedy is the exception it documents: it stops at its
    # local optimum, by its own rule, so the clock does not change its tour.
    c = np.random.default_rng(n).random((n, 2))
    res = solve(c, decoder=decoder, time_limit=2.5, seed=3)
    if decoder == "greedy":
        assert "local optimum" in (DECODERS.stops(decoder) or "")
        assert np.array_equal(res.tour, solve(c, decoder=decoder, seed=3).tour)
        return
    assert res.stats.time_limit_hit
    before = sum(t for stage, t in res.timings.items() if stage != "decode")
    assert res.timings["decode"] >= 2.5 - before - 0.05


def test_cancel_returns_best_so_far():
    rec = Recorder(stop_after=0.3)
    c = np.random.default_rng(3).random((5000, 2))
    res = solve(c, decoder="sample2opt", callbacks=rec, decoder_params={"samples": 100_000})
    assert res.stats.cancelled
    assert is_permutation(res.tour, 5000)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [({"solver": "nope"}, "solver"), ({"decoder": "nope"}, "decoder"),
     ({"time_limit": -1}, "time_limit"), ({"solver_params": {"k": 0}}, "solver_params.k"),
     ({"warmup_params": {"beta2": 1}}, "warmup_params.beta2")],
)
def test_bad_arguments_name_the_field(kwargs, field):
    with pytest.raises(InvalidInputError) as err:
        solve(np.random.default_rng(0).random((10, 2)), **kwargs)
    assert err.value.field == field


def test_unknown_solver_lists_valid_names():
    with pytest.raises(UnknownNameError) as err:
        solve(np.zeros((5, 2)), solver="pomo2")
    assert all(name in str(err.value) for name in SUBSOLVERS.names())


# Params under which each decoder, given a deadline or no limit, would search for an hour.
LONG_SEARCH: dict[str, dict[str, object]] = {
    "ls": {"stall_kicks": 10**9, "time_budget": 3600.0},
    "mcts": {"T": 3600.0, "patience": None},
    "sample2opt": {"samples": 10**7},
}


@pytest.mark.parametrize("decoder", DECODERS.names())
def test_loading_kernels_is_bounded_whatever_the_params(decoder: str) -> None:
    # The CLI and the worker preload call this before any job; it must not search.
    assert load_kernels(decoder=decoder, decoder_params=LONG_SEARCH.get(decoder)) < 60.0


@pytest.mark.parametrize("partition", [False, True])
def test_loading_kernels_reaches_the_cell_search_only_when_asked(partition, monkeypatch):
    import dttgf_core.decoders.partition as part

    calls: list[int] = []
    real = part.improve_partitioned

    def counted(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(part, "improve_partitioned", counted)
    load_kernels(decoder="ls", decoder_params=LONG_SEARCH["ls"], partition=partition)
    assert len(calls) == int(partition)
