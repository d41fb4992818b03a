"""Cheap checks of a site set for inputs that look wrong, though they are valid.

One site with its lat and lon swapped is a valid site thousands of kilometres away:
the planner flies there and back without a word. :func:`site_warnings` flags such
sites, in O(n) (medians and distances, numpy), by a robust rule:

- the **centre** is the median latitude and the median longitude (taken around the
  sites' circular mean longitude, so a set across the antimeridian stays one set), or
  the median x and y of planar sites; a few wrong sites cannot move it far;
- a site is **far** when its distance from the centre exceeds both
  :data:`FAR_FACTOR` times the median distance of all sites and :data:`FAR_MIN_M`;
- a far geographic site whose lat and lon, swapped, would put it within that bound is
  reported as ``lat_lon_swapped``; any other far site as ``far_outlier``, unless more
  than :data:`MAX_OUTLIER_SHARE` of the sites are far: then the set is spread out (two
  cities, a region) rather than wrong in a few rows, and no outlier is named.

Fewer than :data:`MIN_SITES` sites have no median to speak of: no warnings. The
distances are great-circle (a sphere): a warning needs no ellipsoid (docs/decisions.md §20).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

# A far site is this many times the median distance from the centre...
FAR_FACTOR = 10.0
# ... and this many metres at least (a compact set whose sites all sit on one spot
# has a median distance of 0).
FAR_MIN_M = 10_000.0
# More far sites than this share (at least one is always allowed): no outliers named.
MAX_OUTLIER_SHARE = 0.1
MIN_SITES = 3
# At most this many sites are named; a last warning counts the rest.
MAX_LISTED = 100
EARTH_RADIUS_M = 6_371_008.8

SWAPPED = "lat_lon_swapped"
OUTLIER = "far_outlier"
MORE = "more_warnings"


@dataclass(frozen=True)
class SiteWarning:
    """One site that looks wrong (``row``: its 0-based row), or, with ``row`` None, the
    count of those not listed (``code`` :data:`MORE`)."""

    code: str
    row: int | None
    detail: str


def _haversine(lat0: float, lon0: float, lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    p0, p = np.radians(lat0), np.radians(lat)
    dp = p - p0
    dl = np.radians(lon - lon0)
    a = np.sin(dp / 2) ** 2 + np.cos(p0) * np.cos(p) * np.sin(dl / 2) ** 2
    return 2 * EARTH_RADIUS_M * np.arcsin(np.sqrt(np.clip(a, 0.0, 1.0)))


def _geo_centre(lat: np.ndarray, lon: np.ndarray) -> tuple[float, float]:
    rad = np.radians(lon)
    mean = float(np.degrees(np.arctan2(np.sin(rad).mean(), np.cos(rad).mean())))
    wrapped = (lon - mean + 180.0) % 360.0 - 180.0
    lon0 = (float(np.median(wrapped)) + mean + 180.0) % 360.0 - 180.0
    return float(np.median(lat)), lon0


def _metres(d: float) -> str:
    return f"{d / 1000:,.1f} km" if d >= 1000 else f"{d:,.0f} m"


def _name(row: int, ids: Sequence[object] | None) -> str:
    return f"sites[{row}] (id {ids[row]!r})" if ids is not None else f"sites[{row}]"


def site_warnings(coords: np.ndarray, *, geographic: bool,
                  ids: Sequence[object] | None = None,
                  max_listed: int = MAX_LISTED) -> list[SiteWarning]:
    """The sites of ``coords`` (float (n, 2): lat, lon degrees when ``geographic``, else
    x, y metres) that look swapped or far off, in row order (module docstring);
    ``ids`` (the sites' ids, by row) name them in the details. At most ``max_listed``
    sites, then one :data:`MORE` warning."""
    pts = np.asarray(coords, dtype=np.float64)
    n = pts.shape[0]
    if n < MIN_SITES:
        return []
    a, b = pts[:, 0], pts[:, 1]
    if geographic:
        c0, c1 = _geo_centre(a, b)
        dist = _haversine(c0, c1, a, b)
    else:
        c0, c1 = float(np.median(a)), float(np.median(b))
        dist = np.hypot(a - c0, b - c1)
    median = float(np.median(dist))
    bound = max(FAR_FACTOR * median, FAR_MIN_M)
    far = np.flatnonzero(dist > bound)
    if far.size == 0:
        return []
    swapped = np.zeros(far.size, dtype=bool)
    dist_sw = np.full(far.size, np.inf)
    if geographic:
        # Swapped: its lon read as a latitude (which must be one) and its lat as a longitude.
        ok = np.abs(b[far]) <= 90.0
        dist_sw[ok] = _haversine(c0, c1, b[far][ok], a[far][ok])
        swapped = dist_sw <= bound
    name_outliers = int((~swapped).sum()) <= max(1, int(MAX_OUTLIER_SHARE * n))
    spread = f"the median distance of the {n} sites from it is {_metres(median)}"
    out: list[SiteWarning] = []
    for k, row in enumerate(far.tolist()):
        d = float(dist[row])
        where = (f"at lat {a[row]:.6g}, lon {b[row]:.6g}" if geographic
                 else f"at x {a[row]:.6g}, y {b[row]:.6g}")
        if swapped[k]:
            out.append(SiteWarning(SWAPPED, row, (
                f"{_name(row, ids)} {where} is {_metres(d)} from the sites' median centre "
                f"({spread}); with lat and lon swapped it would be "
                f"{_metres(float(dist_sw[k]))} from it: are they the wrong way round?")))
        elif name_outliers:
            out.append(SiteWarning(OUTLIER, row, (
                f"{_name(row, ids)} {where} is {_metres(d)} from the sites' median centre, "
                f"{d / median:,.0f} times their median distance ({_metres(median)})"
                if median > 0 else
                f"{_name(row, ids)} {where} is {_metres(d)} from the sites' median centre, "
                f"where most of the {n} sites are")))
    if len(out) > max_listed:
        rest = out[max_listed:]
        counts = {code: sum(w.code == code for w in rest) for code in (SWAPPED, OUTLIER)}
        more = SiteWarning(MORE, None, (
            f"{len(rest)} more sites look wrong ({counts[SWAPPED]} {SWAPPED}, "
            f"{counts[OUTLIER]} {OUTLIER}); only the first {max_listed} are listed"))
        out = [*out[:max_listed], more]
    return out
