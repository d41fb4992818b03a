"""Partition crossover of two tours (docs/decisions.md §31) against the edge-set reference."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from dttgf_core._kernels.tour import path_coords, tour_length
from dttgf_core.decoders._kernels.crossover import partition_crossover
from dttgf_core.decoders.ls import crossover
from tests.naive import (
    is_permutation,
    partition_crossover_naive,
    reverse_naive,
    tour_edges,
)
from tests.naive import tour_length as naive_length


def _changed(rng, tour, moves, span):
    """``tour`` after ``moves`` random reversals of at most ``span`` positions: what a
    walk of local search makes of a common ancestor between two merges."""
    t = [int(v) for v in tour]
    n = len(t)
    for _ in range(moves):
        i = int(rng.integers(n))
        t = reverse_naive(t, i, (i + int(rng.integers(1, span + 1))) % n)
    return np.array(t, dtype=np.int32)


@given(n=st.integers(4, 80), seed=st.integers(0, 2**31), moves_a=st.integers(0, 6),
       moves_b=st.integers(0, 6), span=st.integers(1, 30), unrelated=st.booleans(),
       max_tests=st.sampled_from([0, 1, 64]))
@settings(max_examples=300, deadline=None)
def test_crossover_matches_the_edge_set_reference(n, seed, moves_a, moves_b, span, unrelated,
                                                  max_tests):
    rng = np.random.default_rng(seed)
    pts = rng.random((n, 2))
    root = rng.permutation(n).astype(np.int32)
    a = _changed(rng, root, moves_a, span)
    b = rng.permutation(n).astype(np.int32) if unrelated else _changed(rng, root, moves_b, span)
    out = np.empty(n, dtype=np.int32)
    gain, m, taken = partition_crossover(pts, a, b, out, max_tests)
    ref_gain, ref_m, ref_taken, ref_child = partition_crossover_naive(pts, a, b, max_tests)
    assert is_permutation(out, n)
    assert (m, taken) == (ref_m, ref_taken)
    assert tour_edges(out) == ref_child
    assert gain == pytest.approx(ref_gain, abs=1e-9)
    assert naive_length(pts, out) == pytest.approx(naive_length(pts, a) - gain, abs=1e-9)
    assert gain >= 0.0
    assert tour_edges(out) <= tour_edges(a) | tour_edges(b)


@given(n=st.integers(40, 200), seed=st.integers(0, 2**31))
@settings(max_examples=100, deadline=None)
def test_improvements_in_separate_places_both_reach_the_child(n, seed):
    # Two 2-opt moves on far-apart stretches of a common tour, one in each parent: the
    # child keeps whichever side of each is shorter, so it gains both improvements.
    rng = np.random.default_rng(seed)
    pts = rng.random((n, 2))
    root = rng.permutation(n).astype(np.int32)
    i = int(rng.integers(n))
    a = np.array(reverse_naive(root, i, (i + 5) % n), dtype=np.int32)
    b = np.array(reverse_naive(root, (i + n // 2) % n, (i + n // 2 + 5) % n), dtype=np.int32)
    la, lb, l0 = (naive_length(pts, t) for t in (a, b, root))
    assume(min(abs(la - l0), abs(lb - l0)) > 1e-9)
    child, gain = crossover(pts, a, b)
    assert gain == pytest.approx(la - naive_length(pts, child), abs=1e-9)
    expected = l0 + min(0.0, la - l0) + min(0.0, lb - l0)
    assert naive_length(pts, child) == pytest.approx(expected, abs=1e-9)
    assert naive_length(pts, child) <= min(la, lb) + 1e-9


@given(n=st.integers(40, 200), seed=st.integers(0, 2**31), max_tests=st.sampled_from([0, 64]))
@settings(max_examples=100, deadline=None)
def test_a_long_reversal_around_the_other_parents_changes_is_tried_on_the_child(n, seed,
                                                                               max_tests):
    # b reverses half the tour (a 2-opt move); a changes a few nodes in each half, so b's
    # move is no run of consecutive nodes on either side and GPX alone cannot swap it in.
    # The child with it is still one cycle: with tries it gains all three changes.
    rng = np.random.default_rng(seed)
    pts = rng.random((n, 2))
    root = rng.permutation(n).astype(np.int32)
    i = int(rng.integers(n))
    h = n // 2
    b = np.array(reverse_naive(root, (i + 1) % n, (i + h) % n), dtype=np.int32)
    a1 = reverse_naive(root, (i + 5) % n, (i + 10) % n)
    a = np.array(reverse_naive(a1, (i + h + 5) % n, (i + h + 10) % n), dtype=np.int32)
    l0 = naive_length(pts, root)
    d_b = naive_length(pts, b) - l0
    d_a1 = naive_length(pts, a1) - l0
    d_a2 = naive_length(pts, reverse_naive(root, (i + h + 5) % n, (i + h + 10) % n)) - l0
    assume(d_b < -1e-9)
    child, _ = crossover(pts, a, b, max_tests=max_tests)
    # The three changes touch disjoint edges, so the child's length is the sum of the
    # changes it keeps; each of a's is kept only where it is shorter than root's.
    from_a = l0 + min(0.0, d_a1) + min(0.0, d_a2)
    expected = from_a + d_b if max_tests else from_a
    assert naive_length(pts, child) == pytest.approx(expected, abs=1e-9)


def test_identical_and_reversed_tours_give_the_base_back():
    rng = np.random.default_rng(3)
    pts = rng.random((30, 2))
    a = rng.permutation(30).astype(np.int32)
    for b in (a.copy(), a[::-1].copy(), np.roll(a, 7)):
        child, gain = crossover(pts, a, b)
        assert gain == 0.0 and (child == a).all()


@given(n=st.integers(6, 60), seed=st.integers(0, 2**31), moves=st.integers(1, 5))
@settings(max_examples=100, deadline=None)
def test_crossover_of_path_problems_keeps_the_fixed_edges(n, seed, moves):
    # The path problem's lengths (a fixed edge 0 - (n-1), measured minus FIXED_BONUS):
    # a child never loses a fixed edge that both parents hold.
    rng = np.random.default_rng(seed)
    xy = rng.random((n, 2))
    mark = np.full(n, -1, dtype=np.int64)
    mark[0], mark[n - 1] = n - 1, 0
    coords = path_coords(xy, mark)
    inner = rng.permutation(np.arange(1, n - 1))
    root = np.concatenate([[0], inner, [n - 1]]).astype(np.int32)
    a = _changed(rng, root, moves, 4)
    b = _changed(rng, root, moves, 4)
    fixed = frozenset((0, n - 1))
    assume(fixed in tour_edges(a) and fixed in tour_edges(b))
    child, gain = crossover(coords, a, b)
    assert fixed in tour_edges(child)
    assert tour_length(coords, child) == pytest.approx(tour_length(coords, a) - gain, abs=1e-9)


@pytest.mark.parametrize("bad", ["short", "repeat", "range"])
def test_crossover_refuses_tours_that_are_not_permutations(bad):
    pts = np.random.default_rng(0).random((10, 2))
    a = np.arange(10, dtype=np.int32)
    b = {"short": np.arange(9), "repeat": np.array([0] * 10),
         "range": np.arange(1, 11)}[bad].astype(np.int32)
    with pytest.raises(ValueError):
        crossover(pts, a, b)
