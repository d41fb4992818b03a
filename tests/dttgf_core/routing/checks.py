"""Shared checks of routing results for the routing tests."""

from __future__ import annotations

import math

import numpy as np

from dttgf_core.routing import Fleet, Plan, is_single_tour
from dttgf_core.routing.split import CLOSED, FIXED, OPEN, TypeArrays
from tests import naive


def end_kind(v) -> int:
    if v.end == "start" or v.end == v.start:
        return CLOSED
    return OPEN if v.end is None else FIXED


def depots(fleet: Fleet) -> set[int]:
    out = {v.start for v in fleet.vehicles if v.start is not None}
    out |= {v.end for v in fleet.vehicles if isinstance(v.end, int)}
    return out


def vtype_dict(coords: np.ndarray, v) -> dict:
    """A resolved Vehicle as a tests/naive.py vehicle type."""
    kind = end_kind(v)
    end = "start" if kind == CLOSED else (None if kind == OPEN else tuple(coords[v.end]))
    return {"start": tuple(coords[v.start]), "end": end, "maxd": v.max_distance,
            "maxs": v.max_sites}


def assert_valid_plan(coords: np.ndarray, fleet: Fleet, plan: Plan) -> None:
    """Every customer exactly once, depots right, limits kept, lengths and sorties right."""
    n = coords.shape[0]
    dep = depots(fleet)
    seen: list[int] = []
    vtype_of = fleet.vehicle_type_of()
    sorties: dict[int, int] = {}
    for r in plan.routes:
        v = fleet.vehicles[r.vehicle_type]
        assert vtype_of[r.vehicle] == r.vehicle_type
        assert r.sites.dtype == np.int32
        assert int(r.sites[0]) == v.start
        kind = end_kind(v)
        assert r.closed == (kind == CLOSED)
        assert r.open_path == (kind == OPEN)
        if kind == FIXED:
            assert int(r.sites[-1]) == v.end
        wp = [int(x) for x in r.waypoints]
        # The single tour is reported as it is, even over the home alone.
        assert wp or is_single_tour(fleet), "a route without waypoints is not reported"
        assert not (set(wp) & dep)
        seen += wp
        if v.max_sites is not None:
            assert len(wp) <= v.max_sites
        pts = [tuple(coords[x]) for x in wp]
        length = naive.route_cost(pts, vtype_dict(coords, v))
        assert math.isclose(r.length, length, rel_tol=1e-9, abs_tol=1e-9)
        if v.max_distance is not None:
            assert r.length <= v.max_distance * (1 + 1e-9)
        assert r.sortie == sorties.get(r.vehicle, 0)
        sorties[r.vehicle] = r.sortie + 1
        cap = v.sortie_cap
        if cap is not None:
            assert r.sortie < cap
    customers = sorted(set(range(n)) - dep)
    assert sorted(seen) == customers
    vehicles = [r.vehicle for r in plan.routes]
    assert vehicles == sorted(vehicles)


def types_from(coords: np.ndarray, fleet: Fleet, m: int) -> TypeArrays:
    from dttgf_core.routing.fleet import type_arrays

    return type_arrays(coords, fleet, m)
