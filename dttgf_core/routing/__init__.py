"""The routing stage: the giant tour split into the routes of a fleet.

Route-first, cluster-second (docs/decisions.md, "Fleets"): the DTTGF pipeline plans one
closed tour over every site; this stage splits it into feasible routes, improves them with
inter-route moves and per-route local search, and returns a :class:`Plan`. Without a
fleet the plan is the tour itself, as one closed route from home, so every caller reads
routes and no code path special-cases "no fleet".
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dttgf_core.callbacks import SearchContext
from dttgf_core.routing.model import (
    OBJECTIVES,
    Fleet,
    Objective,
    Plan,
    Route,
    Vehicle,
    single_vehicle,
)

__all__ = ["OBJECTIVES", "Fleet", "Objective", "Plan", "Route", "RoutingParams", "Vehicle",
           "plan_routes", "routing_share", "single_vehicle"]

# The share of a time limit that the routing stage gets when a fleet may need more than
# the giant tour itself (the rest goes to the giant tour).
ROUTING_SHARE = 0.3


@dataclass(frozen=True)
class RoutingParams:
    """Parameters of the routing stage (filled in with the fleet algorithms)."""


def is_single_tour(fleet: Fleet) -> bool:
    """One vehicle that flies one closed route with no limit: the giant tour is the plan."""
    if fleet.n_vehicles != 1:
        return False
    v = fleet.vehicles[0]
    return v.end == "start" and not v.limited


def routing_share(fleet: Fleet) -> float:
    """The share of the time limit the routing stage gets for ``fleet`` (resolved)."""
    return 0.0 if is_single_tour(fleet) else ROUTING_SHARE


def plan_routes(coords: np.ndarray, tour: np.ndarray, fleet: Fleet | None, home: int,
                ctx: SearchContext, params: RoutingParams, *,
                hold_s: np.ndarray | None = None) -> Plan:
    """Split the giant ``tour`` into the routes of ``fleet``.

    Args:
        coords: float64 (n, 2), input units.
        tour: int32 (n,), the closed giant tour over every row.
        fleet: a fleet resolved by :meth:`Fleet.resolved` (None: one closed route from
            ``home``).
        ctx: the deadline or work budget (``work_s``) of this stage, and the cancel poll.
        hold_s: float64 (n,) loiter seconds per site for durations (None: 0).
    """
    n = coords.shape[0]
    fleet = fleet if fleet is not None else single_vehicle().resolved(n, home)
    if is_single_tour(fleet):
        v = fleet.vehicles[0]
        start = int(v.start if v.start is not None else home)
        at = int(np.flatnonzero(tour == start)[0])
        sites = np.roll(tour, -at).astype(np.int32)
        length = _closed_length(coords, sites)
        duration = None
        if v.speed is not None:
            hold = 0.0 if hold_s is None else float(np.asarray(hold_s)[sites[1:]].sum())
            duration = length / v.speed + hold
        route = Route(vehicle=0, vehicle_type=0, sortie=0, sites=sites, closed=True,
                      length=length, duration=duration)
        return Plan(routes=(route,), fleet=fleet, labels=tuple(fleet.vehicle_labels()))
    from dttgf_core.routing.fleet import plan_fleet

    return plan_fleet(coords, tour, fleet, ctx, params, hold_s=hold_s)


def _closed_length(coords: np.ndarray, sites: np.ndarray) -> float:
    if sites.shape[0] < 2:
        return 0.0
    p = coords[sites]
    d = np.diff(np.vstack([p, p[:1]]), axis=0)
    return float(np.sqrt((d * d).sum(axis=1)).sum())
