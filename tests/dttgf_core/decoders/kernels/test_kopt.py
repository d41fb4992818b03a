"""The sequential k-opt kernels of `ls` against edge-set references."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from dttgf_core._kernels.tour import undo
from dttgf_core.decoders._kernels.kopt import kopt_apply, kopt_walk, try_kopt
from dttgf_core.graph import knn_lists
from tests.naive import edge_set_is_one_tour, is_permutation, tour_edges
from tests.naive import tour_length as naive_length


def _random_chain(rng, tour, k):
    """t (2k,) of distinct nodes with each (t[2i], t[2i+1]) a tour edge, or None."""
    n = tour.shape[0]
    pos = np.empty(n, dtype=np.int64)
    pos[tour] = np.arange(n)
    for _ in range(100):
        t = []
        for _ in range(k):
            a = int(rng.integers(n))
            b = int(tour[(pos[a] + (1 if rng.random() < 0.5 else -1)) % n])
            t += [a, b]
        if len(set(t)) == 2 * k:
            return np.array(t, dtype=np.int64), pos
    return None, pos


@settings(max_examples=200, deadline=None)
@given(n=st.integers(8, 40), k=st.integers(2, 6), seed=st.integers(0, 10**6))
def test_kopt_walk_apply_and_undo_match_the_edge_sets(n, k, seed):
    rng = np.random.default_rng(seed)
    tour = rng.permutation(n).astype(np.int32)
    assume(2 * k <= n)
    t, pos = _random_chain(rng, tour, k)
    assume(t is not None)
    removed = {frozenset((int(t[2 * i]), int(t[2 * i + 1]))) for i in range(k)}
    added = {frozenset((int(t[2 * i + 1]), int(t[(2 * i + 2) % (2 * k)]))) for i in range(k)}
    new_edges = (tour_edges(tour) - removed) | added
    assume(len(added) == k and not added & tour_edges(tour))
    scratch = np.zeros((9, 2 * k + 2), dtype=np.int64)
    slot, at_slot, key, seg_r, seg_fwd, ps, pe = scratch[2:9]
    segs = kopt_walk(tour, pos, n, t, k, slot, at_slot, key, seg_r, seg_fwd)
    feasible = edge_set_is_one_tour(n, [tuple(e) for e in new_edges])
    assert (segs == k) == feasible
    assume(feasible)
    before = tour.copy()
    jour = np.empty((8, 2), dtype=np.int64)
    ubuf = np.zeros(n + 1, dtype=np.int32)
    jl = kopt_apply(tour, pos, n, t, k, at_slot, seg_r, seg_fwd, ps, pe, jour, 0,
                              ubuf)
    assert jl == 1
    assert is_permutation(tour, n)
    assert np.array_equal(pos[tour], np.arange(n))
    assert tour_edges(tour) == new_edges
    undo(tour, pos, n, jour, jl, ubuf)
    assert np.array_equal(tour, before)
    assert np.array_equal(pos[tour], np.arange(n))


@pytest.mark.parametrize("chain", [0, 3])
@settings(max_examples=60, deadline=None)
@given(n=st.integers(8, 60), seed=st.integers(0, 10**6), depth=st.integers(3, 6))
def test_try_kopt_gain_is_the_length_drop_and_a_miss_leaves_the_tour(chain, n, seed, depth):
    rng = np.random.default_rng(seed)
    c = rng.random((n, 2))
    tour = rng.permutation(n).astype(np.int32)
    pos = np.empty(n, dtype=np.int64)
    pos[tour] = np.arange(n)
    neigh = knn_lists(c, 5)
    queue = np.zeros(n, dtype=np.int64)
    inq = np.zeros(n, dtype=bool)
    jour = np.empty((64, 2), dtype=np.int64)
    ubuf = np.zeros(8 * n + 1, dtype=np.int32)
    scratch = np.zeros((10, 2 * depth + 2), dtype=np.int64)
    gbuf = np.zeros((2, depth + 1))
    tabu = np.zeros((chain * depth + 1, 2), dtype=np.int64)
    touch = np.zeros((chain + 1) * 2 * depth, dtype=np.int64)
    for t1 in rng.permutation(n)[:10]:
        before = tour.copy()
        length = naive_length(c, tour)
        gain, _, jl = try_kopt(c, tour, pos, neigh, n, int(t1), depth, queue, inq, 0, 0,
                               jour, 0, ubuf, scratch, gbuf, tabu, touch, chain)
        inq[:] = False
        assert is_permutation(tour, n)
        assert np.array_equal(pos[tour], np.arange(n))
        if gain > 0:
            assert naive_length(c, tour) == pytest.approx(length - gain, abs=1e-9)
        else:
            assert np.array_equal(tour, before) and jl == 0
        ubuf[0] = 0
