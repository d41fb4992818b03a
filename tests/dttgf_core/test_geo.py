"""Geodesic lengths of routes, and a planar plan moved to geodesic metres."""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from pyproj import Geod

from dttgf_core.geo import geodesic_length, geodesic_plan, leg_lengths, project, route_length
from dttgf_core.routing.model import Fleet, Plan, Route, Vehicle

WGS84 = Geod(ellps="WGS84")


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 12), seed=st.integers(0, 10_000), lat0=st.floats(-80, 80),
       lon0=st.floats(-180, 180))
def test_route_lengths_are_sums_of_geodesic_legs(n, seed, lat0, lon0):
    rng = np.random.default_rng(seed)
    lat = np.clip(lat0 + rng.uniform(-0.2, 0.2, n), -90, 90)
    lon = lon0 + rng.uniform(-0.2, 0.2, n)
    rows = rng.permutation(n)
    legs = [WGS84.inv(lon[a], lat[a], lon[b], lat[b])[2] for a, b in pairwise(rows)]
    assert np.allclose(leg_lengths(lat, lon, rows), legs)
    assert route_length(lat, lon, rows, closed=False) == pytest.approx(sum(legs))
    back = WGS84.inv(lon[rows[-1]], lat[rows[-1]], lon[rows[0]], lat[rows[0]])[2]
    want = sum(legs) + back if n > 1 else 0.0
    assert route_length(lat, lon, rows, closed=True) == pytest.approx(want)
    assert geodesic_length(lat, lon, rows) == pytest.approx(want)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(3, 20))
def test_geodesic_plan_moves_lengths_and_durations(seed, n):
    rng = np.random.default_rng(seed)
    lat = 60 + rng.uniform(-0.1, 0.1, n)
    lon = 25 + rng.uniform(-0.1, 0.1, n)
    xy = project(lat, lon)
    rows = np.concatenate([[0], rng.permutation(np.arange(1, n))]).astype(np.int32)
    assume(len(set(map(tuple, xy[rows].round(3)))) == n)
    planar = float(np.hypot(*np.diff(xy[rows], axis=0).T).sum())
    hold = 12.0
    fleet = Fleet(vehicles=(Vehicle(end=None, speed=8.0),))
    plan = Plan(routes=(Route(0, 0, 0, rows, False, planar, planar / 8.0 + hold,
                              open_path=True),), fleet=fleet)
    out = geodesic_plan(plan, lat, lon).routes[0]
    want = route_length(lat, lon, rows, closed=False)
    assert out.length == pytest.approx(want)
    assert out.duration == pytest.approx(want / 8.0 + hold)
    # The local plane is faithful: the two lengths agree to well under a percent.
    assert out.length == pytest.approx(planar, rel=5e-3)


def test_the_service_reads_geography_from_the_library():
    import app.service.geo as service_geo
    import dttgf_core.geo as core_geo

    assert service_geo.project is core_geo.project
    assert service_geo.geodesic_length is core_geo.geodesic_length
