"""Geographic sites: a local metric plane for solving, geodesic lengths for reporting.

The solver works in a plane; a patrol area is small enough that an azimuthal
equidistant projection around its centre is a faithful plane, and every length a
user reads is measured again on the WGS84 ellipsoid (pyproj's ``Geod``), so the
projection's distortion never reaches a report.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from pyproj import CRS, Geod, Transformer

from dttgf_core.routing.model import Plan, Route

GEOD = Geod(ellps="WGS84")


def project(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    """Azimuthal equidistant projection centred on the sites. Returns float64 (n, 2) metres.

    The centre is the mean latitude and the circular mean longitude, so sets
    that straddle the antimeridian stay compact. Distances from the centre are
    exact and the distortion over a patrol area of tens of km is far below the
    tour's sensitivity; lengths are reported geodesically anyway.
    """
    lat0 = float(np.mean(lat))
    lon_rad = np.radians(lon)
    lon0 = float(np.degrees(np.arctan2(np.sin(lon_rad).mean(), np.cos(lon_rad).mean())))
    crs = CRS.from_proj4(f"+proj=aeqd +lat_0={lat0} +lon_0={lon0} +datum=WGS84 +units=m")
    tr = Transformer.from_crs("EPSG:4326", crs, always_xy=True)
    x, y = tr.transform(lon, lat)
    return np.column_stack([x, y]).astype(np.float64)


def leg_lengths(lat: np.ndarray, lon: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Geodesic metres of each leg of ``path`` (int (m,) site rows): float64 (max(m-1, 0),)."""
    path = np.asarray(path, dtype=np.int64)
    if path.shape[0] < 2:
        return np.zeros(0)
    a, b = path[:-1], path[1:]
    _, _, dist = GEOD.inv(lon[a], lat[a], lon[b], lat[b])
    return np.asarray(dist, dtype=np.float64).reshape(-1)


def route_length(lat: np.ndarray, lon: np.ndarray, sites: np.ndarray, *,
                 closed: bool) -> float:
    """Geodesic metres along ``sites`` (int (m,) rows), back to the first when ``closed``."""
    sites = np.asarray(sites, dtype=np.int64)
    if sites.shape[0] < 2:
        return 0.0
    path = np.concatenate([sites, sites[:1]]) if closed else sites
    return float(leg_lengths(lat, lon, path).sum())


def geodesic_length(lat: np.ndarray, lon: np.ndarray, tour: np.ndarray) -> float:
    """Closed-tour length in metres on the WGS84 ellipsoid. tour int (n,)."""
    return route_length(lat, lon, tour, closed=True)


def geodesic_plan(plan: Plan, lat: np.ndarray, lon: np.ndarray) -> Plan:
    """``plan`` (solved on :func:`project`'s plane) with every route's length in geodesic
    metres, and its duration moved by the same length at the vehicle's speed.

    ``lat``/``lon`` float64 (n,) are the degrees of the rows the plan's routes index.
    """
    routes: list[Route] = []
    for r in plan.routes:
        length = route_length(lat, lon, r.sites, closed=r.closed)
        duration = r.duration
        if duration is not None:
            speed = plan.fleet.vehicles[r.vehicle_type].speed
            if speed is not None:
                # The hold times in the duration do not depend on the metric.
                duration = duration + (length - r.length) / speed
        routes.append(replace(r, length=length, duration=duration))
    return replace(plan, routes=tuple(routes))
