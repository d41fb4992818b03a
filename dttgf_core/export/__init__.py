"""Exporters: a plan and its sites as GeoJSON, a QGroundControl ``.plan``, a MAVLink
waypoint list (``QGC WPL 110``) or CSV.

Pure functions from a :class:`~dttgf_core.routing.Plan` and its :class:`SiteTable` to
bytes, the one place REST, gRPC, the CLI and the console get files from::

    out = export("qgc-plan", result.plan, sites, name="patrol")
    Path(out.filename).write_bytes(out.data)

Mission formats (``qgc-plan``, ``wpl``) hold one route each: a plan of several routes
exports as a zip of one file per route, ``<name>-<vehicle>-<sortie>.<ext>`` (the sortie
0-based, as in the plan), unless ``route=K`` picks one. GeoJSON and CSV hold every
selected route in one file. Lengths are the plan's (the service's are geodesic metres).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from dttgf_core.errors import InvalidInputError
from dttgf_core.export._common import RouteView, route_filename, route_views, zip_files
from dttgf_core.io import SiteTable
from dttgf_core.routing.model import Plan

__all__ = ["DEFAULT_ALT_M", "FORMATS", "MEDIA_TYPES", "Export", "SiteTable", "export",
           "format_for_suffix"]

FORMATS: tuple[str, ...] = ("geojson", "qgc-plan", "wpl", "csv")
# Metres above home of a waypoint whose site has no ``alt_m``: clear of trees and most
# buildings, under the 120 m (400 ft) ceiling of open-category drone rules.
DEFAULT_ALT_M: float = 30.0

MEDIA_TYPES: dict[str, str] = {"geojson": "application/geo+json",
                               "qgc-plan": "application/json", "wpl": "text/plain",
                               "csv": "text/csv"}
_SUFFIXES: dict[str, str] = {"geojson": ".geojson", "qgc-plan": ".plan",
                             "wpl": ".waypoints", "csv": ".csv"}
_MISSION = ("qgc-plan", "wpl")
_GEO_ONLY = ("geojson", "qgc-plan", "wpl")


@dataclass(frozen=True)
class Export:
    """One exported file: its bytes, media type and a file name."""

    data: bytes
    media_type: str
    filename: str


def format_for_suffix(suffix: str) -> str:
    """The format of a file suffix (``.geojson``/``.json``, ``.plan``, ``.waypoints``/
    ``.wpl``/``.txt``, ``.csv``; case-insensitive). Raises InvalidInputError("export")."""
    s = suffix.lower()
    for fmt, ext in _SUFFIXES.items():
        if s == ext:
            return fmt
    aliases = {".json": "geojson", ".wpl": "wpl", ".txt": "wpl"}
    if s in aliases:
        return aliases[s]
    raise InvalidInputError("export", f"no format for the suffix {suffix!r}; use one of "
                            + ", ".join(_SUFFIXES.values()))


def _mission_writer(fmt: str) -> Callable[[RouteView, SiteTable, float], bytes]:
    if fmt == "qgc-plan":
        from dttgf_core.export._qgc import write_plan

        return write_plan
    from dttgf_core.export._wpl import write_wpl

    return write_wpl


def _collection_writer(fmt: str) -> Callable[[list[RouteView], SiteTable, float], bytes]:
    if fmt == "geojson":
        from dttgf_core.export._geojson import write_geojson

        return write_geojson
    from dttgf_core.export._csv import write_csv

    return write_csv


def export(fmt: str, plan: Plan, sites: SiteTable, *, route: int | None = None,
           default_alt_m: float = DEFAULT_ALT_M, name: str = "plan") -> Export:
    """``plan``'s routes (all, or only ``plan.routes[route]``) as a file of format ``fmt``.

    Args:
        fmt: one of :data:`FORMATS`.
        plan: the routes; their site rows index ``sites``.
        sites: the sites the plan was solved for; geographic for every format but CSV.
        route: one route's index, or None for every route.
        default_alt_m: the altitude (metres above home) of a waypoint without ``alt_m``.
        name: the file name's stem.
    Raises:
        InvalidInputError: ``format`` (unknown, or planar sites for a geographic
            format), ``route`` (out of range), ``default_alt_m``, or ``sites``/``plan``
            (routes that do not fit the sites).
    """
    if fmt not in FORMATS:
        raise InvalidInputError("format", f"unknown format {fmt!r}; valid formats are "
                                + ", ".join(FORMATS))
    if fmt in _GEO_ONLY and sites.kind != "geo":
        raise InvalidInputError("format", f"{fmt} needs geographic sites (lat/lon); these "
                                "sites are planar (x/y)")
    if not (np.isfinite(default_alt_m) and default_alt_m > 0):
        raise InvalidInputError("default_alt_m", f"must be > 0 metres, got {default_alt_m!r}")
    views = route_views(plan, sites, route)
    ext, media = _SUFFIXES[fmt], MEDIA_TYPES[fmt]
    alt = float(default_alt_m)
    if fmt in _MISSION:
        if not views:
            raise InvalidInputError("route", "the plan has no routes to fly")
        write = _mission_writer(fmt)
        files = [(route_filename(name, v, ext), write(v, sites, alt)) for v in views]
        if len(files) > 1:
            return Export(zip_files(files), "application/zip", f"{name}.zip")
        filename = f"{name}{ext}" if route is None else files[0][0]
        return Export(files[0][1], media, filename)
    data = _collection_writer(fmt)(views, sites, alt)
    filename = f"{name}{ext}" if route is None else route_filename(name, views[0], ext)
    return Export(data, media, filename)
