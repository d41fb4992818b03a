"""The inter-route search: it keeps every customer once, every limit, and never worsens
its objective."""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from dttgf_core.callbacks import SearchContext
from dttgf_core.graph import knn_lists
from dttgf_core.routing.moves import RouteSet, inter_route_search, swap_star_best
from dttgf_core.routing.split import CLOSED, FIXED, OPEN
from tests import naive

SETTINGS = settings(max_examples=80, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


def _vtype(rs: RouteSet, r: int) -> dict:
    kind = int(rs.kind[r])
    end = "start" if kind == CLOSED else (tuple(rs.end_xy[r]) if kind == FIXED else None)
    return {"start": tuple(rs.start_xy[r]), "end": end,
            "maxd": None if not np.isfinite(rs.maxd[r]) else float(rs.maxd[r]),
            "maxs": int(rs.maxs[r])}


def _lengths(xy: np.ndarray, rs: RouteSet, routes: list[np.ndarray]) -> np.ndarray:
    return np.array([naive.route_cost([tuple(xy[i]) for i in seq], _vtype(rs, r))
                     if len(seq) else 0.0 for r, seq in enumerate(routes)])


@st.composite
def route_sets(draw):
    m = draw(st.integers(2, 30))
    R = draw(st.integers(2, 6))
    xy = np.array(draw(st.lists(st.tuples(st.integers(0, 30), st.integers(0, 30)),
                                min_size=m, max_size=m)), dtype=np.float64)
    cut = sorted(draw(st.lists(st.integers(0, m), min_size=R - 1, max_size=R - 1)))
    bounds = [0, *cut, m]
    routes = [np.arange(bounds[r], bounds[r + 1], dtype=np.int64) for r in range(R)]
    depots = np.array(draw(st.lists(st.tuples(st.integers(0, 30), st.integers(0, 30)),
                                    min_size=2, max_size=2)), dtype=np.float64)
    kind = np.array(draw(st.lists(st.sampled_from([CLOSED, FIXED, OPEN]), min_size=R,
                                  max_size=R)), dtype=np.int32)
    start = depots[draw(st.lists(st.integers(0, 1), min_size=R, max_size=R))]
    end = np.where((kind == CLOSED)[:, None], start,
                   depots[draw(st.lists(st.integers(0, 1), min_size=R, max_size=R))])
    n_veh = draw(st.integers(1, R))
    vehicle = np.array(draw(st.lists(st.integers(0, n_veh - 1), min_size=R, max_size=R)),
                       dtype=np.int32)
    rs = RouteSet(routes=routes, start_xy=start, end_xy=end, kind=kind,
                  maxd=np.full(R, np.inf), maxs=np.full(R, m + 1, np.int64),
                  vehicle=vehicle, n_vehicles=n_veh)
    # Limits that the starting routes meet, some of them tight.
    lengths = _lengths(xy, rs, routes)
    slack = draw(st.lists(st.sampled_from([None, 1.0, 1.2, 2.0]), min_size=R, max_size=R))
    rs.maxd = np.array([np.inf if s is None else max(lengths[r], 1.0) * s
                        for r, s in enumerate(slack)])
    caps = draw(st.lists(st.sampled_from([None, 0, 1, 3]), min_size=R, max_size=R))
    rs.maxs = np.array([m + 1 if c is None else len(routes[r]) + c
                        for r, c in enumerate(caps)], dtype=np.int64)
    return xy, rs


@SETTINGS
@given(route_sets(), st.sampled_from(["min_total", "min_max"]),
       st.tuples(st.booleans(), st.booleans(), st.booleans()), st.booleans(),
       st.sampled_from([0, 2, 3]), st.booleans())
def test_inter_route_search_keeps_routes_valid_and_improves(inst, objective, switches,
                                                            intra, oropt, star):
    xy, rs = inst
    assume(any(switches) or oropt or star)
    m = xy.shape[0]
    before = _lengths(xy, rs, rs.routes)
    res = inter_route_search(xy, rs, objective=objective, k=5, switches=switches,
                             max_evals=10**7, deadline=None, ctx=SearchContext(), eps=1e-9,
                             intra=intra, oropt=oropt, swap_star=star)
    assert res.local_optimum
    assert sorted(np.concatenate(res.routes).tolist()) == list(range(m))
    after = _lengths(xy, rs, res.routes)
    for r, seq in enumerate(res.routes):
        assert len(seq) <= rs.maxs[r]
        assert after[r] <= rs.maxd[r] * (1 + 1e-9)
        if not res.touched[r]:
            assert np.array_equal(seq, rs.routes[r])
    w0 = np.bincount(rs.vehicle, weights=before, minlength=rs.n_vehicles)
    w1 = np.bincount(rs.vehicle, weights=after, minlength=rs.n_vehicles)
    if objective == "min_total":
        assert after.sum() <= before.sum() + 1e-9
        if res.moves:
            assert after.sum() < before.sum()
    else:
        assert w1.max() <= w0.max() + 1e-9
        if res.moves:
            assert (w1.max() < w0.max() - 1e-12) or after.sum() < before.sum()


def test_relocate_moves_a_customer_to_the_route_it_belongs_to():
    # Two closed routes from (0, 0); customer 2 sits next to route 1's customers.
    xy = np.array([[10.0, 0.0], [11.0, 0.0], [0.0, 10.0], [0.0, 11.0]])
    rs = RouteSet(routes=[np.array([0, 1, 2]), np.array([3])],
                  start_xy=np.zeros((2, 2)), end_xy=np.zeros((2, 2)),
                  kind=np.array([CLOSED, CLOSED], np.int32), maxd=np.full(2, np.inf),
                  maxs=np.full(2, 10, np.int64), vehicle=np.array([0, 1], np.int32),
                  n_vehicles=2)
    res = inter_route_search(xy, rs, objective="min_total", k=3,
                             switches=(True, False, False), max_evals=1000, deadline=None,
                             ctx=SearchContext(), eps=1e-9)
    assert sorted(res.routes[0].tolist()) == [0, 1]
    assert sorted(res.routes[1].tolist()) == [2, 3]
    assert math.isclose(_lengths(xy, rs, res.routes).sum(), 22.0 + 22.0)


def _soft_total(xy, rs, routes, lam):
    lens = _lengths(xy, rs, routes)
    over = np.maximum(lens - rs.maxd, 0.0)
    return float((lens + lam * np.where(np.isfinite(over), over, 0.0)).sum()), lens


@SETTINGS
@given(route_sets(), st.floats(0.0, 5.0), st.booleans(), st.sampled_from([0, 3]),
       st.booleans())
def test_soft_ranges_never_raise_the_penalised_total(inst, lam, intra, oropt, star):
    xy, rs = inst
    m = xy.shape[0]
    # Tighten every range below its route's length, so the start is infeasible too.
    start = _lengths(xy, rs, rs.routes)
    rs.maxd = np.where(np.isfinite(rs.maxd), np.maximum(start * 0.7, 1e-3), np.inf)
    before, _ = _soft_total(xy, rs, rs.routes, lam)
    res = inter_route_search(xy, rs, objective="min_total", k=5,
                             switches=(True, True, True), max_evals=10**7, deadline=None,
                             ctx=SearchContext(), eps=1e-9, intra=intra, oropt=oropt,
                             lam=lam, swap_star=star)
    assert sorted(np.concatenate(res.routes).tolist()) == list(range(m))
    after, _ = _soft_total(xy, rs, res.routes, lam)
    assert after <= before + 1e-9
    if res.moves:
        assert after < before
    for r, seq in enumerate(res.routes):
        assert len(seq) <= rs.maxs[r]


def test_intra_route_moves_untangle_a_route():
    # One closed route flown in a crossing order; a second one far away, from its own
    # start next to its customer. Without intra moves nothing changes (no inter-route
    # move helps); with them the route ends as short as its best order.
    xy = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0], [0.0, 2.0], [100.0, 100.0]])
    far = np.array([[0.0, 0.0], [100.0, 99.0]])
    rs = RouteSet(routes=[np.array([0, 1, 2, 3]), np.array([4])],
                  start_xy=far, end_xy=far,
                  kind=np.array([CLOSED, CLOSED], np.int32), maxd=np.full(2, np.inf),
                  maxs=np.full(2, 10, np.int64), vehicle=np.array([0, 1], np.int32),
                  n_vehicles=2)
    kw: dict[str, Any] = dict(objective="min_total", k=4, switches=(True, True, True),
                              max_evals=10**6, deadline=None, ctx=SearchContext(), eps=1e-9)
    plain = inter_route_search(xy, rs, **kw)
    assert plain.moves == 0
    best = min(naive.route_cost([tuple(xy[i]) for i in p], _vtype(rs, 0))
               for p in itertools.permutations(range(4)))
    for oropt in (0, 3):
        res = inter_route_search(xy, rs, intra=True, oropt=oropt, **kw)
        assert res.moves > 0
        assert math.isclose(_lengths(xy, rs, res.routes)[0], best)


def test_or_opt_moves_a_pair_between_routes():
    # Two closed routes from their own starts; customers 2 and 3, a close pair, fly in
    # route 0 but sit next to route 1's start. Relocating either alone lengthens the
    # plan, moving the pair together shortens it.
    xy = np.array([[10.0, 0.0], [11.0, 0.0], [0.0, 10.0], [0.0, 10.5], [0.0, 11.0]])
    starts = np.array([[10.0, -1.0], [0.0, 12.0]])
    rs = RouteSet(routes=[np.array([0, 1, 2, 3]), np.array([4])],
                  start_xy=starts, end_xy=starts,
                  kind=np.array([CLOSED, CLOSED], np.int32), maxd=np.full(2, np.inf),
                  maxs=np.full(2, 10, np.int64), vehicle=np.array([0, 1], np.int32),
                  n_vehicles=2)
    # Route 0 is full: nothing can join it (route 1 cannot be merged into it).
    rs.maxd[0] = _lengths(xy, rs, rs.routes)[0] * (1 + 1e-6)
    kw: dict[str, Any] = dict(objective="min_total", k=4, switches=(True, False, False),
                              max_evals=10**6, deadline=None, ctx=SearchContext(), eps=1e-9)
    assert inter_route_search(xy, rs, **kw).moves == 0
    res = inter_route_search(xy, rs, oropt=2, **kw)
    assert sorted(res.routes[0].tolist()) == [0, 1]
    assert sorted(res.routes[1].tolist()) == [2, 3, 4]
    assert math.isclose(_lengths(xy, rs, res.routes).sum(), 2.0 + math.sqrt(2.0) + 4.0)


@SETTINGS
@given(route_sets(), st.booleans(), st.data())
def test_swap_star_finds_the_best_exchange(inst, limits, data):
    xy, rs = inst
    live = [r for r, q in enumerate(rs.routes) if len(q) > 0]
    assume(len(live) >= 2)
    r1, r2 = data.draw(st.sampled_from(list(itertools.permutations(live, 2))))
    if not limits:
        rs.maxd = np.full(len(rs.routes), np.inf)
    rs.maxs = np.full(len(rs.routes), xy.shape[0] + 1, np.int64)
    # Every other customer a candidate: the granular kernel then sees every pair.
    got, u, v = swap_star_best(xy, rs, r1, r2, knn_lists(xy, xy.shape[0]))
    want = naive.swap_star_naive(xy, rs.routes[r1].tolist(), rs.routes[r2].tolist(),
                                 _vtype(rs, r1), _vtype(rs, r2))
    if math.isfinite(got):
        assert u in rs.routes[r1] and v in rs.routes[r2]
        assert got < 0
        # The kernel takes each side's best place, then checks the ranges; the reference
        # also tries the places that fit, so it can only be as good or better.
        assert want <= got + 1e-9
    if not limits:
        if want < -1e-9:
            assert math.isclose(got, want, abs_tol=1e-9)
        else:
            assert not math.isfinite(got) or got >= want - 1e-9


def test_swap_star_exchanges_customers_between_crossing_routes():
    # Each route holds one customer of the other side; only exchanges are on, and
    # neither fits in the other's old place.
    xy = np.array([[10, 0], [10, 2], [-10, 1], [-10, 0], [-10, 2], [10, 1]], dtype=float)
    rs = RouteSet(routes=[np.array([0, 1, 2]), np.array([3, 4, 5])],
                  start_xy=np.zeros((2, 2)), end_xy=np.zeros((2, 2)),
                  kind=np.array([CLOSED, CLOSED], np.int32), maxd=np.full(2, np.inf),
                  maxs=np.full(2, 7, np.int64), vehicle=np.array([0, 1], np.int32),
                  n_vehicles=2)
    before = _lengths(xy, rs, rs.routes).sum()
    res = inter_route_search(xy, rs, objective="min_total", k=5,
                             switches=(False, False, False), max_evals=10**6, deadline=None,
                             ctx=SearchContext(), eps=1e-9, swap_star=True)
    assert res.moves >= 1
    assert _lengths(xy, rs, res.routes).sum() < before - 1.0
    sides = [set(np.sign(xy[q, 0]).tolist()) for q in res.routes]
    assert sides == [{1.0}, {-1.0}] or sides == [{-1.0}, {1.0}]
