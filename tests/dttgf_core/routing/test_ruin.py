"""Ruin and recreate: every state is a feasible plan, the best is reported with its true
length, and it finds what a poor start leaves."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dttgf_core.callbacks import SearchContext
from dttgf_core.routing.moves import RouteSet
from dttgf_core.routing.ruin import ruin_recreate
from dttgf_core.routing.split import CLOSED, FIXED
from tests.dttgf_core.routing.test_moves import SETTINGS, _lengths, route_sets


def _with_empty(rs: RouteSet, extra: int) -> RouteSet:
    """``rs`` plus ``extra`` empty routes like its first one."""
    def more(a: np.ndarray) -> np.ndarray:
        return np.concatenate([a, np.repeat(a[:1], extra, axis=0)])

    return RouteSet(routes=[*rs.routes, *[np.zeros(0, np.int64)] * extra],
                    start_xy=more(rs.start_xy), end_xy=more(rs.end_xy), kind=more(rs.kind),
                    maxd=more(rs.maxd), maxs=more(rs.maxs), vehicle=more(rs.vehicle),
                    n_vehicles=rs.n_vehicles)


@SETTINGS
@given(route_sets(), st.integers(0, 2), st.sampled_from([0.0, 0.5]), st.integers(1, 3),
       st.sampled_from([0, 3]), st.integers(0, 3), st.sampled_from([0.0, 0.3]), st.booleans(),
       st.sampled_from([1.0, 0.0]))
def test_ruin_keeps_every_customer_and_limit(inst, extra, hot, strings, oropt, seed,
                                             route_share, scan, ls_share):
    xy, rs = inst
    rs = _with_empty(rs, extra)
    m = xy.shape[0]
    before = _lengths(xy, rs, rs.routes)
    res = ruin_recreate(xy, rs, iters=150, deadline=None, ctx=SearchContext(), eps=1e-9,
                        k=4, wide_k=8, hot=hot, cold=hot / 100, strings=strings,
                        length=4, oropt=oropt, seed=seed, route_share=route_share,
                        scan=scan, ls_share=ls_share)
    assert res.iterations == 150
    assert sorted(np.concatenate(res.routes).tolist()) == list(range(m))
    after = _lengths(xy, rs, res.routes)
    for r, seq in enumerate(res.routes):
        assert len(seq) <= rs.maxs[r]
        assert after[r] <= rs.maxd[r] * (1 + 1e-9)
    assert res.total == pytest.approx(after.sum(), rel=1e-9, abs=1e-9)
    assert after.sum() <= before.sum() + 1e-9


def _random_plan(n: int, routes: int, seed: int) -> tuple[np.ndarray, RouteSet]:
    """Customers in a random order cut into equal routes from a central depot, with a
    range that each of them meets and room for two more routes."""
    rng = np.random.default_rng(seed)
    xy = rng.random((n, 2))
    order = rng.permutation(n)
    parts = [np.sort(p).astype(np.int64) for p in np.array_split(order, routes)]
    parts = [order[np.isin(order, p)] for p in parts]
    R = routes + 2
    rs = RouteSet(routes=[*parts, np.zeros(0, np.int64), np.zeros(0, np.int64)],
                  start_xy=np.full((R, 2), 0.5), end_xy=np.full((R, 2), 0.5),
                  kind=np.full(R, CLOSED, np.int32), maxd=np.full(R, np.inf),
                  maxs=np.full(R, n + 1, np.int64), vehicle=np.zeros(R, np.int32),
                  n_vehicles=1)
    rs.maxd[:] = _lengths(xy, rs, rs.routes).max()
    return xy, rs


@pytest.mark.parametrize("hot", [0.0, 0.05])
def test_ruin_shortens_a_random_plan_by_far(hot):
    xy, rs = _random_plan(80, 4, 1)
    before = _lengths(xy, rs, rs.routes).sum()
    res = ruin_recreate(xy, rs, iters=2000, deadline=None, ctx=SearchContext(), eps=1e-9,
                        hot=hot, cold=hot / 100, oropt=3)
    # A random order is several times the length of a good plan of the same routes.
    assert res.total < 0.5 * before
    assert res.improved > 0


def test_ruin_is_reproducible_and_follows_its_seed():
    xy, rs = _random_plan(60, 3, 2)
    a, b = (ruin_recreate(xy, rs, iters=500, deadline=None, ctx=SearchContext(), eps=1e-9,
                          hot=0.05, cold=0.0005, seed=3) for _ in range(2))
    assert all(np.array_equal(p, q) for p, q in zip(a.routes, b.routes, strict=True))
    assert a.total == b.total


def test_ruin_needs_a_budget():
    xy, rs = _random_plan(10, 2, 0)
    with pytest.raises(ValueError, match="iters or a deadline"):
        ruin_recreate(xy, rs, iters=None, deadline=None, ctx=SearchContext(), eps=0.0)


@pytest.mark.parametrize("kw", [{"route_share": 1.5}, {"route_share": -0.1},
                                {"ls_share": 2.0}, {"ls_share": -1.0}, {"blink": 1.0}])
def test_ruin_rejects_shares_outside_0_1(kw):
    xy, rs = _random_plan(10, 2, 0)
    with pytest.raises(ValueError, match="in \\[0, 1"):
        ruin_recreate(xy, rs, iters=1, deadline=None, ctx=SearchContext(), eps=0.0, **kw)


def _capped_plan(n: int, routes: int, seed: int) -> tuple[np.ndarray, RouteSet]:
    """A random plan with no range limit whose routes are all full (``max_sites`` = their
    size) except the last, which has room for one more customer."""
    xy, rs = _random_plan(n, routes, seed)
    rs = RouteSet(routes=rs.routes[:routes], start_xy=rs.start_xy[:routes],
                  end_xy=rs.end_xy[:routes], kind=rs.kind[:routes],
                  maxd=np.full(routes, np.inf), maxs=np.array([len(r) for r in rs.routes[:routes]],
                                                             np.int64),
                  vehicle=rs.vehicle[:routes], n_vehicles=1)
    rs.maxs[-1] += 1
    return xy, rs


def test_ruin_scan_finds_room_beyond_the_candidates():
    """With every route but one full and no empty route, a customer whose few candidates
    all lie in full routes has nowhere to go unless every route is searched."""
    xy, rs = _capped_plan(60, 4, 3)
    blind, seen = (ruin_recreate(xy, rs, iters=300, deadline=None, ctx=SearchContext(),
                                 eps=1e-9, k=2, wide_k=3, strings=2, length=3, ls_share=0.0,
                                 seed=1, scan=scan) for scan in (False, True))
    # The setting bites: without the scan some recreates fail.
    assert blind.failed > 0
    # Total room is one more than the customers and there is no range limit, so a place
    # always exists somewhere.
    assert seen.failed == 0
    assert sorted(np.concatenate(seen.routes).tolist()) == list(range(60))
    for r, seq in enumerate(seen.routes):
        assert len(seq) <= rs.maxs[r]


def test_ruin_route_removal_empties_routes():
    """Without a range limit one route is best (the triangle inequality); removing whole
    routes gets there from eight random ones, even with no local search."""
    xy, rs = _random_plan(80, 8, 4)
    rs.maxd[:] = np.inf
    res = ruin_recreate(xy, rs, iters=60, deadline=None, ctx=SearchContext(), eps=1e-9,
                        route_share=1.0, scan=True, ls_share=0.0, seed=2)
    used = sum(1 for r in res.routes if r.shape[0] > 0)
    assert used <= 2
    assert sorted(np.concatenate(res.routes).tolist()) == list(range(80))


def test_ruin_opens_a_fixed_end_route_only_within_its_range():
    """An empty route with a fixed end far from its start: opening it costs its whole
    length, not that length less the start-to-end leg (an empty route is not flown)."""
    xy = np.array([[5.0, 0.3], [4.9, 0.0], [5.1, 0.0], [5.0, 0.05], [5.0, -0.05]])
    routes = [np.array([0]), np.array([1, 2, 3, 4]), np.zeros(0, np.int64),
              np.zeros(0, np.int64)]
    rs = RouteSet(routes=routes,
                  start_xy=np.array([[0.0, 0.0], [0.0, 0.0], [4.5, 0.0], [0.0, 0.0]]),
                  end_xy=np.array([[0.0, 0.0], [0.0, 0.0], [5.5, 0.0], [0.0, 0.0]]),
                  kind=np.array([CLOSED, CLOSED, FIXED, CLOSED], np.int32),
                  maxd=np.array([np.inf, np.inf, 1.05, np.inf]),
                  maxs=np.array([5, 4, 5, 5], np.int64), vehicle=np.arange(4, dtype=np.int32),
                  n_vehicles=4)
    # Route 0 (the smallest) is removed and route 1 is full, so customer 0 must open a
    # route: through (5, 0.3) the fixed-end one is 2 * sqrt(0.25 + 0.09) = 1.17 > 1.05,
    # though only 0.17 more than its start-to-end leg; a closed one costs 10.02 again.
    res = ruin_recreate(xy, rs, iters=20, deadline=None, ctx=SearchContext(), eps=1e-9,
                        k=2, wide_k=4, route_share=1.0, scan=False, ls_share=0.0, seed=0)
    after = _lengths(xy, rs, res.routes)
    assert sorted(np.concatenate(res.routes).tolist()) == list(range(5))
    for r, seq in enumerate(res.routes):
        assert len(seq) <= rs.maxs[r]
        assert after[r] <= rs.maxd[r] * (1 + 1e-9), (r, seq.tolist(), after[r])
