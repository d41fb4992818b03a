"""Warnings about sites that look wrong: swapped lat/lon and far outliers."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from pyproj import Geod

from dttgf_core.checks import MORE, OUTLIER, SWAPPED, site_warnings

WGS84 = Geod(ellps="WGS84")
M_PER_DEG = 111_195.0


def _cluster(lat0: float, lon0: float, offsets: list[tuple[float, float]]) -> np.ndarray:
    """Sites ``offsets`` (east, north metres) from (lat0, lon0), longitudes wrapped."""
    east = np.array([e for e, _ in offsets])
    north = np.array([n for _, n in offsets])
    lat = lat0 + north / M_PER_DEG
    lon = lon0 + east / (M_PER_DEG * np.cos(np.radians(lat0)))
    return np.column_stack([lat, (lon + 180.0) % 360.0 - 180.0])


def _diameter_m(pts: np.ndarray) -> float:
    i, j = np.triu_indices(len(pts), 1)
    if i.size == 0:
        return 0.0
    _, _, d = WGS84.inv(pts[i, 1], pts[i, 0], pts[j, 1], pts[j, 0])
    return float(np.max(d))


offsets = st.lists(st.tuples(st.floats(-2000, 2000), st.floats(-2000, 2000)),
                   min_size=1, max_size=60)


@settings(max_examples=80, deadline=None)
@given(lat0=st.floats(-80, 80), lon0=st.floats(-180, 180), offs=offsets)
def test_no_warning_on_a_compact_cluster(lat0, lon0, offs):
    pts = _cluster(lat0, lon0, offs)
    # Compact: no two sites more than 5 km apart, anywhere on the globe (the
    # antimeridian included), however they bunch up.
    assume(_diameter_m(pts) <= 5000)
    assert site_warnings(pts, geographic=True) == []


@settings(max_examples=50, deadline=None)
@given(offs=offsets, x0=st.floats(-1e6, 1e6), y0=st.floats(-1e6, 1e6))
def test_no_warning_on_a_compact_planar_cluster(offs, x0, y0):
    pts = np.array([(x0 + e, y0 + n) for e, n in offs])
    d = np.hypot(*(pts[:, None, :] - pts[None, :, :]).transpose(2, 0, 1))
    assume(d.max() <= 5000)
    assert site_warnings(pts, geographic=False) == []


@settings(max_examples=60, deadline=None)
@given(lat0=st.floats(-80, 80), lon0=st.floats(-89, 89),
       offs=st.lists(st.tuples(st.floats(-500, 500), st.floats(-500, 500)), min_size=3,
                     max_size=40),
       data=st.data())
def test_one_swapped_site_in_a_cluster_is_named(lat0, lon0, offs, data):
    pts = _cluster(lat0, lon0, offs)
    # Far enough once swapped to be a mistake, not a neighbour.
    _, _, gap = WGS84.inv(lon0, lat0, lat0, lon0)
    assume(gap > 100_000)
    row = data.draw(st.integers(0, len(pts) - 1))
    pts[row] = pts[row][::-1].copy()
    ws = site_warnings(pts, geographic=True)
    assert [(w.code, w.row) for w in ws] == [(SWAPPED, row)]


STOCKHOLM = _cluster(59.33, 18.06, [(float(e), float(n)) for e, n in
                                     np.random.default_rng(1).normal(0, 2000, (40, 2))])


def _with(pts: np.ndarray, **rows: tuple[float, float]) -> np.ndarray:
    out = pts.copy()
    for key, value in rows.items():
        out[int(key[1:])] = value
    return out


@pytest.mark.parametrize(("pts", "geographic", "expected"), [
    # The case: one site's lat and lon the wrong way round.
    (_with(STOCKHOLM, r7=(18.07, 59.34)), True, [(SWAPPED, 7)]),
    # A typo in the degrees of a latitude (59 -> 69): far, and no swap explains it.
    (_with(STOCKHOLM, r3=(69.33, 18.06)), True, [(OUTLIER, 3)]),
    # A longitude over 90 cannot be a latitude: far, but not swapped.
    (_with(STOCKHOLM, r0=(-33.9, 151.2)), True, [(OUTLIER, 0)]),
    (_with(STOCKHOLM, r2=(18.07, 59.34), r5=(59.33, 1.806)), True,
     [(SWAPPED, 2), (OUTLIER, 5)]),
    # Southern and western hemispheres: Buenos Aires, one site swapped.
    (_with(_cluster(-34.6, -58.4, [(i * 300.0, (i % 5) * 400.0) for i in range(12)]),
           r11=(-58.4, -34.6)), True, [(SWAPPED, 11)]),
    # Across the antimeridian (Fiji): one set, not two halves of the globe.
    (_cluster(-17.0, 179.99, [(i * 250.0, (i % 3) * 300.0) for i in range(-10, 10)]), True,
     []),
    # Two cities, a third of the sites in the second: spread out, not wrong.
    (np.vstack([STOCKHOLM[:26], _cluster(57.7, 11.97, [(i * 100.0, 0.0) for i in range(13)])]),
     True, []),
    # Planar metres: a site 50 km off a 1 km square.
    (_with(np.array([(i % 7 * 150.0, i // 7 * 150.0) for i in range(35)]), r9=(50_000.0, 0.0)),
     False, [(OUTLIER, 9)]),
    # Every site but one on the same spot: the median distance is 0, the bound 10 km.
    (np.array([(0.0, 0.0)] * 5 + [(9_000.0, 0.0)]), False, []),
    (np.array([(0.0, 0.0)] * 5 + [(11_000.0, 0.0)]), False, [(OUTLIER, 5)]),
    # Two sites have no median centre to speak of.
    (np.array([(59.33, 18.06), (18.06, 59.33)]), True, []),
])
def test_constructed_cases(pts, geographic, expected):
    ws = site_warnings(pts, geographic=geographic)
    assert [(w.code, w.row) for w in ws] == expected


def test_details_name_the_site_and_give_the_numbers():
    pts = _with(STOCKHOLM, r7=(18.07, 59.34), r3=(69.33, 18.06))
    ids = [f"tower-{i}" for i in range(len(pts))]
    outlier, swapped = site_warnings(pts, geographic=True, ids=ids)
    assert swapped.detail.startswith("sites[7] (id 'tower-7') at lat 18.07, lon 59.34 is ")
    assert "with lat and lon swapped it would be" in swapped.detail
    assert "km from the sites' median centre" in swapped.detail
    assert outlier.detail.startswith("sites[3] (id 'tower-3') at lat 69.33, lon 18.06 is 1,1")
    assert "times their median distance" in outlier.detail


def test_many_flagged_sites_are_listed_up_to_a_limit():
    pts = STOCKHOLM.copy()
    pts[:6] = pts[:6, ::-1]
    ws = site_warnings(pts, geographic=True, max_listed=4)
    assert [(w.code, w.row) for w in ws] == [(SWAPPED, 0), (SWAPPED, 1), (SWAPPED, 2),
                                            (SWAPPED, 3), (MORE, None)]
    assert ws[-1].detail.startswith("2 more sites look wrong (2 lat_lon_swapped, 0 far_")
