"""The explicit-state Taus88 generator of the kernels."""

import numba as nb
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dttgf_core._kernels.rng import next_u32, rand, randint, seed_state, state_from
from tests.naive import taus88_next

SEEDS = st.integers(-(2**63), 2**63 - 1)


@nb.njit
def _draws(state, count):
    # Called from compiled code, as the kernels do.
    out = np.empty(count)
    for i in range(count):
        out[i] = rand(state)
    return out


@settings(max_examples=50, deadline=None)
@given(seed=SEEDS, stream=st.integers(0, 2**40))
def test_states_are_valid_taus88_seeds_and_a_function_of_seed_and_stream(seed, stream):
    s = seed_state(seed, stream)
    assert s.dtype == np.int64 and s.shape == (3,)
    assert (s >= np.array([2, 8, 16])).all() and (s < 2**32).all()
    assert np.array_equal(s, seed_state(seed, stream))


@settings(max_examples=20, deadline=None)
@given(seed=SEEDS)
def test_the_stream_matches_a_plain_python_taus88(seed):
    state = seed_state(seed, 3)
    ref = [int(v) for v in state]
    for _ in range(200):
        assert next_u32(state) == taus88_next(ref)
    assert state.tolist() == ref


def test_seeds_and_streams_give_different_sequences():
    firsts = {tuple(_draws(seed_state(seed, stream), 4)) for seed in range(50)
              for stream in range(20)}
    assert len(firsts) == 50 * 20


def test_two_streams_of_one_seed_are_uncorrelated_and_do_not_interact():
    a, b = seed_state(7, 0), seed_state(7, 1)
    xa = _draws(a, 20_000)
    xb = _draws(b, 20_000)
    assert abs(np.corrcoef(xa, xb)[0, 1]) < 0.03
    # Drawing from b in between changed nothing in a's stream.
    again = seed_state(7, 0)
    assert np.array_equal(_draws(again, 20_000), xa)


@settings(max_examples=50, deadline=None)
@given(seed=SEEDS, n=st.integers(1, 2**31 - 1))
def test_values_stay_in_range(seed, n):
    state = seed_state(seed, 0)
    for _ in range(100):
        u = rand(state)
        assert 0.0 <= u < 1.0
        k = randint(state, n)
        assert 0 <= k < n


def test_draws_are_roughly_uniform():
    state = seed_state(12345, 0)
    counts = np.bincount([randint(state, 10) for _ in range(50_000)], minlength=10)
    expected = 5_000
    # chi-square with 9 degrees of freedom: 27.9 is its 0.999 quantile.
    assert ((counts - expected) ** 2 / expected).sum() < 27.9
    u = _draws(state, 50_000)
    hist = np.histogram(u, bins=20, range=(0.0, 1.0))[0]
    assert ((hist - 2_500) ** 2 / 2_500).sum() < 43.8  # 19 dof, 0.999 quantile
    assert u.mean() == pytest.approx(0.5, abs=0.01)


def test_a_state_from_a_generator_follows_the_generator():
    a = state_from(np.random.default_rng(3))
    b = state_from(np.random.default_rng(3))
    c = state_from(np.random.default_rng(4))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert (a >= np.array([2, 8, 16])).all()
