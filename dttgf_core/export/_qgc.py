"""QGroundControl ``.plan`` files (the JSON plan format QGC documents, plan version 1,
mission version 2): one route's mission, no geofence, no rally points."""

from __future__ import annotations

import json
import math
from typing import Any

from dttgf_core.export._common import RouteView
from dttgf_core.export._mission import MAV, Item, mission_items
from dttgf_core.io import SiteTable

# ArduPilot: the items follow its conventions (hold in param1 of NAV_WAYPOINT, a
# RETURN_TO_LAUNCH item, the home item 0 of the companion WPL file); PX4 reads them the
# same, and QGC loads a plan of another firmware type into a connected vehicle.
FIRMWARE_TYPE = MAV.MAV_AUTOPILOT_ARDUPILOTMEGA
VEHICLE_TYPE = MAV.MAV_TYPE_QUADROTOR
# QGC's own defaults, used when the vehicle type has no speed.
CRUISE_SPEED = 15.0
HOVER_SPEED = 5.0
# QGC's AltitudeMode "relative to launch" (MAV_FRAME_GLOBAL_RELATIVE_ALT).
ALT_MODE_RELATIVE = 1


def _param(v: float) -> float | None:
    # QGC writes an unset parameter (NaN) as null: JSON has no NaN.
    return None if math.isnan(v) else float(v)


def _item(it: Item, jump: int) -> dict[str, Any]:
    out: dict[str, Any] = {}
    if it.has_position:
        out |= {"AMSLAltAboveTerrain": None, "Altitude": float(it.alt),
                "AltitudeMode": ALT_MODE_RELATIVE}
    return out | {
        "autoContinue": True, "command": int(it.command), "doJumpId": jump,
        "frame": int(it.frame),
        "params": [_param(it.param1), _param(it.param2), _param(it.param3), _param(it.param4),
                   float(it.lat), float(it.lon), float(it.alt)],
        "type": "SimpleItem"}


def write_plan(view: RouteView, sites: SiteTable, default_alt_m: float) -> bytes:
    """The ``.plan`` JSON of one route (geographic sites), UTF-8."""
    items = mission_items(view, sites, default_alt_m)
    speed = float(view.speed) if view.speed is not None else None
    s = view.start
    doc = {
        "fileType": "Plan",
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "groundStation": "QGroundControl",
        "mission": {
            "cruiseSpeed": speed if speed is not None else CRUISE_SPEED,
            "firmwareType": int(FIRMWARE_TYPE),
            "globalPlanAltitudeMode": ALT_MODE_RELATIVE,
            "hoverSpeed": speed if speed is not None else HOVER_SPEED,
            "items": [_item(it, k + 1) for k, it in enumerate(items)],
            # [lat, lon, AMSL alt]: the launch point's sea-level altitude is not known
            # here; the items are relative to launch, so 0 only moves QGC's terrain view.
            "plannedHomePosition": [float(sites.lat[s]), float(sites.lon[s]), 0.0],
            "vehicleType": int(VEHICLE_TYPE),
            "version": 2,
        },
        "rallyPoints": {"points": [], "version": 2},
        "version": 1,
    }
    return (json.dumps(doc, indent=4, allow_nan=False) + "\n").encode("utf-8")
