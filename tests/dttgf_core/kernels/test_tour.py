"""The shared tour kernels: length, neighbours, the cyclic reversal and its undo journal."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dttgf_core._kernels.tour import (
    no_journal,
    pred,
    reverse,
    reverse_exact,
    succ,
    tour_length,
    undo,
)
from tests.naive import reverse_naive, same_cycle
from tests.naive import tour_length as naive_length


def _tour(n, seed, pos_dtype):
    rng = np.random.default_rng(seed)
    tour = rng.permutation(n).astype(np.int32)
    pos = np.empty(n, dtype=pos_dtype)
    pos[tour] = np.arange(n)
    return rng, tour, pos


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 40), seed=st.integers(0, 10**6))
def test_length_and_neighbours_match_the_list(n, seed):
    rng, tour, pos = _tour(n, seed, np.int64)
    c = rng.random((n, 2))
    assert tour_length(c, tour) == pytest.approx(naive_length(c, tour), abs=1e-12)
    for q in range(n):
        x = int(tour[q])
        assert succ(tour, pos, n, x) == tour[(q + 1) % n]
        assert pred(tour, pos, n, x) == tour[(q - 1) % n]


@pytest.mark.parametrize("pos_dtype", [np.int32, np.int64])
@settings(max_examples=80, deadline=None)
@given(n=st.integers(2, 40), seed=st.integers(0, 10**6), data=st.data())
def test_reversals_match_the_list_reference(pos_dtype, n, seed, data):
    # int32 positions are the sub-solvers', int64 the decoders'.
    _, tour, pos = _tour(n, seed, pos_dtype)
    i = data.draw(st.integers(0, n - 1))
    j = data.draw(st.integers(0, n - 1))
    want = reverse_naive(tour, i, j)
    exact = tour.copy()
    pe = pos.copy()
    jour = np.zeros((1, 2), dtype=np.int64)
    assert reverse_exact(exact, pe, n, i, j, jour, 0) == 1
    assert exact.tolist() == want and jour[0].tolist() == [i, j]
    assert np.array_equal(pe[exact], np.arange(n))
    short = tour.copy()
    ps = pos.copy()
    assert reverse(short, ps, n, i, j, no_journal(), 0) == 0
    # Either side gives the same cycle; the shorter one leaves more positions alone.
    assert same_cycle(short, want)
    assert np.array_equal(ps[short], np.arange(n))
    inner = (j - i) % n + 1
    side = inner if 2 * inner <= n or inner == n else n - inner
    assert int((short != tour).sum()) <= side


@settings(max_examples=60, deadline=None)
@given(n=st.integers(3, 40), seed=st.integers(0, 10**6), steps=st.integers(1, 12))
def test_undo_replays_the_journal_back_to_any_row(n, seed, steps):
    rng, tour, pos = _tour(n, seed, np.int64)
    jour = np.zeros((steps, 2), dtype=np.int64)
    ubuf = np.zeros(1, dtype=np.int32)
    snapshots = [tour.copy()]
    jl = 0
    for _ in range(steps):
        jl = reverse(tour, pos, n, int(rng.integers(n)), int(rng.integers(n)), jour, jl)
        snapshots.append(tour.copy())
    back_to = int(rng.integers(steps + 1))
    undo(tour, pos, n, jour, jl, ubuf, back_to)
    assert np.array_equal(tour, snapshots[back_to])
    assert np.array_equal(pos[tour], np.arange(n))
