"""CSV: one row per point flown, per route."""

from __future__ import annotations

import csv
import io

import numpy as np

from dttgf_core.export._common import RouteView, waypoint_alt
from dttgf_core.geo import leg_lengths
from dttgf_core.io import SiteTable

COLUMNS_GEO = ("route", "vehicle", "sortie", "order", "role", "id", "row", "lat", "lon",
               "alt_m", "hold_s", "leg_m", "cum_m")
COLUMNS_PLANAR = (*COLUMNS_GEO[:7], "x", "y", *COLUMNS_GEO[9:])


def _cell(v: float | None) -> str:
    return "" if v is None else repr(float(v))


def write_csv(views: list[RouteView], sites: SiteTable, default_alt_m: float) -> bytes:
    """The rows of every route of ``views``, UTF-8 with a header.

    A route's rows are its start (order 0), waypoints, a fixed end, and for a closed
    route the start again (role ``end``), so the last ``cum_m`` is the route's length.
    ``leg_m`` is the distance from the previous row: geodesic metres for geographic
    sites, input units for planar ones. ``alt_m`` and ``hold_s`` are as in the GeoJSON
    export: a waypoint's flight altitude and hold; a depot's own ``alt_m``, no hold.
    """
    geo = sites.kind == "geo"
    buf = io.StringIO()
    # The csv module's CRLF rows are RFC 4180's, the text/csv media type's own.
    w = csv.writer(buf)
    w.writerow(COLUMNS_GEO if geo else COLUMNS_PLANAR)
    for v in views:
        flown = v.flown()
        path = np.asarray([row for row, _ in flown], dtype=np.int64)
        if geo:
            legs = leg_lengths(sites.lat, sites.lon, path)
        else:
            legs = np.hypot(*np.diff(sites.coords[path], axis=0).T)
        legs = np.concatenate([[0.0], legs])
        cum = np.cumsum(legs)
        for order, (row, role) in enumerate(flown):
            wp = role == "waypoint"
            alt = waypoint_alt(sites, row, default_alt_m) if wp else sites.altitude(row)
            w.writerow([v.index, v.vehicle, v.sortie, order, role,
                        "" if sites.ids is None else sites.ids[row], row,
                        repr(float(sites.coords[row, 0])), repr(float(sites.coords[row, 1])),
                        _cell(alt), _cell(sites.hold(row) if wp else None),
                        repr(float(legs[order])), repr(float(cum[order]))])
    return buf.getvalue().encode("utf-8")
