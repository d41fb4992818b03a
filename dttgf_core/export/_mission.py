"""One mission per route, as MAVLink mission items: what the QGC ``.plan`` and the
``QGC WPL 110`` writers both encode, so the two files always fly the same mission.

The mission (docs/decisions.md, "Mission files"): take off at the start to the first
waypoint's altitude; one NAV_WAYPOINT per waypoint at its altitude above home
(MAV_FRAME_GLOBAL_RELATIVE_ALT), holding ``hold_s``; then, by how the route ends:
- closed: RETURN_TO_LAUNCH (the autopilot's own return, with its own safe altitude);
- fixed end: a waypoint over the end site, then NAV_LAND there;
- open: nothing: the mission ends at its last waypoint and the autopilot's end-of-mission
  behaviour applies (hover or loiter there), because an open path's last site is a patrol
  point, not a place known to be safe to land.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink import mavutil

from dttgf_core.export._common import RouteView, waypoint_alt
from dttgf_core.io import SiteTable

MAV = mavutil.mavlink


@dataclass(frozen=True)
class Item:
    """One mission item. ``param4`` NaN means "unset" (yaw: keep the heading)."""

    command: int
    frame: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    lat: float = 0.0
    lon: float = 0.0
    alt: float = 0.0

    @property
    def has_position(self) -> bool:
        return self.frame != MAV.MAV_FRAME_MISSION


def mission_items(view: RouteView, sites: SiteTable, default_alt_m: float) -> list[Item]:
    """The items of ``view``'s mission after the home position (geographic sites)."""
    lat, lon = sites.lat, sites.lon
    rel = MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT
    first = [int(w) for w in view.waypoints] or ([view.end] if view.end is not None else [])
    climb = waypoint_alt(sites, first[0], default_alt_m) if first else default_alt_m
    s = view.start
    items = [Item(MAV.MAV_CMD_NAV_TAKEOFF, rel, param4=math.nan, lat=float(lat[s]),
                  lon=float(lon[s]), alt=climb)]
    for w in view.waypoints:
        w = int(w)
        items.append(Item(MAV.MAV_CMD_NAV_WAYPOINT, rel, param1=sites.hold(w), param4=math.nan,
                          lat=float(lat[w]), lon=float(lon[w]),
                          alt=waypoint_alt(sites, w, default_alt_m)))
    if view.end_kind == "closed":
        items.append(Item(MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV.MAV_FRAME_MISSION))
    elif view.end is not None:
        e = view.end
        items.append(Item(MAV.MAV_CMD_NAV_WAYPOINT, rel, param4=math.nan, lat=float(lat[e]),
                          lon=float(lon[e]), alt=waypoint_alt(sites, e, default_alt_m)))
        items.append(Item(MAV.MAV_CMD_NAV_LAND, rel, param4=math.nan, lat=float(lat[e]),
                          lon=float(lon[e]), alt=0.0))
    return items
