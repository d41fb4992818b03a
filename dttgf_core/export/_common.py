"""What every exporter reads: the selected routes with their stops, and file naming."""

from __future__ import annotations

import io
import re
import zipfile
from dataclasses import dataclass
from typing import Literal

import numpy as np

from dttgf_core.errors import InvalidInputError
from dttgf_core.io import SiteId, SiteTable
from dttgf_core.routing.model import Plan, Route

EndKind = Literal["closed", "open", "fixed"]
Role = Literal["start", "waypoint", "end"]


@dataclass(frozen=True)
class RouteView:
    """One route as the exporters see it.

    Attributes:
        index: the route's position in ``plan.routes`` (the ``route=K`` of a request).
        route: the route itself.
        vehicle: the vehicle's label.
        end_kind: ``"closed"`` (back to the start), ``"fixed"`` (lands at a depot other
            than its start) or ``"open"`` (ends at its last waypoint).
        start: the start row.
        waypoints: int64 (m,) the visited rows in flying order.
        end: the fixed end's row (None unless ``end_kind == "fixed"``).
        speed: the vehicle type's speed in input units per second, or None.
    """

    index: int
    route: Route
    vehicle: str
    end_kind: EndKind
    start: int
    waypoints: np.ndarray
    end: int | None
    speed: float | None

    @property
    def sortie(self) -> int:
        return int(self.route.sortie)

    def stops(self) -> list[tuple[int, Role]]:
        """(row, role) of each site of the route once, in flying order."""
        out: list[tuple[int, Role]] = [(self.start, "start")]
        out += [(int(w), "waypoint") for w in self.waypoints]
        if self.end is not None:
            out.append((self.end, "end"))
        return out

    def flown(self) -> list[tuple[int, Role]]:
        """(row, role) of each point flown through: :meth:`stops`, then the start again
        (role ``"end"``) for a closed route."""
        out = self.stops()
        if self.end_kind == "closed":
            out.append((self.start, "end"))
        return out

    def end_ref(self, sites: SiteTable) -> SiteId | str | None:
        """The route's end in the vocabulary of the fleet spec: ``"start"``, a site id
        (a row when the sites have none), or None for an open path."""
        if self.end_kind == "closed":
            return "start"
        return None if self.end is None else sites.label(self.end)


def _end_kind(r: Route) -> EndKind:
    if r.closed:
        return "closed"
    return "open" if r.open_path else "fixed"


def route_views(plan: Plan, sites: SiteTable, route: int | None) -> list[RouteView]:
    """The routes ``route`` selects (None: all), checked against ``sites``."""
    n_routes = len(plan.routes)
    if route is not None:
        if isinstance(route, bool) or not isinstance(route, int | np.integer) \
                or not 0 <= route < n_routes:
            raise InvalidInputError("route", f"{route!r} is not a route index in "
                                    f"0..{n_routes - 1}" if n_routes else
                                    "the plan has no routes")
        chosen = [int(route)]
    else:
        chosen = list(range(n_routes))
    out = []
    for k in chosen:
        r = plan.routes[k]
        rows = np.asarray(r.sites, dtype=np.int64)
        if rows.shape[0] < 1:
            raise InvalidInputError("plan", f"route {k} has no sites")
        if rows.min() < 0 or rows.max() >= sites.n:
            raise InvalidInputError("sites", f"route {k} visits row {int(rows.max())}, but "
                                    f"there are {sites.n} sites")
        kind = _end_kind(r)
        fixed = kind == "fixed" and rows.shape[0] >= 2
        types = plan.fleet.vehicles
        speed = types[r.vehicle_type].speed if 0 <= r.vehicle_type < len(types) else None
        out.append(RouteView(index=k, route=r, vehicle=plan.label(r), end_kind=kind,
                             start=int(rows[0]), waypoints=rows[1:-1] if fixed else rows[1:],
                             end=int(rows[-1]) if fixed else None, speed=speed))
    return out


def waypoint_alt(sites: SiteTable, row: int, default_alt_m: float) -> float:
    """The altitude a mission flies a site at: its ``alt_m``, else the default."""
    alt = sites.altitude(row)
    return default_alt_m if alt is None else alt


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._") or "x"


def route_filename(name: str, view: RouteView, ext: str) -> str:
    """``<name>-<vehicle>-<sortie><ext>``: the sortie is 0-based, as in the plan's JSON."""
    return f"{_safe(name)}-{_safe(view.vehicle)}-{view.sortie}{ext}"


def zip_files(files: list[tuple[str, bytes]]) -> bytes:
    """A zip of ``(name, data)``; fixed timestamps, so equal plans give equal bytes."""
    buf = io.BytesIO()
    seen: set[str] = set()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, data in files:
            stem, dot, ext = name.rpartition(".")
            unique, k = name, 1
            # Labels that differ only in characters _safe drops would collide.
            while unique in seen:
                k += 1
                unique = f"{stem}_{k}.{ext}" if dot else f"{name}_{k}"
            seen.add(unique)
            info = zipfile.ZipInfo(unique, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, data)
    return buf.getvalue()
