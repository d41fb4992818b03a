"""GeoJSON (RFC 7946): one LineString per route, one Point per site of each route."""

from __future__ import annotations

from typing import Any

import geojson

from dttgf_core.export._common import RouteView, waypoint_alt
from dttgf_core.io import SiteTable

# Decimal places of a position: 1e-9 degrees is under a millimetre (the package's own
# default, 6, rounds to about 0.1 m).
PRECISION = 9


def write_geojson(views: list[RouteView], sites: SiteTable, default_alt_m: float) -> bytes:
    """A FeatureCollection of the routes of ``views`` (geographic sites), UTF-8.

    Route features: LineString through the points flown in order ([lon, lat]; a closed
    route ends at its start again), properties ``kind`` "route", ``route``, ``vehicle``,
    ``sortie``, ``end`` ("start", the end site's id, or null when open), ``length_m``,
    ``duration_s``, ``n_sites`` (waypoints). Site features: Point, properties ``kind``
    "site", ``id`` (null without ids), ``row``, ``route``, ``vehicle``, ``sortie``,
    ``order`` (0 = the start), ``role`` ("start", "waypoint", "end"), ``alt_m`` (the
    flight altitude of a waypoint; a depot's own ``alt_m`` or null) and ``hold_s``
    (a waypoint's hold, 0 when unset; null for a depot).
    """
    lat, lon = sites.lat, sites.lon
    feats: list[geojson.Feature] = []
    for v in views:
        line = [(float(lon[row]), float(lat[row])) for row, _ in v.flown()]
        if len(line) < 2:
            # An open route with no waypoint is a point; a LineString needs two positions.
            line = line * 2
        props: dict[str, Any] = {
            "kind": "route", "route": v.index, "vehicle": v.vehicle, "sortie": v.sortie,
            "end": v.end_ref(sites), "length_m": float(v.route.length),
            "duration_s": None if v.route.duration is None else float(v.route.duration),
            "n_sites": int(v.waypoints.shape[0])}
        feats.append(geojson.Feature(geometry=geojson.LineString(line, precision=PRECISION),
                                     properties=props))
    for v in views:
        for order, (row, role) in enumerate(v.stops()):
            wp = role == "waypoint"
            props = {
                "kind": "site", "id": None if sites.ids is None else sites.ids[row],
                "row": row, "route": v.index, "vehicle": v.vehicle, "sortie": v.sortie,
                "order": order, "role": role,
                "alt_m": waypoint_alt(sites, row, default_alt_m) if wp else sites.altitude(row),
                "hold_s": sites.hold(row) if wp else None}
            point = geojson.Point((float(lon[row]), float(lat[row])), precision=PRECISION)
            feats.append(geojson.Feature(geometry=point, properties=props))
    text: str = geojson.dumps(geojson.FeatureCollection(feats), allow_nan=False)
    return (text + "\n").encode("utf-8")
