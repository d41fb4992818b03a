"""The fleet problem model and its result: vehicles, routes and the plan.

One model for the library, REST, gRPC and the CLI. Sites are the rows of the
coordinates given to :func:`dttgf_core.solve`; every index here is such a row.
Lengths are in input units (metres for the service, whose geographic sites are
projected to a local metric plane first).

Design (docs/decisions.md, "Fleets"):
- A *vehicle type* (:class:`Vehicle`) has ``count`` identical physical vehicles. Each
  physical vehicle flies its routes (*sorties*) one after the other, each from the
  type's ``start`` to its ``end``, each within ``max_distance`` and ``max_sites``.
- A site that is some vehicle's start or end is a *depot*: it is not a waypoint of any
  route. Every other site is visited by exactly one route.
- ``min_total`` minimises the sum of route lengths; ``min_max`` the longest
  *vehicle workload* (the sum of its sorties' lengths): the fleet's makespan when its
  vehicles fly at the same time and at one speed.
- Leaving the fleet out is one vehicle, one closed route from home through every
  other site: the single tour, as one route.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from dttgf_core import defaults
from dttgf_core.errors import InvalidInputError

Objective = Literal["min_total", "min_max"]
OBJECTIVES: tuple[str, ...] = ("min_total", "min_max")
# ``end`` of a vehicle: a site row, the start itself (a closed route) or None (an open
# path that ends at its last waypoint).
End = int | Literal["start"] | None


@dataclass(frozen=True)
class Vehicle:
    """One vehicle type.

    Attributes:
        id: a name for reports (None: ``v<k>`` by position).
        count: identical vehicles of this type (>= 1).
        start: the site row every route of this type starts at (None: the home).
        end: ``"start"`` (closed route, the default), a site row, or None (open path).
        max_distance: the longest one route may be, in input units (None: no limit).
        max_sites: the most waypoints one route may have; its start and end are not
            counted (None: no limit).
        speed: input units per second, for route durations (None: no durations).
        sorties: routes one vehicle may fly one after the other: ``"auto"`` (as many
            as needed when the type has a ``max_distance`` or ``max_sites``, else 1)
            or an integer cap >= 1.
    """

    id: str | None = None
    count: int = 1
    start: int | None = None
    end: End = "start"
    max_distance: float | None = None
    max_sites: int | None = None
    speed: float | None = None
    sorties: int | Literal["auto"] = "auto"

    def __post_init__(self) -> None:
        if isinstance(self.count, bool) or not isinstance(self.count, int) or self.count < 1:
            raise ValueError(f"count must be an integer >= 1, got {self.count!r}")
        if self.max_distance is not None and not (np.isfinite(self.max_distance)
                                                  and self.max_distance > 0):
            raise ValueError(f"max_distance must be > 0, got {self.max_distance!r}")
        if self.max_sites is not None and (isinstance(self.max_sites, bool)
                                           or self.max_sites < 1):
            raise ValueError(f"max_sites must be an integer >= 1, got {self.max_sites!r}")
        if self.speed is not None and not (np.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"speed must be > 0, got {self.speed!r}")
        if self.sorties != "auto" and (isinstance(self.sorties, bool)
                                       or not isinstance(self.sorties, int)
                                       or self.sorties < 1):
            raise ValueError(f"sorties must be 'auto' or an integer >= 1, got {self.sorties!r}")
        if isinstance(self.end, str) and self.end != "start":
            raise ValueError(f"end must be a site, 'start' or None, got {self.end!r}")

    @property
    def limited(self) -> bool:
        """The type has a range or a waypoint cap, so one route may not hold every site."""
        return self.max_distance is not None or self.max_sites is not None

    @property
    def sortie_cap(self) -> int | None:
        """Routes one vehicle of this type may fly (None: as many as needed)."""
        if self.sorties == "auto":
            return None if self.limited else 1
        return int(self.sorties)


@dataclass(frozen=True)
class Fleet:
    """The vehicles and the objective.

    Attributes:
        vehicles: at least one :class:`Vehicle` type.
        objective: ``"min_total"`` (sum of route lengths) or ``"min_max"`` (the longest
            vehicle workload).
    """

    vehicles: tuple[Vehicle, ...]
    objective: Objective = defaults.OBJECTIVE

    def __post_init__(self) -> None:
        if not self.vehicles:
            raise ValueError("a fleet needs at least one vehicle")
        if self.objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {', '.join(OBJECTIVES)}, "
                             f"got {self.objective!r}")

    @property
    def n_vehicles(self) -> int:
        """Physical vehicles: the sum of the types' counts."""
        return sum(v.count for v in self.vehicles)

    def vehicle_labels(self) -> list[str]:
        """One label per physical vehicle, in type order: the type's id (with ``-k``
        when it has several vehicles), else ``v<k>`` numbered over the whole fleet."""
        out: list[str] = []
        for t, v in enumerate(self.vehicles):
            for k in range(v.count):
                if v.id is None:
                    out.append(f"v{len(out) + 1}")
                elif v.count == 1:
                    out.append(v.id)
                else:
                    out.append(f"{v.id}-{k + 1}")
            del t
        return out

    def vehicle_type_of(self) -> np.ndarray:
        """int32 (n_vehicles,): the type index of each physical vehicle."""
        return np.repeat(np.arange(len(self.vehicles), dtype=np.int32),
                         [v.count for v in self.vehicles]).astype(np.int32)

    def resolved(self, n: int, home: int) -> Fleet:
        """The fleet with every ``start`` set (None -> ``home``) and every site row checked
        against ``n`` sites. Raises InvalidInputError naming ``vehicles[k].start/end``."""
        out = []
        for k, v in enumerate(self.vehicles):
            start = home if v.start is None else v.start
            for name, row in (("start", start), ("end", v.end)):
                if isinstance(row, bool) or (row is not None and not isinstance(row, str)
                                             and not 0 <= int(row) < n):
                    raise InvalidInputError(f"vehicles[{k}].{name}",
                                            f"site {row!r} is not a row of the {n} sites")
            out.append(Vehicle(id=v.id, count=v.count, start=int(start), end=v.end,
                               max_distance=v.max_distance, max_sites=v.max_sites,
                               speed=v.speed, sorties=v.sorties))
        return Fleet(vehicles=tuple(out), objective=self.objective)


def single_vehicle() -> Fleet:
    """The fleet of a request without one: one vehicle, one closed route from home."""
    return Fleet(vehicles=(Vehicle(sorties=1),))


def path_length(points: np.ndarray) -> float:
    """Length of the polyline through float64 (m, 2) ``points`` (0 below two points)."""
    return float(np.hypot(*np.diff(points, axis=0).T).sum()) if points.shape[0] > 1 else 0.0


def route_length(coords: np.ndarray, sites: np.ndarray, *, closed: bool) -> float:
    """Length of a route over rows ``sites`` (int (m,)) of float64 (n, 2) ``coords``,
    the flight back to ``sites[0]`` included when ``closed``."""
    p = coords[sites]
    if closed and p.shape[0] > 1:
        p = np.vstack([p, p[:1]])
    return path_length(p)


def route_duration(length: float, speed: float | None, hold_s: np.ndarray | None,
                   waypoints: np.ndarray) -> float | None:
    """Seconds: ``length / speed`` plus the ``hold_s`` (float64 (n,)) of ``waypoints``;
    None without a speed."""
    if speed is None:
        return None
    hold = 0.0 if hold_s is None else float(np.asarray(hold_s, np.float64)[waypoints].sum())
    return length / speed + hold


@dataclass(frozen=True)
class Route:
    """One route (sortie) of one vehicle.

    Attributes:
        vehicle: the physical vehicle's index (0 .. n_vehicles - 1, in type order).
        vehicle_type: the index of its :class:`Vehicle` type.
        sortie: 0-based order of this route among its vehicle's routes.
        sites: int32 (m,), site rows in flying order: the start first, then the
            waypoints, then the end when it is a site other than the start. A closed
            route does not repeat its start: the flight back is implied.
        closed: the route returns to its start.
        length: in input units, the flight back included when closed.
        duration: seconds (length / speed plus the waypoints' hold times), or None
            when the vehicle type has no speed.
        open_path: the route ends at its last waypoint (the vehicle's ``end`` is None),
            so ``sites`` has no end site; False for closed and fixed-end routes.
    """

    vehicle: int
    vehicle_type: int
    sortie: int
    sites: np.ndarray
    closed: bool
    length: float
    duration: float | None = None
    open_path: bool = False

    def __post_init__(self) -> None:
        if self.closed and self.open_path:
            raise ValueError("a route cannot be both closed and an open path")

    @property
    def waypoints(self) -> np.ndarray:
        """int32: the visited sites, without the start and a distinct end."""
        return self.sites[1:] if self.closed or self.open_path else self.sites[1:-1]


@dataclass(frozen=True)
class Plan:
    """The routes of one solve, and the fleet they were planned for.

    ``routes`` are ordered by vehicle, then sortie. A request without a fleet gets
    one closed route of one vehicle that starts at home.
    """

    routes: tuple[Route, ...]
    fleet: Fleet = field(default_factory=single_vehicle)
    labels: tuple[str, ...] = ()

    @property
    def n_routes(self) -> int:
        return len(self.routes)

    @property
    def total_length(self) -> float:
        return float(sum(r.length for r in self.routes))

    @property
    def max_route_length(self) -> float:
        return float(max((r.length for r in self.routes), default=0.0))

    def vehicle_lengths(self) -> np.ndarray:
        """float64 (n_vehicles,): each vehicle's workload, the sum of its sorties."""
        out = np.zeros(self.fleet.n_vehicles)
        for r in self.routes:
            out[r.vehicle] += r.length
        return out

    @property
    def max_vehicle_length(self) -> float:
        """The longest vehicle workload (what ``min_max`` minimises)."""
        v = self.vehicle_lengths()
        return float(v.max()) if v.size else 0.0

    def label(self, route: Route) -> str:
        """The vehicle label of ``route`` (see :meth:`Fleet.vehicle_labels`)."""
        labels = self.labels or tuple(self.fleet.vehicle_labels())
        return labels[route.vehicle]
