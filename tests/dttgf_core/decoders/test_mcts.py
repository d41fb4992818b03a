import time
from typing import Any

import numpy as np
import pytest

from dttgf_core.callbacks import NullCallbacks, SearchContext
from dttgf_core.decoders import get_decoder
from dttgf_core.decoders.mcts import (
    _DONE,
    _NEW,
    _TWO_OPT,
    MCTSParams,
    Search,
    build_candidates,
    search_seed,
)
from dttgf_core.decoders.tours import tour_length
from dttgf_core.delaunay import delaunay_graph
from dttgf_core.errors import InvalidInputError
from dttgf_core.graph import Heatmap
from dttgf_core.instance import make_instance
from tests.naive import brute_force_tour, is_permutation
from tests.naive import tour_length as naive_length

# Small budgets: every test here stops by restart counts, never by the clock.
FAST: dict[str, Any] = {"patience": 3, "T": None}


def distance_heatmap(unit):
    g = delaunay_graph(unit)
    return Heatmap(g, np.exp(-g.length / max(g.length.mean(), 1e-12)))


def random_unit(n, seed):
    return make_instance(np.random.default_rng(seed).random((n, 2))).unit


def near_collinear_unit(n, seed):
    # Distinct points within 1e-6 of a line: thin slivers for Delaunay.
    x = np.linspace(0.0, 1.0, n)
    jitter = np.random.default_rng(seed).random(n) * 1e-6
    return make_instance(np.stack([x, 0.5 * x + jitter], axis=1)).unit


def collinear_unit(n):
    x = np.arange(n, dtype=float)
    return make_instance(np.stack([x, 2 * x + 1], axis=1)).unit


class Recorder(NullCallbacks):
    def __init__(self, stop_after=None):
        self.lengths = []
        self.stop_after = stop_after

    def on_improvement(self, stage, length, elapsed):
        self.lengths.append(length)

    def should_stop(self):
        return self.stop_after is not None and len(self.lengths) >= self.stop_after


@pytest.mark.parametrize("threads", [1, 2])
@pytest.mark.parametrize("n", [4, 5, 8, 50, 300])
def test_valid_permutation_on_random_points(n, threads):
    unit = random_unit(n, n)
    tour = get_decoder("mcts", threads=threads, **FAST).decode(
        distance_heatmap(unit), unit, SearchContext(seed=3))
    assert tour.dtype == np.int32
    assert is_permutation(tour, n)


@pytest.mark.parametrize("n", [4, 5, 8, 50, 300])
def test_valid_permutation_on_degenerate_points(n):
    for unit in (near_collinear_unit(n, n), collinear_unit(n)):
        tour = get_decoder("mcts", **FAST).decode(distance_heatmap(unit), unit,
                                                  SearchContext(seed=n))
        assert is_permutation(tour, n)
        assert tour_length(unit, tour) == pytest.approx(naive_length(unit, tour))


def test_sparse_heatmap_is_padded_with_neighbours():
    # P only on a few edges: most rows get their candidates from k-NN padding.
    unit = random_unit(200, 1)
    g = delaunay_graph(unit)
    p = np.where(np.arange(g.m) % 7 == 0, 0.5, 0.0)
    hm = Heatmap(g, p)
    params = MCTSParams(**FAST)
    c = build_candidates(hm, unit, params)
    assert c.cand.shape == (200, params.candidates) and c.cand.dtype == np.int32
    assert (c.ncand >= params.min_candidates).all()
    for i in range(200):
        row = c.cand[i, : c.ncand[i]]
        assert len(set(row.tolist())) == row.size and i not in row
        assert (c.cand[i, c.ncand[i]:] == -1).all()
        # Heatmap candidates first, best first.
        assert (np.diff(c.w0[i, : c.ncand[i]]) <= 0).all()
        for s, j in enumerate(row):
            t = c.twin[i, s]
            assert (t == -1 and i not in c.cand[j, : c.ncand[j]]) or c.cand[j, t] == i
    tour = get_decoder("mcts", **FAST).decode(hm, unit, SearchContext(seed=0))
    assert is_permutation(tour, 200)


@pytest.mark.parametrize("gain_prune", [False, True])
def test_search_keeps_a_permutation_and_its_length_in_small_chunks(gain_prune):
    unit = random_unit(300, 9)
    params = MCTSParams(gain_prune=gain_prune, **FAST)
    s = Search(unit, build_candidates(distance_heatmap(unit), unit, params), params,
               search_seed(0, 0))
    for _ in range(3):  # a restart, a re-search of its tour, a fresh restart
        s.phase = _NEW
        s.advance(work=1)
        chunks = 0
        while s.phase != _DONE:
            s.advance(work=20_000)
            chunks += 1
            assert is_permutation(s.tour, 300)
            assert np.array_equal(s.pos[s.tour], np.arange(300))
            assert s.length == pytest.approx(tour_length(unit, s.tour), abs=1e-9)
        assert chunks > 3


def test_same_seed_same_tour_on_one_thread():
    unit = random_unit(200, 5)
    hm = distance_heatmap(unit)
    dec = get_decoder("mcts", threads=1, **FAST)
    a = dec.decode(hm, unit, SearchContext(seed=11))
    b = dec.decode(hm, unit, SearchContext(seed=11))
    assert np.array_equal(a, b)


def test_two_threads_are_deterministic_without_a_deadline():
    unit = random_unit(200, 5)
    hm = distance_heatmap(unit)
    dec = get_decoder("mcts", threads=2, **FAST)
    a = dec.decode(hm, unit, SearchContext(seed=4))
    b = dec.decode(hm, unit, SearchContext(seed=4))
    assert np.array_equal(a, b)


def test_expired_deadline_returns_the_first_tour():
    unit = random_unit(500, 6)
    rec = Recorder()
    t = time.monotonic()
    ctx = SearchContext(seed=0, deadline=t - 1.0, callbacks=rec)
    tour = get_decoder("mcts").decode(distance_heatmap(unit), unit, ctx)
    assert is_permutation(tour, 500)
    assert rec.lengths == [pytest.approx(tour_length(unit, tour))]


def test_cancel_returns_the_best_so_far():
    unit = random_unit(300, 7)
    rec = Recorder(stop_after=3)
    ctx = SearchContext(seed=0, callbacks=rec)
    tour = get_decoder("mcts", patience=None, T=None).decode(distance_heatmap(unit), unit,
                                                             ctx)
    assert is_permutation(tour, 300)
    assert ctx.cancelled
    assert tour_length(unit, tour) == pytest.approx(rec.lengths[-1])


def test_improvements_decrease_and_end_at_the_result():
    unit = random_unit(300, 8)
    rec = Recorder()
    tour = get_decoder("mcts", **FAST).decode(distance_heatmap(unit), unit,
                                              SearchContext(seed=2, callbacks=rec))
    assert len(rec.lengths) >= 2
    assert all(b < a for a, b in zip(rec.lengths, rec.lengths[1:], strict=False))
    assert rec.lengths[-1] == pytest.approx(tour_length(unit, tour))


@pytest.mark.parametrize("threads", [1, 2])
def test_not_worse_than_the_first_sampled_and_2opted_tour(threads):
    unit = random_unit(300, 10)
    hm = distance_heatmap(unit)
    params = MCTSParams(**FAST)
    # The decoder's first search runs exactly this before its first MCTS step.
    s = Search(unit, build_candidates(hm, unit, params), params, search_seed(21, 0))
    s.new_tour()
    while s.phase == _TWO_OPT:
        s.advance(work=1)
    two_opted = tour_length(unit, s.tour)
    tour = get_decoder("mcts", threads=threads, max_restarts=1, T=None).decode(
        hm, unit, SearchContext(seed=21))
    assert tour_length(unit, tour) <= two_opted + 1e-9
    # With a few restarts it should beat it outright.
    more = get_decoder("mcts", threads=threads, **FAST).decode(hm, unit,
                                                              SearchContext(seed=21))
    assert tour_length(unit, more) < two_opted - 1e-9


@pytest.mark.parametrize("gain_prune", [False, True])
@pytest.mark.parametrize("n", [4, 5, 6, 7, 8])
def test_small_instances_reach_the_optimum(n, gain_prune):
    for seed in range(4):
        unit = random_unit(n, 100 * n + seed)
        _, opt = brute_force_tour(unit)
        tour = get_decoder("mcts", threads=1, T=None, gain_prune=gain_prune).decode(
            distance_heatmap(unit), unit, SearchContext(seed=seed))
        assert naive_length(unit, tour) == pytest.approx(opt, abs=1e-9)


@pytest.mark.parametrize("field,value", [("T", 0.0), ("alpha", -1.0), ("beta", -0.5),
                                         ("H", 0), ("max_depth", 0), ("candidates", 0),
                                         ("min_candidates", 0), ("p_min", -1.0),
                                         ("patience", 0), ("max_restarts", 0),
                                         ("threads", 0)])
def test_bad_params_name_the_field(field, value):
    with pytest.raises(InvalidInputError, match=rf"decoder_params\.{field}: {field} must"):
        get_decoder("mcts", **{field: value})


def test_min_candidates_above_candidates_is_rejected():
    with pytest.raises(InvalidInputError, match="min_candidates"):
        get_decoder("mcts", candidates=4, min_candidates=5)


def test_unknown_param_names_the_field():
    with pytest.raises(InvalidInputError, match=r"decoder_params\.bogus"):
        get_decoder("mcts", bogus=1)
