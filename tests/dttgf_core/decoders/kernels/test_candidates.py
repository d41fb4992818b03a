"""The alpha-nearness kernels of `ls` against naive references."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dttgf_core.decoders._kernels.candidates import alpha_values, ascent_rounds
from dttgf_core.delaunay import delaunay_graph
from dttgf_core.graph import EdgeSet, knn_lists
from tests.naive import alpha_naive, brute_force_tour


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
    got = alpha_values(n, pool.u, pool.v, pool.length, pi)
    w = pool.length + pi[pool.u] + pi[pool.v]
    assert got == pytest.approx(alpha_naive(n, pool.u, pool.v, w), abs=1e-9)
    assert (got >= -1e-12).all()


@settings(max_examples=30, deadline=None)
@given(n=st.integers(5, 9), seed=st.integers(0, 10**6))
def test_held_karp_bound_is_below_the_optimum(n, seed):
    c = np.random.default_rng(seed).random((n, 2))
    pool = _pool(c)  # all pairs: 10 nearest of n <= 9 points
    assert pool.m == n * (n - 1) // 2
    pi, vprev, best = np.zeros(n), np.zeros(n), np.zeros(n)
    track = np.array([0.2 * pool.length.mean(), -np.inf])
    status, done = ascent_rounds(n, pool.u, pool.v, pool.length, 100, 0.01 ** (1 / 100), pi,
                                 vprev, best, track)
    assert status >= 0 and 1 <= done <= 100 and (status == 1 or done == 100)
    _, opt = brute_force_tour(c)
    assert 0.0 < track[1] <= opt + 1e-9
