"""MAVLink waypoint lists (``QGC WPL 110``), written by pymavlink's ``MAVWPLoader``."""

from __future__ import annotations

import math
import os
import tempfile

from pymavlink import mavutil, mavwp

from dttgf_core.export._common import RouteView
from dttgf_core.export._mission import MAV, Item, mission_items
from dttgf_core.io import SiteTable


def _message(it: Item, *, current: int = 0) -> object:
    # Mission Planner's convention for an unset yaw in a text file is 0, and ArduPilot
    # ignores NAV_WAYPOINT's yaw; "nan" is not a number every reader parses.
    p4 = 0.0 if math.isnan(it.param4) else it.param4
    args: list[object] = [0, 0, 0, it.frame, it.command, current, 1, it.param1, it.param2,
                          it.param3, p4, it.lat, it.lon, it.alt]
    if mavutil.mavlink20():
        args.append(MAV.MAV_MISSION_TYPE_MISSION)
    return MAV.MAVLink_mission_item_message(*args)


def write_wpl(view: RouteView, sites: SiteTable, default_alt_m: float) -> bytes:
    """The ``QGC WPL 110`` text of one route (geographic sites).

    Item 0 is the home (the route's start; ``current`` 1 by convention, frame
    MAV_FRAME_GLOBAL with altitude 0: the autopilot replaces it by its real home on
    upload), then the mission of :func:`~dttgf_core.export._mission.mission_items`.
    """
    s = view.start
    loader = mavwp.MAVWPLoader()
    loader.add(_message(Item(MAV.MAV_CMD_NAV_WAYPOINT, MAV.MAV_FRAME_GLOBAL,
                             lat=float(sites.lat[s]), lon=float(sites.lon[s])), current=1))
    for it in mission_items(view, sites, default_alt_m):
        loader.add(_message(it))
    # MAVWPLoader writes only to a path.
    fd, path = tempfile.mkstemp(suffix=".waypoints")
    os.close(fd)
    try:
        loader.save(path)
        with open(path, "rb") as fh:
            return fh.read()
    finally:
        os.unlink(path)
