"""The split DPs against slow references on the same sequence."""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dttgf_core.errors import InvalidInputError
from dttgf_core.routing import Fleet, Vehicle
from dttgf_core.routing.split import segment_cost, split_min_max, split_min_total, split_soft
from tests import naive
from tests.dttgf_core.routing.checks import types_from, vtype_dict

SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


@st.composite
def instances(draw, max_m: int = 14, max_types: int = 2):
    """(coords, fleet, m): the customers are rows 0..m-1, the depots rows m.."""
    m = draw(st.integers(1, max_m))
    n_types = draw(st.integers(1, max_types))
    n_dep = draw(st.integers(1, 3))
    grid = draw(st.booleans())
    raw = draw(st.lists(st.tuples(st.integers(0, 20), st.integers(0, 20)),
                        min_size=m + n_dep, max_size=m + n_dep))
    coords = np.array(raw, dtype=np.float64) * (1.0 if grid else 7.3)
    vs = []
    for _ in range(n_types):
        start = m + draw(st.integers(0, n_dep - 1))
        end = draw(st.sampled_from(["start", None, "fixed"]))
        if end == "fixed":
            end = m + draw(st.integers(0, n_dep - 1))
        ranged = draw(st.booleans())
        capped = draw(st.booleans())
        vs.append(dict(start=start, end=end, ranged=ranged,
                       max_sites=draw(st.integers(1, 5)) if capped else None,
                       slack=draw(st.floats(1.0, 3.0))))
    # Each range at least the farthest single-customer route of its type, times a slack.
    out = []
    for v in vs:
        s = coords[v["start"]]
        e = s if v["end"] in ("start",) else (None if v["end"] is None else coords[v["end"]])
        d = np.hypot(*(coords[:m] - s).T)
        need = d + (np.hypot(*(coords[:m] - e).T) if e is not None else 0.0)
        maxd = float(need.max() * v["slack"]) + 1.0 if v["ranged"] else None
        out.append(Vehicle(start=v["start"], end=v["end"], max_distance=maxd,
                           max_sites=v["max_sites"]))
    return coords, Fleet(vehicles=tuple(out)), m


def test_segment_cost_matches_naive():
    coords = np.array([[0.0, 0.0], [3.0, 4.0], [6.0, 8.0], [1.0, 1.0]])
    fleet = Fleet((Vehicle(start=3, end=None), Vehicle(start=3), Vehicle(start=3, end=0)))
    types = types_from(coords, fleet, 3)
    for t, v in enumerate(fleet.vehicles):
        want = naive.route_cost([tuple(p) for p in coords[0:3]], vtype_dict(coords, v))
        assert math.isclose(segment_cost(coords[:3], types, t, 0, 3), want)


@SETTINGS
@given(instances())
def test_min_total_split_equals_naive_dp(inst):
    coords, fleet, m = inst
    # No route caps (an unlimited type's "auto" sorties would cap it at one route).
    types = dataclasses.replace(types_from(coords, fleet, m),
                                cap=np.full(len(fleet.vehicles), -1, np.int64))
    seg = split_min_total(coords[:m], types)
    want = naive.split_naive(coords[:m], [vtype_dict(coords, v) for v in fleet.vehicles])
    assert math.isclose(float(seg.cost.sum()), want, rel_tol=1e-9, abs_tol=1e-9)
    # The segments tile the sequence and each fits its type.
    assert seg.a[0] == 0 and seg.b[-1] == m
    assert np.array_equal(seg.a[1:], seg.b[:-1])
    for r in range(seg.n_routes):
        v = fleet.vehicles[int(seg.rtype[r])]
        pts = [tuple(p) for p in coords[seg.a[r]:seg.b[r]]]
        assert naive.route_fits(pts, vtype_dict(coords, v))


@SETTINGS
@given(instances(max_m=10, max_types=1), st.integers(1, 4))
def test_route_cap_is_met_or_reported(inst, cap):
    coords, fleet, m = inst
    v = fleet.vehicles[0]
    fleet = Fleet((Vehicle(start=v.start, end=v.end, max_distance=v.max_distance,
                           max_sites=v.max_sites, sorties=cap),))
    types = types_from(coords, fleet, m)
    vt = vtype_dict(coords, fleet.vehicles[0])
    # The best split with at most `cap` routes, by the naive block DP.
    want = naive.block_cost_naive([tuple(p) for p in coords[:m]], vt, cap)
    try:
        seg = split_min_total(coords[:m], types)
    except InvalidInputError as exc:
        assert exc.field == "vehicles"
        # The penalty search can miss a split with few routes that costs more (a duality
        # gap), but never one that is the cheapest anyway.
        assert want > naive.split_naive(coords[:m], [vt]) * (1 + 1e-9) or want == math.inf
        return
    assert seg.n_routes <= cap
    assert float(seg.cost.sum()) >= want * (1 - 1e-9)


@SETTINGS
@given(instances(max_m=7, max_types=1), st.integers(1, 3),
       st.sampled_from([None, 1, 2, 3]))
def test_min_max_split_equals_brute_force(inst, k, per):
    coords, fleet, m = inst
    v = fleet.vehicles[0]
    sorties: int | Literal["auto"] = "auto" if per is None else per
    # With neither limit nor cap a vehicle flies one route ("auto" -> 1).
    fleet = Fleet((Vehicle(count=k, start=v.start, end=v.end, max_distance=v.max_distance,
                           max_sites=v.max_sites, sorties=sorties),), objective="min_max")
    cap = fleet.vehicles[0].sortie_cap
    vt = vtype_dict(coords, fleet.vehicles[0])
    want = naive.min_max_naive(coords[:m], [(vt, cap)] * k)
    types = types_from(coords, fleet, m)
    vtype = fleet.vehicle_type_of()
    if want == math.inf:
        try:
            split_min_max(coords[:m], types, vtype)
        except InvalidInputError as exc:
            assert exc.field == "vehicles"
        else:
            raise AssertionError("an infeasible fleet was split")
        return
    seg = split_min_max(coords[:m], types, vtype)
    work = np.bincount(seg.vehicle, weights=seg.cost, minlength=k)
    assert math.isclose(float(work.max()), want, rel_tol=1e-7, abs_tol=1e-9)
    for veh in range(k):
        assert (seg.vehicle == veh).sum() <= (cap if cap is not None else m)
    assert sorted(np.concatenate([np.arange(a, b) for a, b in zip(seg.a, seg.b,
                                                                  strict=True)])) \
        == list(range(m))


def test_unlimited_type_split_is_linear_in_routes():
    # A closed vehicle without limits from one depot: by the triangle inequality one
    # route is best, and the deque split finds it on a long sequence.
    rng = np.random.default_rng(0)
    xy = rng.random((20_000, 2))
    coords = np.vstack([xy, [[0.5, 0.5]]])
    fleet = Fleet((Vehicle(start=20_000, sorties=3),))
    seg = split_min_total(xy, types_from(coords, fleet, 20_000))
    assert seg.n_routes == 1


@SETTINGS
@given(instances(max_m=9), st.floats(0.0, 4.0), st.sampled_from([1.0, 1.3, 2.0]),
       st.floats(0.3, 1.0))
def test_soft_split_equals_naive(inst, lam, reach, tighten):
    coords, fleet, m = inst
    types = dataclasses.replace(types_from(coords, fleet, m),
                                cap=np.full(len(fleet.vehicles), -1, np.int64))
    # Ranges below what single customers need, so soft routes are needed.
    types = dataclasses.replace(types, maxd=types.maxd * tighten)
    vts = []
    for t, v in enumerate(fleet.vehicles):
        vt = vtype_dict(coords, v)
        if np.isfinite(types.maxd[t]):
            vt["maxd"] = float(types.maxd[t])
        vts.append(vt)
    want = naive.split_soft_naive(coords[:m], vts, lam, reach)
    try:
        seg = split_soft(coords[:m], types, lam, reach)
    except InvalidInputError:
        assert want == math.inf
        return
    got = sum(naive.soft_cost([tuple(p) for p in coords[seg.a[r]:seg.b[r]]],
                              vts[int(seg.rtype[r])], lam) for r in range(seg.n_routes))
    assert math.isclose(got, want, rel_tol=1e-9, abs_tol=1e-9)
    assert seg.a[0] == 0 and seg.b[-1] == m
    assert np.array_equal(seg.a[1:], seg.b[:-1])
    for r in range(seg.n_routes):
        pts = [tuple(p) for p in coords[seg.a[r]:seg.b[r]]]
        vt = vts[int(seg.rtype[r])]
        assert math.isclose(seg.cost[r], naive.route_cost(pts, vt), rel_tol=1e-9)
        if vt["maxd"] is not None:
            assert naive.route_cost(pts, vt) <= vt["maxd"] * reach * (1 + 1e-9)
