"""The routing stage's share of the time limit and the route estimate behind it
(docs/decisions.md §32)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from dttgf_core.routing import (
    PATH_SHARE,
    ROUTING_SHARE,
    Fleet,
    RoutingParams,
    Vehicle,
    routing_share,
    share_by_route_size,
)
from dttgf_core.routing.fleet import estimate_routes, hilbert_order

SETTINGS = settings(max_examples=40, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(st.integers(1, 6), st.integers(0, 2**32 - 1))
def test_hilbert_order_walks_a_full_grid_in_unit_steps(k, seed):
    side = 2 ** k
    g = np.stack(np.meshgrid(np.arange(side), np.arange(side)), axis=-1).reshape(-1, 2)
    pts = g[np.random.default_rng(seed).permutation(g.shape[0])].astype(np.float64)
    order = hilbert_order(pts, order=k)
    assert np.array_equal(np.sort(order), np.arange(pts.shape[0]))
    steps = np.hypot(*np.diff(pts[order], axis=0).T)
    assert np.allclose(steps, 1.0)


@st.composite
def instances(draw):
    n = draw(st.integers(3, 60))
    pts = draw(st.lists(st.tuples(st.integers(0, 1000), st.integers(0, 1000)),
                        min_size=n, max_size=n, unique=True))
    coords = np.array(pts, dtype=np.float64)
    depot = draw(st.integers(0, n - 1))
    return coords, depot


def _reach(coords: np.ndarray, depot: int) -> float:
    return 2.0 * float(np.hypot(*(coords - coords[depot]).T).max())


@SETTINGS
@given(instances(), st.floats(1.01, 4.0), st.one_of(st.none(), st.integers(1, 10)))
def test_estimate_routes_counts_every_customer_and_meets_the_caps(inst, factor, cap):
    coords, depot = inst
    reach = _reach(coords, depot)
    assume(reach > 0)
    fleet = Fleet((Vehicle(start=depot, max_distance=factor * reach, max_sites=cap),))
    est = estimate_routes(coords, fleet.resolved(coords.shape[0], depot))
    assert est is not None
    m, r = est
    assert m == coords.shape[0] - 1
    assert r <= m
    if cap is not None:
        assert r >= math.ceil(m / cap)


@pytest.mark.parametrize("seed", range(8))
def test_estimate_routes_is_one_route_when_the_range_allows_the_whole_curve(seed):
    # Random points: no three collinear, so a second route always costs more.
    rng = np.random.default_rng(seed)
    coords = rng.random((int(rng.integers(3, 80)), 2))
    depot = int(rng.integers(0, coords.shape[0]))
    rows = np.delete(np.arange(coords.shape[0]), depot)
    walk = coords[np.concatenate([[depot], rows[hilbert_order(coords[rows])], [depot]])]
    whole = float(np.hypot(*np.diff(walk, axis=0).T).sum())
    fleet = Fleet((Vehicle(start=depot, max_distance=1.001 * whole),))
    est = estimate_routes(coords, fleet.resolved(coords.shape[0], depot))
    # Splitting a route only adds legs to and from the start (triangle inequality).
    assert est is not None and est[1] == 1


def test_estimate_routes_is_none_when_a_site_is_out_of_range():
    coords = np.array([[0.0, 0.0], [1.0, 0.0], [10.0, 0.0]])
    fleet = Fleet((Vehicle(start=0, max_distance=5.0),)).resolved(3, 0)
    assert estimate_routes(coords, fleet) is None


@pytest.fixture(scope="module")
def square() -> np.ndarray:
    return np.random.default_rng(3).random((400, 2))


def test_the_share_of_a_single_tour_a_path_and_min_max(square):
    n = square.shape[0]
    assert routing_share(Fleet((Vehicle(),)).resolved(n, 0), square) == 0.0
    assert routing_share(Fleet((Vehicle(end=None),)).resolved(n, 0), square) == PATH_SHARE
    minmax = Fleet((Vehicle(count=3, max_distance=1.2 * _reach(square, 0)),),
                   objective="min_max").resolved(n, 0)
    assert routing_share(minmax, square) == ROUTING_SHARE


def test_the_share_grows_with_the_routes_and_stays_within_its_bounds(square):
    n = square.shape[0]
    reach = _reach(square, 0)
    prm = RoutingParams()
    shares = []
    per_route = []
    for factor in (50.0, 4.0, 2.0, 1.3, 1.02):
        fleet = Fleet((Vehicle(max_distance=factor * reach),)).resolved(n, 0)
        m, r = estimate_routes(square, fleet) or (0, 0)
        per_route.append(m / r)
        shares.append(routing_share(fleet, square, prm))
    assert per_route[0] >= prm.share_sites_hi and shares[0] == ROUTING_SHARE
    assert per_route[-1] <= prm.share_sites_lo and shares[-1] == prm.many_routes_share
    assert all(ROUTING_SHARE <= s <= prm.many_routes_share for s in shares)
    # Fewer customers per route, never a smaller share.
    for i in range(len(shares) - 1):
        if per_route[i + 1] <= per_route[i]:
            assert shares[i + 1] >= shares[i]
    fleet = Fleet((Vehicle(max_distance=1.02 * reach),)).resolved(n, 0)
    assert routing_share(fleet) == ROUTING_SHARE
    assert routing_share(fleet, square, RoutingParams(share=0.45)) == 0.45


@SETTINGS
@given(st.floats(1.0, 2000.0), st.floats(1.0, 2000.0))
def test_the_share_by_route_size_is_log_linear_between_the_bounds(p1, p2):
    prm = RoutingParams(share_sites_lo=25.0, share_sites_hi=100.0, many_routes_share=0.7)
    for per, want in ((100.0, ROUTING_SHARE), (50.0, 0.5), (25.0, 0.7), (10.0, 0.7),
                      (400.0, ROUTING_SHARE)):
        assert share_by_route_size(per, prm) == pytest.approx(want)
    assume(p1 < p2)
    s1, s2 = share_by_route_size(p1, prm), share_by_route_size(p2, prm)
    assert ROUTING_SHARE <= s2 <= s1 <= 0.7


def test_the_share_never_falls_below_the_routing_share():
    prm = RoutingParams(many_routes_share=0.1)
    assert share_by_route_size(10.0, prm) == ROUTING_SHARE


def test_max_route_caps_the_estimate_and_long_routes_keep_the_default_share():
    # 20,000 customers on one unlimited route: the cap of the estimate's routes keeps
    # the split linear; many capped routes are still long ones, so the default share.
    coords = np.random.default_rng(5).random((20_001, 2))
    fleet = Fleet((Vehicle(max_distance=1e9),)).resolved(coords.shape[0], 0)
    assert routing_share(fleet, coords) == ROUTING_SHARE
    m, r = estimate_routes(coords, fleet, max_route=301) or (0, 0)
    assert m == 20_000 and r >= math.ceil(m / 301)


@pytest.mark.parametrize("kw", [{"share": 0.0}, {"share": 1.0}, {"many_routes_share": 1.2},
                                {"share_sites_lo": 200.0}, {"share_sites_lo": 0.0},
                                {"share": True}])
def test_bad_share_params_are_refused(kw):
    with pytest.raises(ValueError):
        RoutingParams(**kw)
