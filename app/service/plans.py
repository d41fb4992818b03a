"""Fleets, routes and exports in the service: the one place that turns a job's stored
specs into a :class:`~dttgf_core.routing.Fleet`, a solved :class:`~dttgf_core.routing.Plan`
into the result's routes, and a stored result back into a Plan for the exporters.

Workers call :func:`job_fleet`, :func:`route_results` and :func:`input_warnings`; the API
(REST and gRPC) calls :func:`job_fleet` (submit-time checks) and :func:`plan_for_export` /
:func:`site_table`.
Nothing here imports numba or scipy: pyproj and the exporters are imported when used.

Lengths: geographic sites are planned on an azimuthal equidistant plane centred on them
(:func:`dttgf_core.geo.project`). Its scale factor is exactly 1 along radials from the
centre and above 1 across them, so every planar distance is at least the geodesic one: a
route within ``max_distance_m`` on the plane is within it on the ellipsoid too, and the
result reports the geodesic lengths (never longer than the planar ones the ranges were
checked on, up to rounding).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from app.service.schemas import InputWarning, RouteResult, SiteId, Totals
from dttgf_core.checks import site_warnings
from dttgf_core.errors import InvalidInputError
from dttgf_core.routing.model import Fleet, Plan, Route, single_vehicle
from dttgf_core.routing.spec import fleet_from_spec

if TYPE_CHECKING:
    from dttgf_core.export import SiteTable

_SITE_FIELD = re.compile(r"^sites\[(\d+)\]")


def job_fleet(params: dict[str, Any], ids: Sequence[SiteId] | None, n: int) -> Fleet | None:
    """The fleet of a job (None: the request had no vehicles), resolved against its ``n``
    sites and home. Raises InvalidInputError naming ``vehicles[k].<field>``."""
    specs = params.get("vehicles")
    if not specs:
        return None
    fleet = fleet_from_spec(specs, params.get("objective", "min_total"), ids=ids, n=n)
    return fleet.resolved(n, int(params["home"]))


def depots(fleet: Fleet) -> set[int]:
    """The rows that are some vehicle's start or end (resolved fleet): never waypoints."""
    out: set[int] = set()
    for v in fleet.vehicles:
        for row in (v.start, v.end):
            if isinstance(row, int) and not isinstance(row, bool):
                out.add(int(row))
    return out


def name_site(exc: InvalidInputError, ids: Sequence[SiteId] | None) -> InvalidInputError:
    """``exc`` with the site it names by row (field ``sites[ROW]``) named by its id too,
    so that a client reads the id it sent. Other errors come back unchanged."""
    m = _SITE_FIELD.match(exc.field)
    if m is None or ids is None:
        return exc
    row = int(m.group(1))
    if not 0 <= row < len(ids):
        return exc
    said = re.compile(rf"\bsite {row}\b")
    if said.search(exc.message):  # the library's "site 17 is ..." -> "site 'north' is ..."
        return InvalidInputError(exc.field, said.sub(f"site {ids[row]!r}", exc.message, 1))
    return InvalidInputError(exc.field, f"site {ids[row]!r}: {exc.message}")


def site_label(ids: Sequence[SiteId] | None, rows: Sequence[int]) -> list[SiteId]:
    return [ids[i] for i in rows] if ids is not None else [int(i) for i in rows]


def check_cover(plan: Plan, n: int) -> None:
    """Every site is a depot (a start or end) or the waypoint of exactly one route: a
    plan that drops or repeats a site is never delivered (RuntimeError)."""
    dep = depots(plan.fleet)
    seen = np.zeros(n, dtype=np.int64)
    for r in plan.routes:
        dep.add(int(r.sites[0]))
        np.add.at(seen, np.asarray(r.waypoints, dtype=np.int64), 1)
    extra = np.zeros(n, dtype=bool)
    extra[sorted(dep)] = True
    bad = np.flatnonzero(np.where(extra, seen > 1, seen != 1))
    if bad.size:
        row = int(bad[0])
        raise RuntimeError(f"the plan visits site row {row} {int(seen[row])} times "
                           f"({bad.size} sites wrong); not delivered")


def route_results(plan: Plan, raw: np.ndarray, is_geo: bool,
                  ids: Sequence[SiteId] | None) -> tuple[list[RouteResult], Totals]:
    """The result's routes and totals for ``plan``.

    ``raw`` is the stored coordinates: (lat, lon) degrees when ``is_geo`` (lengths become
    geodesic metres, durations move with them: :func:`dttgf_core.geo.geodesic_plan`),
    else planar metres (the plan's own lengths).
    """
    if is_geo:
        from dttgf_core.geo import geodesic_plan

        plan = geodesic_plan(plan, raw[:, 0], raw[:, 1])
    out: list[RouteResult] = []
    for r in plan.routes:
        sites = np.asarray(r.sites, dtype=np.int64)
        out.append(RouteResult(
            vehicle=plan.label(r), vehicle_type=int(r.vehicle_type), sortie=int(r.sortie),
            sites=site_label(ids, sites.tolist()), site_indices=sites.tolist(),
            coordinates=raw[sites].tolist(), length_m=float(r.length),
            duration_s=None if r.duration is None else float(r.duration),
            closed=bool(r.closed), open_path=bool(r.open_path)))
    return out, totals(out)


def totals(routes: Sequence[RouteResult]) -> Totals:
    per_vehicle: dict[str, float] = {}
    for r in routes:
        per_vehicle[r.vehicle] = per_vehicle.get(r.vehicle, 0.0) + r.length_m
    return Totals(length_m=float(sum(r.length_m for r in routes)),
                  max_route_m=max((r.length_m for r in routes), default=0.0),
                  max_vehicle_m=max(per_vehicle.values(), default=0.0),
                  n_routes=len(routes), n_vehicles_used=len(per_vehicle))


def plan_for_export(routes: Sequence[RouteResult], fleet: Fleet | None, *,
                    tour: Sequence[int] = (), tour_length: float = 0.0) -> Plan:
    """A stored result's routes as a :class:`Plan` (lengths as stored: geodesic metres
    for lat/lon sites). A result stored before routes existed is its tour, as one
    closed route."""
    fleet = fleet or single_vehicle()
    labels = fleet.vehicle_labels()
    out = []
    for r in routes:
        if r.vehicle not in labels:
            raise InvalidInputError("route", f"vehicle {r.vehicle!r} is not in the job's fleet")
        out.append(Route(vehicle=labels.index(r.vehicle), vehicle_type=r.vehicle_type,
                         sortie=r.sortie, sites=np.asarray(r.site_indices, dtype=np.int32),
                         closed=r.closed, length=r.length_m, duration=r.duration_s,
                         open_path=r.open_path))
    if not routes and len(tour):
        out.append(Route(vehicle=0, vehicle_type=0, sortie=0,
                         sites=np.asarray(tour, dtype=np.int32), closed=True,
                         length=float(tour_length)))
    return Plan(routes=tuple(out), fleet=fleet, labels=tuple(labels))


def site_table(arrays: dict[str, np.ndarray], kind: str,
               ids: Sequence[SiteId] | None) -> SiteTable:
    """The stored sites (codec arrays ``coords``, optional ``alt_m`` and ``hold_s``) as
    the exporters' :class:`~dttgf_core.export.SiteTable`."""
    from dttgf_core.export import SiteTable

    return SiteTable(coords=np.asarray(arrays["coords"], dtype=np.float64),
                     kind="geo" if kind == "geo" else "planar",
                     ids=None if ids is None else list(ids),
                     alt_m=_opt(arrays.get("alt_m")), hold_s=_opt(arrays.get("hold_s")))


def _opt(a: np.ndarray | None) -> np.ndarray | None:
    return None if a is None else np.asarray(a, dtype=np.float64)


def site_arrays(alt_m: Sequence[float | None], hold_s: Sequence[float | None]
                ) -> dict[str, np.ndarray]:
    """The per-site extras to store beside the coordinates: float64 arrays, NaN where a
    site has no value; an array only when some site has a value."""
    out: dict[str, np.ndarray] = {}
    for name, vals in (("alt_m", alt_m), ("hold_s", hold_s)):
        if any(v is not None for v in vals):
            out[name] = np.array([np.nan if v is None else v for v in vals], dtype=np.float64)
    return out


def input_warnings(raw: np.ndarray, is_geo: bool,
                   ids: Sequence[SiteId] | None) -> list[InputWarning]:
    """The result's warnings: :func:`dttgf_core.checks.site_warnings` of the stored
    coordinates (lat/lon degrees or x/y metres), each site named by its id (else row)."""
    return [InputWarning(code=w.code,
                         site=None if w.row is None else ids[w.row] if ids else w.row,
                         row=w.row, detail=w.detail)
            for w in site_warnings(raw, geographic=is_geo, ids=ids)]
