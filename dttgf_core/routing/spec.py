"""The fleet as JSON (REST, gRPC, ``dttgf solve --vehicles``) into a :class:`Fleet`.

One reader, so that every front end names sites and reports mistakes the same way::

    {"vehicles": [{"id": "drone", "count": 3, "start": "base", "end": "start",
                   "max_distance_m": 8000, "max_sites": 500, "speed_m_s": 12,
                   "sorties": "auto"}],
     "objective": "min_total"}

``start`` and ``end`` are site ids (or 0-based indices when the sites have no ids, or
when an integer is not an id); ``end`` may also be ``"start"`` (closed, the default) or
null (an open path). Distances are in metres for the service; the library reads them in
input units.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from dttgf_core import defaults
from dttgf_core.errors import InvalidInputError
from dttgf_core.routing.model import OBJECTIVES, End, Fleet, Objective, Vehicle

VEHICLE_KEYS = ("id", "count", "start", "end", "max_distance_m", "max_sites", "speed_m_s",
                "sorties")


def site_row(ref: object, ids: Sequence[object] | None, n: int, field: str) -> int:
    """The row of the site ``ref`` names: an id, else (for an int) a 0-based index.

    Raises InvalidInputError naming ``field`` when no site matches.
    """
    if isinstance(ref, bool) or not isinstance(ref, int | str):
        raise InvalidInputError(field, f"expected a site id or index, got {ref!r}")
    if ids is not None:
        try:
            return list(ids).index(ref)
        except ValueError:
            pass
    if isinstance(ref, int) and 0 <= ref < n:
        return ref
    if isinstance(ref, int):
        raise InvalidInputError(field, f"{ref} is neither a site id nor an index in 0..{n - 1}")
    raise InvalidInputError(field, f"{ref!r} is not the id of any site")


def fleet_from_spec(vehicles: Sequence[dict[str, Any]], objective: str = defaults.OBJECTIVE, *,
                    ids: Sequence[object] | None, n: int) -> Fleet:
    """Build a :class:`Fleet` from JSON-like vehicle dicts (keys :data:`VEHICLE_KEYS`).

    Every error names its field, e.g. ``vehicles[1].end: 'x' is not the id of any site``.
    """
    if objective not in OBJECTIVES:
        raise InvalidInputError("objective", f"must be one of {', '.join(OBJECTIVES)}, "
                                f"got {objective!r}")
    if not isinstance(vehicles, list | tuple) or not vehicles:
        raise InvalidInputError("vehicles", "expected a non-empty list of vehicles")
    out = []
    for k, spec in enumerate(vehicles):
        where = f"vehicles[{k}]"
        if not isinstance(spec, dict):
            raise InvalidInputError(where, f"expected an object, got {spec!r}")
        for key in spec:
            if key not in VEHICLE_KEYS:
                raise InvalidInputError(f"{where}.{key}", "unknown field; valid fields are "
                                        + ", ".join(VEHICLE_KEYS))
        start = spec.get("start")
        start_row = None if start is None else site_row(start, ids, n, f"{where}.start")
        raw_end = spec.get("end", "start")
        end: End = "start" if raw_end == "start" else (
            None if raw_end is None else site_row(raw_end, ids, n, f"{where}.end"))
        vid = spec.get("id")
        try:
            out.append(Vehicle(
                id=None if vid is None else str(vid), count=spec.get("count", 1),
                start=start_row, end=end, max_distance=spec.get("max_distance_m"),
                max_sites=spec.get("max_sites"), speed=spec.get("speed_m_s"),
                sorties=spec.get("sorties", "auto")))
        except (TypeError, ValueError) as exc:
            raise InvalidInputError(where, str(exc)) from None
    obj: Objective = "min_max" if objective == "min_max" else "min_total"
    return Fleet(vehicles=tuple(out), objective=obj)
