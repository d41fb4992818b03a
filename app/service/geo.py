"""Geographic sites: a local metric plane for solving, geodesic lengths for reporting."""

from __future__ import annotations

import numpy as np
from pyproj import CRS, Geod, Transformer

_GEOD = Geod(ellps="WGS84")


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


def geodesic_length(lat: np.ndarray, lon: np.ndarray, tour: np.ndarray) -> float:
    """Closed-tour length in metres on the WGS84 ellipsoid. tour int (n,)."""
    if tour.shape[0] < 2:
        return 0.0
    t = np.concatenate([tour, tour[:1]])
    return float(_GEOD.line_length(lon[t], lat[t]))
