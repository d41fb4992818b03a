import time

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from dttgf_core.callbacks import SearchContext
from dttgf_core.decoders import DECODERS, get_decoder
from dttgf_core.decoders.tours import tour_length, two_opt
from dttgf_core.delaunay import delaunay_graph
from dttgf_core.errors import UnknownNameError
from dttgf_core.graph import Heatmap, knn_lists
from dttgf_core.instance import make_instance
from tests.naive import is_permutation, two_opt_naive
from tests.naive import tour_length as naive_length


def distance_heatmap(unit):
    g = delaunay_graph(unit)
    return Heatmap(g, np.exp(-g.length / max(g.length.mean(), 1e-12)))


@pytest.mark.parametrize("name", DECODERS.names())
@pytest.mark.parametrize("n", [4, 5, 17, 300])
def test_every_decoder_returns_a_permutation(name, n):
    unit = make_instance(np.random.default_rng(n).random((n, 2))).unit
    tour = get_decoder(name).decode(distance_heatmap(unit), unit, SearchContext(seed=1))
    assert tour.dtype == np.int32
    assert is_permutation(tour, n)


@pytest.mark.parametrize("name", DECODERS.names())
@settings(max_examples=25, deadline=None)
@given(pts=st.lists(st.tuples(st.integers(0, 6), st.integers(0, 6)), min_size=4, max_size=40),
       collinear=st.booleans(), seed=st.integers(0, 100))
def test_every_decoder_on_degenerate_inputs(name, pts, collinear, seed):
    raw = np.array([(x, 2 * x + 1 if collinear else y) for x, y in pts], float)
    unit = make_instance(raw).unit
    assume(unit.shape[0] >= 4)
    tour = get_decoder(name).decode(distance_heatmap(unit), unit, SearchContext(seed=seed))
    assert is_permutation(tour, unit.shape[0])
    assert tour_length(unit, tour) == pytest.approx(naive_length(unit, tour))


@pytest.mark.parametrize("name", DECODERS.names())
def test_same_seed_same_tour(name):
    unit = make_instance(np.random.default_rng(5).random((400, 2))).unit
    hm = distance_heatmap(unit)
    a = get_decoder(name).decode(hm, unit, SearchContext(seed=11))
    b = get_decoder(name).decode(hm, unit, SearchContext(seed=11))
    assert np.array_equal(a, b)


@pytest.mark.parametrize("name", DECODERS.names())
def test_expired_deadline_still_returns_a_tour(name):
    unit = make_instance(np.random.default_rng(6).random((2000, 2))).unit
    ctx = SearchContext(seed=0, deadline=time.monotonic() - 1.0)
    tour = get_decoder(name).decode(distance_heatmap(unit), unit, ctx)
    assert is_permutation(tour, 2000)


@pytest.mark.parametrize("name", [d for d in DECODERS.names() if d != "greedy"])
def test_a_deadline_is_a_budget_to_use(name: str) -> None:
    # 200 points: without a deadline each of these ends on its own work bound (kicks,
    # samples, stale restarts) well within the second; with one, the search goes on.
    unit = make_instance(np.random.default_rng(4).random((200, 2))).unit
    t = time.monotonic()
    tour = get_decoder(name).decode(distance_heatmap(unit), unit,
                                    SearchContext(seed=1, deadline=t + 1.0))
    assert time.monotonic() - t >= 0.95
    assert is_permutation(tour, 200)


@pytest.mark.parametrize("name", DECODERS.names())
def test_every_decoder_says_what_stops_it(name: str) -> None:
    stops = DECODERS.stops(name)
    assert stops is not None and "time limit" in stops


def test_unknown_decoder_lists_valid_names():
    with pytest.raises(UnknownNameError) as err:
        get_decoder("nope")
    for name in DECODERS.names():
        assert name in str(err.value)


def test_bad_decoder_param_names_the_field():
    with pytest.raises(ValueError, match=r"decoder_params\.bogus"):
        get_decoder("sample2opt", bogus=1)


@settings(max_examples=40, deadline=None)
@given(n=st.integers(4, 40), seed=st.integers(0, 10_000))
def test_two_opt_with_full_lists_reaches_a_naive_2opt_optimum(n, seed):
    rng = np.random.default_rng(seed)
    c = rng.random((n, 2))
    start = rng.permutation(n).astype(np.int32)
    ours = two_opt(c, start, knn_lists(c, n - 1))
    assert is_permutation(ours, n)
    # The O(n^2) reference finds no improving 2-opt move left.
    again = two_opt_naive(c, ours)
    assert naive_length(c, again) == pytest.approx(naive_length(c, ours), rel=1e-9)
    assert naive_length(c, ours) <= naive_length(c, start) + 1e-9
