import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dttgf_core.subsolvers import _kernels
from dttgf_core.subsolvers.heuristic import DEFAULT_ITERATIONS
from tests.naive import brute_force_tour, is_permutation, tour_length, two_opt_naive

# Few kicks keep the tests fast; small instances need far fewer than the default.
ITERS = 50


def batch(*instances):
    return np.ascontiguousarray(np.stack(instances), dtype=np.float64)


def uniform(m, s, seed):
    return np.random.default_rng(seed).random((m, s, 2))


def degenerate_instances(s):
    """Inputs with zero-length edges and zero-area geometry, all of size s."""
    rng = np.random.default_rng(s)
    same = np.full((s, 2), 0.25)
    pairs = np.repeat(rng.random((s // 2 + 1, 2)), 2, axis=0)[:s]  # every point twice
    snapped = np.round(rng.random((s, 2)) * 2) / 2  # at most 9 distinct points
    t = rng.permutation(s) / max(s - 1, 1)
    line = np.stack([t, 0.5 * t + 0.1], axis=1)  # collinear, shuffled
    axis = np.stack([np.zeros(s), np.arange(s, dtype=np.float64)], axis=1)
    return batch(same, pairs, snapped, line, axis)


SIZES = [1, 2, 3, 4, 5, 6, 8, 13, 50, 100]


@settings(max_examples=30, deadline=None)
@given(n=st.integers(4, 9), seed=st.integers(0, 2**31 - 1))
def test_heuristic_finds_the_brute_force_optimum(n, seed):
    coords = uniform(1, n, seed)
    _, best = brute_force_tour(coords[0])
    tours = _kernels.heuristic_batch(coords, ITERS, seed)
    assert is_permutation(tours[0], n)
    assert tour_length(coords[0], tours[0]) <= best * (1 + 1e-9)
    ins = _kernels.insertion_batch(coords)
    assert is_permutation(ins[0], n)
    assert tour_length(coords[0], ins[0]) >= best * (1 - 1e-9)


@pytest.mark.parametrize("s", SIZES)
def test_kernels_return_permutations_on_random_input(s):
    coords = uniform(7, s, s)
    for tours in (_kernels.heuristic_batch(coords, ITERS, 0), _kernels.insertion_batch(coords)):
        assert tours.dtype == np.int32
        assert tours.shape == (7, s)
        for row in tours:
            assert is_permutation(row, s)


@pytest.mark.parametrize("s", SIZES)
def test_kernels_terminate_on_duplicate_and_collinear_points(s):
    coords = degenerate_instances(s)
    heur = _kernels.heuristic_batch(coords, ITERS, 1)
    ins = _kernels.insertion_batch(coords)
    for g in range(coords.shape[0]):
        assert is_permutation(heur[g], s)
        assert is_permutation(ins[g], s)
    # all points equal: every tour has length 0
    assert _kernels.tour_length_batch(coords[:1], heur[:1])[0] == 0.0
    if s >= 2:
        # points on a line: the optimum walks out and back, twice the span
        for g in (3, 4):
            span = np.ptp(coords[g], axis=0)
            assert tour_length(coords[g], heur[g]) == pytest.approx(2 * np.hypot(*span), rel=1e-9)


@pytest.mark.parametrize("s", [1, 2, 3])
def test_tiny_instances_get_the_identity_tour(s):
    coords = uniform(3, s, 5)
    expected = np.tile(np.arange(s, dtype=np.int32), (3, 1))
    np.testing.assert_array_equal(_kernels.heuristic_batch(coords, ITERS, 0), expected)
    np.testing.assert_array_equal(_kernels.insertion_batch(coords), expected)


def test_empty_batch():
    coords = np.zeros((0, 10, 2))
    assert _kernels.heuristic_batch(coords, ITERS, 0).shape == (0, 10)
    assert _kernels.insertion_batch(coords).shape == (0, 10)
    assert _kernels.tour_length_batch(coords, np.zeros((0, 10), np.int32)).shape == (0,)


@pytest.mark.parametrize("dtype", [np.int32, np.int64])
def test_tour_length_batch_matches_naive(dtype):
    rng = np.random.default_rng(3)
    coords = rng.random((9, 23, 2)) * 100
    tours = np.stack([rng.permutation(23) for _ in range(9)]).astype(dtype)
    got = _kernels.tour_length_batch(coords, tours)
    assert got.dtype == np.float64
    assert got.shape == (9,)
    for g in range(9):
        assert got[g] == pytest.approx(tour_length(coords[g], tours[g]), rel=1e-12)


def test_wrong_shapes_are_rejected():
    with pytest.raises(ValueError):
        _kernels.heuristic_batch(np.zeros((2, 5, 3)), ITERS, 0)
    with pytest.raises(ValueError):
        _kernels.insertion_batch(np.zeros((2, 5, 3)))
    with pytest.raises(ValueError):
        _kernels.tour_length_batch(np.zeros((2, 5, 2)), np.zeros((2, 4), np.int32))


def test_quality_ordering_on_50_nodes():
    coords = uniform(12, 50, 2024)
    ins = _kernels.tour_length_batch(coords, _kernels.insertion_batch(coords))
    ls_only = _kernels.tour_length_batch(coords, _kernels.heuristic_batch(coords, 0, 0))
    ils = _kernels.tour_length_batch(
        coords, _kernels.heuristic_batch(coords, DEFAULT_ITERATIONS, 0)
    )
    # accepted kicks never lengthen the tour, and ILS beats plain insertion everywhere
    assert np.all(ils <= ls_only + 1e-9)
    assert np.all(ils <= ins + 1e-9)
    assert ils.mean() < ins.mean()


def test_heuristic_tours_are_2opt_optimal():
    coords = uniform(6, 40, 11)
    for iterations in (0, ITERS):
        tours = _kernels.heuristic_batch(coords, iterations, 4)
        for g in range(coords.shape[0]):
            again = two_opt_naive(coords[g], tours[g])
            assert tour_length(coords[g], again) == pytest.approx(
                tour_length(coords[g], tours[g]), rel=1e-12
            )


def test_same_seed_same_tours_regardless_of_thread_count():
    coords = uniform(9, 60, 8)
    a = _kernels.heuristic_batch(coords, ITERS, 123)
    b = _kernels.heuristic_batch(coords, ITERS, 123)
    np.testing.assert_array_equal(a, b)
    before = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        c = _kernels.heuristic_batch(coords, ITERS, 123)
    finally:
        numba.set_num_threads(before)
    np.testing.assert_array_equal(a, c)
    # a sub-graph's tour depends on its position in the batch, not on the other rows
    d = _kernels.heuristic_batch(np.ascontiguousarray(coords[:4]), ITERS, 123)
    np.testing.assert_array_equal(a[:4], d)
    np.testing.assert_array_equal(
        _kernels.insertion_batch(coords), _kernels.insertion_batch(coords)
    )


def test_seed_changes_the_search():
    coords = uniform(8, 100, 9)
    a = _kernels.heuristic_batch(coords, ITERS, 1)
    b = _kernels.heuristic_batch(coords, ITERS, 2)
    assert not np.array_equal(a, b)
