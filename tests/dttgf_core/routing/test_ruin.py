"""Ruin and recreate, and the fleet minimisation before it: every state is a feasible
plan, the best is reported with its true length, and each finds what a poor start
leaves."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dttgf_core.callbacks import SearchContext
from dttgf_core.routing.moves import RouteSet
from dttgf_core.routing.ruin import fleet_minimise, ruin_recreate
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


@SETTINGS
@given(route_sets(), st.integers(1, 3), st.integers(0, 3), st.sampled_from([0.0, 0.3, 1.0]),
       st.booleans(), st.sampled_from([0, 7, 150]))
def test_fleet_minimise_keeps_every_customer_and_limit(inst, strings, seed, route_share,
                                                       scan, iters):
    xy, rs = inst
    m = xy.shape[0]
    before = sum(1 for r in rs.routes if r.shape[0] > 0)
    res = fleet_minimise(xy, rs, iters=iters, deadline=None, ctx=SearchContext(), wide_k=8,
                         strings=strings, length=4, route_share=route_share, scan=scan,
                         seed=seed)
    assert sorted(np.concatenate(res.routes).tolist()) == list(range(m))
    after = _lengths(xy, rs, res.routes)
    for r, seq in enumerate(res.routes):
        assert len(seq) <= rs.maxs[r]
        assert after[r] <= rs.maxd[r] * (1 + 1e-9)
        # No route is opened: one empty at the start stays empty.
        if rs.routes[r].shape[0] == 0:
            assert seq.shape[0] == 0
    used = sum(1 for r in res.routes if r.shape[0] > 0)
    assert res.removed == before - used >= 0


def _cluster_plan(halves: int) -> tuple[np.ndarray, RouteSet]:
    """Three tight clusters of 12 customers, one unit from a depot at the origin in
    three directions, each cluster split over ``halves`` routes; the range (2.2) lets one
    route serve a whole cluster but never two (a second costs >= 1.7 more)."""
    rng = np.random.default_rng(5)
    centres = np.array([[np.cos(a), np.sin(a)] for a in (0.0, 2.1, 4.2)])
    xy = np.concatenate([c + 0.01 * rng.standard_normal((12, 2)) for c in centres])
    routes = [np.asarray(p, np.int64) for c in range(3)
              for p in np.array_split(np.arange(12 * c, 12 * c + 12), halves)]
    R = len(routes)
    rs = RouteSet(routes=routes, start_xy=np.zeros((R, 2)), end_xy=np.zeros((R, 2)),
                  kind=np.full(R, CLOSED, np.int32), maxd=np.full(R, 2.2),
                  maxs=np.full(R, 40, np.int64), vehicle=np.zeros(R, np.int32), n_vehicles=1)
    return xy, rs


@pytest.mark.parametrize("route_share", [0.0, 0.3])
def test_fleet_minimise_reaches_the_fewest_routes(route_share):
    xy, rs = _cluster_plan(4)
    res = fleet_minimise(xy, rs, iters=3000, deadline=None, ctx=SearchContext(), wide_k=8,
                         route_share=route_share, seed=1)
    assert sum(1 for r in res.routes if r.shape[0] > 0) == 3
    assert res.removed == 9
    assert sorted(np.concatenate(res.routes).tolist()) == list(range(36))
    assert (_lengths(xy, rs, res.routes) <= 2.2 * (1 + 1e-9)).all()


def test_fleet_minimise_fills_waypoint_caps():
    """No range: the caps alone set the fleet, ceil(60 / 16) = 4 routes of eight."""
    xy, rs = _random_plan(60, 8, 6)
    rs.maxd[:] = np.inf
    rs.maxs[:] = 16
    res = fleet_minimise(xy, rs, iters=4000, deadline=None, ctx=SearchContext(), seed=0)
    assert sum(1 for r in res.routes if r.shape[0] > 0) == 4
    assert all(len(r) <= 16 for r in res.routes)
    assert sorted(np.concatenate(res.routes).tolist()) == list(range(60))


def test_fleet_minimise_is_reproducible():
    xy, rs = _random_plan(60, 6, 2)
    a, b = (fleet_minimise(xy, rs, iters=800, deadline=None, ctx=SearchContext(),
                           route_share=0.1, seed=4) for _ in range(2))
    assert all(np.array_equal(p, q) for p, q in zip(a.routes, b.routes, strict=True))
    assert a.removed == b.removed and a.accepted == b.accepted


@pytest.mark.parametrize(("iters", "route_share", "blink", "strings"),
                         [(None, 0.0, 0.01, 3), (5, 1.5, 0.01, 3), (5, 0.0, 1.0, 3),
                          (5, 0.0, 0.01, 0)])
def test_fleet_minimise_rejects_bad_arguments(iters, route_share, blink, strings):
    xy, rs = _random_plan(10, 2, 0)
    with pytest.raises(ValueError, match=r"needs iters|must be"):
        fleet_minimise(xy, rs, iters=iters, deadline=None, ctx=SearchContext(),
                       route_share=route_share, blink=blink, strings=strings)
