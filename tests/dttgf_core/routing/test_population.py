"""The genetic search's population: order crossover, broken-pairs distance and petal
seeds against slow references, survivor selection and tournaments."""

from __future__ import annotations

import itertools
import math

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from dttgf_core.routing.population import (
    Individual,
    Population,
    broken_pairs,
    neighbours_of,
    order_crossover,
    petal_order,
)
from tests import naive

SETTINGS = settings(max_examples=100, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


@st.composite
def parents(draw):
    m = draw(st.integers(1, 40))
    p1 = np.array(draw(st.permutations(range(m))), dtype=np.int64)
    p2 = np.array(draw(st.permutations(range(m))), dtype=np.int64)
    i = draw(st.integers(0, m - 1))
    j = draw(st.integers(i + 1, m))
    return p1, p2, i, j


@SETTINGS
@given(parents())
def test_order_crossover_equals_naive(inst):
    p1, p2, i, j = inst
    child = order_crossover(p1, p2, i, j)
    assert child.tolist() == naive.order_crossover_naive(p1, p2, i, j)
    assert sorted(child.tolist()) == list(range(p1.shape[0]))
    assert np.array_equal(child[i:j], p1[i:j])


def _cut(perm: np.ndarray, cuts: list[int]) -> list[np.ndarray]:
    bounds = [0, *sorted(set(cuts)), perm.shape[0]]
    return [perm[a:b] for a, b in itertools.pairwise(bounds) if b > a]


@st.composite
def plan_pairs(draw):
    m = draw(st.integers(1, 30))
    out = []
    for _ in range(2):
        perm = np.array(draw(st.permutations(range(m))), dtype=np.int64)
        cuts = draw(st.lists(st.integers(1, max(m - 1, 1)), max_size=5)) if m > 1 else []
        out.append(_cut(perm, cuts))
    return m, out[0], out[1]


@SETTINGS
@given(plan_pairs())
def test_broken_pairs_equals_naive(inst):
    m, a, b = inst
    pa, sa = neighbours_of(a, m)
    pb, sb = neighbours_of(b, m)
    got = broken_pairs(pa, sa, pb, sb)
    assert math.isclose(got, naive.broken_pairs_naive(a, b, m), abs_tol=1e-12)
    assert broken_pairs(pa, sa, pa, sa) == 0.0
    # A route flown the other way round is the same set of pairs.
    rev = [q[::-1] for q in a]
    pr, sr = neighbours_of(rev, m)
    assert broken_pairs(pa, sa, pr, sr) == 0.0


def _individual(routes: list[np.ndarray], m: int, key: float) -> Individual:
    R = len(routes)
    return Individual(routes=routes, rtype=np.zeros(R, np.int32),
                      vehicle=np.zeros(R, np.int32), cost=np.zeros(R), key=(key, key),
                      chromosome=np.concatenate(routes) if routes else np.zeros(0, np.int64))


@SETTINGS
@given(st.integers(4, 25), st.integers(2, 12), st.integers(1, 6), st.integers(0, 2**31 - 1))
def test_survivors_keep_the_best_drop_clones_first(m, P, size, seed):
    assume(size < P)
    rng = np.random.default_rng(seed)
    pop = Population(n_close=3, n_elite=2)
    members = []
    for _ in range(P):
        perm = rng.permutation(m).astype(np.int64)
        cuts = rng.integers(1, m, size=int(rng.integers(0, 4))).tolist()
        members.append(_individual(_cut(perm, cuts), m, float(rng.random())))
    # Two clones of the last individual (same routes), both worse than it.
    clone = members[-1]
    for d in (0.5, 0.6):
        members.append(_individual([q.copy() for q in clone.routes], m, clone.key[0] + d))
    for ind in members:
        pop.add(ind)
    assert pop.dist.shape == (len(members), len(members))
    assert np.allclose(pop.dist, pop.dist.T)
    best = min(members, key=lambda x: x.key)
    gaps = pop.dist + np.diag(np.full(len(members), np.inf))
    was_clone = {id(x) for x, dm in zip(members, gaps.min(axis=1), strict=True)
                 if dm == 0.0}
    pop.select_survivors(len(members) - 2)
    # The clone group has three members, so the first two dropped are clones, and one
    # member of every clone group stays.
    kept = {id(x) for x in pop.members}
    removed = [x for x in members if id(x) not in kept]
    assert len(removed) == 2
    assert all(id(x) in was_clone for x in removed)
    assert any(id(x) in kept for x in members
               if broken_pairs(x.pred, x.succ, clone.pred, clone.succ) == 0.0)
    pop.select_survivors(size)
    assert len(pop) == size
    assert pop.best() is best
    fit = pop.biased_fitness()
    assert fit.shape == (size,)
    assert np.all(fit >= 0.0)
    t = pop.tournament(np.random.default_rng(seed))
    assert any(t is x for x in pop.members)


def test_biased_fitness_ranks_cost_and_diversity():
    m = 12
    base = [np.arange(0, 6, dtype=np.int64), np.arange(6, 12, dtype=np.int64)]
    near = [np.array([1, 0, 2, 3, 4, 5]), np.arange(6, 12, dtype=np.int64)]
    far = [np.array([0, 6, 1, 7, 2, 8]), np.array([3, 9, 4, 10, 5, 11])]
    pop = Population(n_close=1, n_elite=0)
    pop.add(_individual(base, m, 1.0))
    pop.add(_individual(near, m, 2.0))
    pop.add(_individual(far, m, 3.0))
    fit = pop.biased_fitness()
    # The cheapest is not the most diverse; with no elite, diversity weighs as much as
    # cost, so the far plan (worst cost, best diversity) beats the near one.
    assert fit[2] < fit[1]
    assert fit[0] <= fit[1]


@st.composite
def petal_inputs(draw):
    m = draw(st.integers(1, 60))
    # Integer grid points: ties in angle and in distance happen and must break the same way.
    pts = draw(st.lists(st.tuples(st.integers(-5, 5), st.integers(-5, 5)),
                        min_size=m, max_size=m))
    petals = draw(st.floats(0.1, 40.0))
    offset = draw(st.floats(-4.0, 4.0))
    return np.array(pts, dtype=np.float64), petals, offset


@SETTINGS
@given(petal_inputs())
def test_petal_order_equals_naive(inst):
    xy, petals, offset = inst
    got = petal_order(xy, 0.5, -0.25, petals, offset)
    assert got.dtype == np.int64
    assert sorted(got.tolist()) == list(range(xy.shape[0]))
    assert got.tolist() == naive.petal_order_naive(xy, 0.5, -0.25, petals, offset)


def test_petals_go_out_along_one_sector_and_back_along_the_next():
    # Customers on 8 rays of 5 around the start: 4 petals are the 8 rays, out and back.
    ang = np.repeat(np.arange(8) * np.pi / 4 + 0.1, 5)
    rad = np.tile(np.arange(1, 6, dtype=np.float64), 8)
    xy = np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    order = petal_order(xy, 0.0, 0.0, 4, 0.0)
    r = np.hypot(*xy[order].T).reshape(8, 5)
    assert (np.diff(r[0::2], axis=1) > 0).all() and (np.diff(r[1::2], axis=1) < 0).all()
    sector = np.round((np.arctan2(xy[order, 1], xy[order, 0]) % (2 * np.pi)) / (np.pi / 4))
    assert sector.reshape(8, 5).tolist() == [[k] * 5 for k in range(8)]
