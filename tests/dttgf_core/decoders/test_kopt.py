"""The k-opt move kernels and alpha-nearness candidates of `ls`, against naive references."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dttgf_core.decoders import _kernels
from dttgf_core.decoders.ls import LSParams, alpha_candidates
from dttgf_core.delaunay import delaunay_graph
from dttgf_core.graph import EdgeSet, knn_lists
from dttgf_core.instance import make_instance
from tests.naive import (
    alpha_naive,
    brute_force_tour,
    edge_set_is_one_tour,
    is_permutation,
    tour_edges,
)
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
    t, pos = _random_chain(rng, tour, k)
    if t is None or 2 * k > n:
        return
    removed = {frozenset((int(t[2 * i]), int(t[2 * i + 1]))) for i in range(k)}
    added = {frozenset((int(t[2 * i + 1]), int(t[(2 * i + 2) % (2 * k)]))) for i in range(k)}
    new_edges = (tour_edges(tour) - removed) | added
    if len(added) < k or added & tour_edges(tour):
        return
    scratch = np.zeros((9, 2 * k + 2), dtype=np.int64)
    slot, at_slot, key, seg_r, seg_fwd, ps, pe = scratch[2:9]
    segs = _kernels._kopt_walk(tour, pos, n, t, k, slot, at_slot, key, seg_r, seg_fwd)
    feasible = edge_set_is_one_tour(n, [tuple(e) for e in new_edges])
    assert (segs == k) == feasible
    if not feasible:
        return
    before = tour.copy()
    jour = np.empty((8, 2), dtype=np.int64)
    ubuf = np.zeros(n + 1, dtype=np.int32)
    jl = _kernels._kopt_apply(tour, pos, n, t, k, at_slot, seg_r, seg_fwd, ps, pe, jour, 0,
                              ubuf)
    assert jl == 1
    assert is_permutation(tour, n)
    assert np.array_equal(pos[tour], np.arange(n))
    assert tour_edges(tour) == new_edges
    _kernels._undo(tour, pos, n, jour, jl, ubuf)
    assert np.array_equal(tour, before)
    assert np.array_equal(pos[tour], np.arange(n))


def _pool(c):
    n = c.shape[0]
    knn = knn_lists(c, 10)
    g = delaunay_graph(c)
    pairs = np.concatenate([np.stack([g.u, g.v], 1),
                            np.stack([np.repeat(np.arange(n), knn.shape[1]), knn.ravel()], 1)])
    return EdgeSet.from_pairs(n, pairs, c)


@settings(max_examples=30, deadline=None)
@given(n=st.integers(5, 60), seed=st.integers(0, 10**6))
def test_alpha_values_match_a_prim_tree_reference(n, seed):
    c = np.random.default_rng(seed).random((n, 2))
    pool = _pool(c)
    pi = np.random.default_rng(seed + 1).normal(0, 0.02, n)
    got = _kernels.alpha_values(n, pool.u, pool.v, pool.length, pi)
    w = pool.length + pi[pool.u] + pi[pool.v]
    assert got == pytest.approx(alpha_naive(n, pool.u, pool.v, w), abs=1e-9)
    assert (got >= -1e-12).all()


@settings(max_examples=30, deadline=None)
@given(n=st.integers(5, 9), seed=st.integers(0, 10**6))
def test_held_karp_bound_is_below_the_optimum(n, seed):
    c = np.random.default_rng(seed).random((n, 2))
    pool = _pool(c)  # all pairs: 10 nearest of n <= 9 points
    assert pool.m == n * (n - 1) // 2
    _, bound = _kernels.held_karp_pi(n, pool.u, pool.v, pool.length, 100,
                                     0.2 * pool.length.mean())
    _, opt = brute_force_tour(c)
    assert 0.0 < bound <= opt + 1e-9


@pytest.mark.parametrize("n", [4, 5, 12, 300])
def test_alpha_candidates_are_valid_nearest_first_lists(n):
    c = make_instance(np.random.default_rng(n).random((n, 2))).unit
    cand = alpha_candidates(c, delaunay_graph(c), 5)
    k = min(5, n - 1)
    assert cand.shape == (n, k) and cand.dtype == np.int32
    for i in range(n):
        row = cand[i]
        assert i not in row and len(set(row.tolist())) == k
        d = np.hypot(*(c[row] - c[i]).T)
        assert (np.diff(d) >= -1e-12).all()


def test_alpha_candidates_hold_more_optimal_edges_than_nearest_neighbours():
    # The reference is a long `ls` run on 200 fixed points (near-optimal at this
    # size): alpha-nearness exists to hold its edges with fewer candidates.
    from dttgf_core.pipeline import solve

    c = make_instance(np.random.default_rng(3).random((200, 2))).unit
    tour = solve(c, decoder="ls", decoder_params={"max_kicks": 20000, "k": 8}).tour
    edges = tour_edges(tour)

    def missing(cand):
        have = {frozenset((i, int(j))) for i in range(200) for j in cand[i]}
        return len(edges - have)

    assert missing(alpha_candidates(c, delaunay_graph(c), 4)) < missing(knn_lists(c, 4))


@pytest.mark.parametrize("field,value", [("kopt", 2), ("kopt", 7), ("ascent_iters", 0),
                                         ("accept", -0.1), ("window", 3),
                                         ("candidates", "nope")])
def test_ls_params_reject_bad_values_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        LSParams(**{field: value})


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
        gain, _, jl = _kernels._try_kopt(c, tour, pos, neigh, n, int(t1), depth, queue, inq,
                                         0, 0, jour, 0, ubuf, scratch, gbuf, tabu, touch,
                                         chain)
        inq[:] = False
        assert is_permutation(tour, n)
        assert np.array_equal(pos[tour], np.arange(n))
        if gain > 0:
            assert naive_length(c, tour) == pytest.approx(length - gain, abs=1e-9)
        else:
            assert np.array_equal(tour, before) and jl == 0
        ubuf[0] = 0
