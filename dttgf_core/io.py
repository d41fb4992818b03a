"""Reading sites: TSPLIB EUC_2D, CSV (lat/lon or x/y), GeoJSON points and Fu et al.'s format.

:func:`read_sites` gives a :class:`SiteTable` (coordinates, their kind, and the optional
per-site ids, altitudes and hold times); :func:`read_instance` keeps giving the bare
coordinates to the callers that only plan.
"""

from __future__ import annotations

import csv
import gzip
import json
import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, TextIO

import numpy as np

from dttgf_core.errors import InvalidInputError

Format = Literal["auto", "tsplib", "csv", "fu", "geojson"]
FORMATS: tuple[str, ...] = ("auto", "tsplib", "csv", "fu", "geojson")
SiteKind = Literal["geo", "planar"]
SiteId = int | str

# Header names (lower case) of the CSV columns; ``alt`` or ``altitude`` are not read
# as ``alt_m`` on purpose: they usually mean metres above sea level, and a mission flown
# at a sea-level altitude above home is a vehicle hundreds of metres too high.
_LAT = ("lat", "latitude")
_LON = ("lon", "lng", "long", "longitude")
_CANONICAL_INT = re.compile(r"-?(0|[1-9][0-9]*)")


@dataclass(frozen=True)
class SiteTable:
    """The sites of one request, in input order (row ``i`` is site ``i``).

    Attributes:
        coords: float64 (n, 2): (lat, lon) degrees when ``kind == "geo"``, (x, y) in the
            caller's unit when ``"planar"``.
        kind: ``"geo"`` or ``"planar"``.
        ids: one id per row (int or str, unique), or None (sites are named by row).
        alt_m: float64 (n,) metres above home, NaN where unset; or None (all unset).
        hold_s: float64 (n,) loiter seconds, NaN or 0 where unset; or None (all unset).
    """

    coords: np.ndarray
    kind: SiteKind
    ids: list[SiteId] | None = None
    alt_m: np.ndarray | None = None
    hold_s: np.ndarray | None = None

    def __post_init__(self) -> None:
        coords = np.asarray(self.coords, dtype=np.float64)
        if coords.ndim != 2 or coords.shape[1] != 2:
            raise InvalidInputError("sites", f"expected (n, 2) coordinates, got shape "
                                    f"{coords.shape}")
        if self.kind not in ("geo", "planar"):
            raise InvalidInputError("sites", f"kind must be 'geo' or 'planar', got "
                                    f"{self.kind!r}")
        n = coords.shape[0]
        object.__setattr__(self, "coords", coords)
        if self.ids is not None:
            if len(self.ids) != n:
                raise InvalidInputError("sites", f"{len(self.ids)} ids for {n} sites")
            object.__setattr__(self, "ids", list(self.ids))
        for name in ("alt_m", "hold_s"):
            val = getattr(self, name)
            if val is None:
                continue
            arr = np.asarray(val, dtype=np.float64)
            if arr.shape != (n,):
                raise InvalidInputError("sites", f"{name} has shape {arr.shape}, "
                                        f"expected ({n},)")
            object.__setattr__(self, name, arr)

    @property
    def n(self) -> int:
        return int(self.coords.shape[0])

    @property
    def lat(self) -> np.ndarray:
        """float64 (n,) degrees (geo sites only)."""
        return self.coords[:, 0]

    @property
    def lon(self) -> np.ndarray:
        """float64 (n,) degrees (geo sites only)."""
        return self.coords[:, 1]

    def label(self, row: int) -> SiteId:
        """The id of site ``row``, else the row itself."""
        return self.ids[row] if self.ids is not None else int(row)

    def altitude(self, row: int) -> float | None:
        """The site's ``alt_m``, or None when unset."""
        if self.alt_m is None or not np.isfinite(self.alt_m[row]):
            return None
        return float(self.alt_m[row])

    def hold(self, row: int) -> float:
        """The site's ``hold_s``, 0 when unset."""
        if self.hold_s is None or not np.isfinite(self.hold_s[row]):
            return 0.0
        return float(self.hold_s[row])

    def holds(self) -> np.ndarray | None:
        """float64 (n,) hold seconds with unset as 0 (what ``solve(hold_s=)`` takes), or
        None when no site has one."""
        if self.hold_s is None:
            return None
        return np.nan_to_num(self.hold_s, nan=0.0)


def _open_text(path: Path) -> TextIO:
    if path.suffix == ".gz":
        return gzip.open(path, "rt", encoding="utf-8")
    return open(path, encoding="utf-8")


def detect_format(path: Path) -> Format:
    """Guess the format from the suffix, then from the first line."""
    name = path.name.lower().removesuffix(".gz")
    if name.endswith(".tsp"):
        return "tsplib"
    if name.endswith(".csv"):
        return "csv"
    if name.endswith((".geojson", ".json")):
        return "geojson"
    with _open_text(path) as fh:
        first = fh.readline(1 << 20)
    if first.lstrip().startswith("{"):
        return "geojson"
    if " output " in first:
        return "fu"
    if ":" in first or first.strip().upper().startswith("NAME"):
        return "tsplib"
    return "csv"


def read_fu_line(line: str, where: str = "line") -> np.ndarray:
    """Coordinates of one Fu line ``x1 y1 ... xN yN output i1 ... iN i1``. float64 (N, 2)."""
    head = line.split("output", 1)[0].split()
    if not head or len(head) % 2:
        raise InvalidInputError(where, f"expected an even number of coordinates before "
                                f"'output', got {len(head)}")
    try:
        return np.asarray(head, dtype=np.float64).reshape(-1, 2)
    except ValueError as exc:
        raise InvalidInputError(where, f"bad number: {exc}") from None


def read_fu(path: Path, instance: int | None = None) -> list[np.ndarray]:
    """All instances of a Fu file, or only the 0-based line ``instance``."""
    if instance is not None and instance < 0:
        raise InvalidInputError("instance", f"must be >= 0, got {instance}")
    out: list[np.ndarray] = []
    seen = 0
    with _open_text(path) as fh:
        for line in fh:
            if not line.strip():
                continue
            if instance is None or seen == instance:
                out.append(read_fu_line(line, f"{path.name}:{seen + 1}"))
                if instance is not None:
                    return out
            seen += 1
    if instance is not None:
        raise InvalidInputError(
            "instance", f"{path.name} has {seen} instances; index {instance} is out of range")
    return out


def read_tsplib(path: Path) -> np.ndarray:
    """NODE_COORD_SECTION of a TSPLIB file with EDGE_WEIGHT_TYPE EUC_2D (or CEIL_2D/none)."""
    coords: list[tuple[float, float]] = []
    in_section = False
    weight = None
    with _open_text(path) as fh:
        for raw in fh:
            line = raw.strip()
            if not line:
                continue
            upper = line.upper()
            if upper.startswith("EOF"):
                break
            if not in_section:
                if ":" in line:
                    key, _, val = line.partition(":")
                    if key.strip().upper() == "EDGE_WEIGHT_TYPE":
                        weight = val.strip().upper()
                elif upper.startswith("NODE_COORD_SECTION"):
                    in_section = True
                continue
            parts = line.split()
            if len(parts) < 3:
                if parts[0].isalpha() or upper.endswith("SECTION"):
                    break
                raise InvalidInputError(path.name, f"bad coordinate line {line!r}")
            try:
                coords.append((float(parts[1]), float(parts[2])))
            except ValueError:
                break  # the next *_SECTION begins
    if weight is not None and weight not in ("EUC_2D", "CEIL_2D", "ATT", "GEO"):
        raise InvalidInputError("EDGE_WEIGHT_TYPE", f"{weight} is not supported; use EUC_2D")
    if not coords:
        raise InvalidInputError(path.name, "no NODE_COORD_SECTION with coordinates found")
    return np.asarray(coords, dtype=np.float64)


def _number(cell: str, where: str, what: str) -> float:
    try:
        val = float(cell)
    except ValueError:
        raise InvalidInputError(where, f"{what}: {cell.strip()!r} is not a number") from None
    if not math.isfinite(val):
        raise InvalidInputError(where, f"{what}: {cell.strip()!r} is not finite")
    return val


def _optional(cell: str, where: str, what: str) -> float:
    """An optional numeric cell: NaN when empty."""
    return math.nan if not cell.strip() else _number(cell, where, what)


def _csv_id(cell: str) -> SiteId:
    """A CSV id cell: an integer when written as one (so ``--vehicles '{"start": 3}'``
    names the site with id 3, as JSON sites with integer ids do), else the text."""
    text = cell.strip()
    return int(text) if _CANONICAL_INT.fullmatch(text) else text


def _column(header: list[str], names: Sequence[str]) -> int | None:
    hits = [i for i, h in enumerate(header) if h in names]
    return hits[0] if hits else None


def _check_latlon(lat: float, lon: float, where: str) -> None:
    if not -90.0 <= lat <= 90.0:
        raise InvalidInputError(where, f"latitude {lat} is outside [-90, 90]")
    if not -180.0 <= lon <= 180.0:
        raise InvalidInputError(where, f"longitude {lon} is outside [-180, 180]")


def _check_hold(hold: float, where: str) -> None:
    if hold < 0:
        raise InvalidInputError(where, f"hold_s {hold} is negative")


def _check_ids(ids: list[SiteId], wheres: list[str]) -> None:
    first: dict[SiteId, str] = {}
    for sid, where in zip(ids, wheres, strict=True):
        if sid in first:
            raise InvalidInputError(where, f"duplicate id {sid!r} (first at {first[sid]})")
        first[sid] = where


def read_csv_sites(path: Path) -> SiteTable:
    """A CSV of sites.

    With a header (case-insensitive): ``lat``/``latitude`` and ``lon``/``lng``/
    ``longitude`` columns give geographic sites, ``x`` and ``y`` planar ones; optional
    ``id``, ``alt_m`` (metres above home) and ``hold_s`` columns; a header naming neither
    pair reads its first two columns as x, y. Without a header the first two columns
    are x, y. Every error names ``file:line``.
    """
    with _open_text(path) as fh:
        reader = csv.reader(fh)
        rows: list[tuple[int, list[str]]] = []
        for r in reader:
            if r and any(c.strip() for c in r):
                rows.append((reader.line_num, r))
    if not rows:
        raise InvalidInputError(path.name, "the CSV file is empty")
    first = rows[0][1]
    try:
        float(first[0])
        header: list[str] | None = None
        body = rows
    except ValueError:
        header = [c.strip().lower() for c in first]
        body = rows[1:]
    kind: SiteKind = "planar"
    ci, cj = 0, 1
    id_col = alt_col = hold_col = None
    if header is not None:
        lat, lon = _column(header, _LAT), _column(header, _LON)
        x, y = _column(header, ("x",)), _column(header, ("y",))
        if (lat is None) != (lon is None):
            raise InvalidInputError(f"{path.name}:{rows[0][0]}",
                                    "a latitude column needs a longitude column and back")
        if lat is not None and lon is not None:
            if x is not None or y is not None:
                raise InvalidInputError(f"{path.name}:{rows[0][0]}", "both lat/lon and x/y "
                                        "columns: keep one pair")
            kind, ci, cj = "geo", lat, lon
        elif x is not None and y is not None:
            ci, cj = x, y
        id_col = _column(header, ("id",))
        alt_col = _column(header, ("alt_m",))
        hold_col = _column(header, ("hold_s",))
    if not body:
        raise InvalidInputError(path.name, "the CSV file has a header but no sites")
    names = ("lat", "lon") if kind == "geo" else ("x", "y")
    coords = np.empty((len(body), 2))
    alt = np.full(len(body), np.nan)
    hold = np.full(len(body), np.nan)
    ids: list[SiteId] = []
    wheres: list[str] = []
    for k, (line, r) in enumerate(body):
        where = f"{path.name}:{line}"
        wheres.append(where)

        def cell(col: int, r: list[str] = r, where: str = where) -> str:
            if col >= len(r):
                raise InvalidInputError(where, f"expected at least {col + 1} columns, got "
                                        f"{len(r)}")
            return r[col]

        coords[k, 0] = _number(cell(ci), where, names[0])
        coords[k, 1] = _number(cell(cj), where, names[1])
        if kind == "geo":
            _check_latlon(coords[k, 0], coords[k, 1], where)
        if id_col is not None:
            sid = _csv_id(cell(id_col))
            if sid == "":
                raise InvalidInputError(where, "empty id")
            ids.append(sid)
        if alt_col is not None:
            alt[k] = _optional(cell(alt_col), where, "alt_m")
        if hold_col is not None:
            hold[k] = _optional(cell(hold_col), where, "hold_s")
            _check_hold(hold[k], where)
    if id_col is not None:
        _check_ids(ids, wheres)
    return SiteTable(coords=coords, kind=kind, ids=ids if id_col is not None else None,
                     alt_m=alt if alt_col is not None else None,
                     hold_s=hold if hold_col is not None else None)


def read_csv(path: Path) -> np.ndarray:
    """The coordinates of :func:`read_csv_sites`: float64 (n, 2)."""
    return read_csv_sites(path).coords


def _json_number(val: object, where: str, what: str) -> float:
    if val is None:
        return math.nan
    if isinstance(val, bool) or not isinstance(val, int | float):
        raise InvalidInputError(where, f"{what}: expected a number, got {val!r}")
    if not math.isfinite(val):
        raise InvalidInputError(where, f"{what}: {val!r} is not finite")
    return float(val)


def read_geojson_sites(path: Path) -> SiteTable:
    """A GeoJSON FeatureCollection of Point features: geographic sites.

    A feature's ``properties.id`` (else its ``id`` member) names it; optional
    ``properties.alt_m`` (metres above home) and ``properties.hold_s``. A point's third
    coordinate is not read: RFC 7946 makes it a height above the ellipsoid, not above
    home. Errors name ``file:features[k]``.
    """
    import geojson

    with _open_text(path) as fh:
        text = fh.read()
    try:
        doc = geojson.loads(text)
        # The positions from json itself: geojson's reader rounds them to 6 decimals
        # (about 0.1 m).
        raw = json.loads(text)
    except (json.JSONDecodeError, ValueError) as exc:
        raise InvalidInputError(path.name, f"not JSON: {exc}") from None
    if not isinstance(doc, geojson.FeatureCollection):
        kind = doc.get("type") if isinstance(doc, dict) else type(doc).__name__
        raise InvalidInputError(path.name, f"expected a GeoJSON FeatureCollection of "
                                f"Point features, got {kind!r}")
    feats: list[Any] = list(doc.get("features") or [])
    if not feats:
        raise InvalidInputError(path.name, "the FeatureCollection has no features")
    coords = np.empty((len(feats), 2))
    alt = np.full(len(feats), np.nan)
    hold = np.full(len(feats), np.nan)
    ids: list[SiteId] = []
    wheres: list[str] = []
    any_alt = any_hold = False
    for k, f in enumerate(feats):
        where = f"{path.name}:features[{k}]"
        wheres.append(where)
        geom = f.get("geometry") if isinstance(f, dict) else None
        if not isinstance(geom, geojson.Point):
            got = geom.get("type") if isinstance(geom, dict) else geom
            raise InvalidInputError(where, f"expected a Point geometry, got {got!r}")
        if not geom.is_valid:
            raise InvalidInputError(where, f"invalid Point: {geom.errors()}")
        pos = raw["features"][k]["geometry"]["coordinates"]
        lon = _json_number(pos[0], where, "longitude")
        lat = _json_number(pos[1], where, "latitude")
        if math.isnan(lon) or math.isnan(lat):
            raise InvalidInputError(where, "a Point needs a longitude and a latitude")
        _check_latlon(lat, lon, where)
        coords[k] = (lat, lon)
        props = f.get("properties") or {}
        if not isinstance(props, dict):
            raise InvalidInputError(where, "properties must be an object")
        sid = props.get("id", f.get("id"))
        if sid is not None:
            if isinstance(sid, bool) or not isinstance(sid, int | str):
                raise InvalidInputError(where, f"id must be a string or an integer, got "
                                        f"{sid!r}")
            ids.append(sid)
        if props.get("alt_m") is not None:
            any_alt = True
            alt[k] = _json_number(props["alt_m"], where, "alt_m")
        if props.get("hold_s") is not None:
            any_hold = True
            hold[k] = _json_number(props["hold_s"], where, "hold_s")
            _check_hold(hold[k], where)
    if ids and len(ids) != len(feats):
        missing = next(w for w, f in zip(wheres, feats, strict=True)
                       if (f.get("properties") or {}).get("id", f.get("id")) is None)
        raise InvalidInputError(missing, "some features have an id and this one has none")
    if ids:
        _check_ids(ids, wheres)
    return SiteTable(coords=coords, kind="geo", ids=ids or None,
                     alt_m=alt if any_alt else None, hold_s=hold if any_hold else None)


def read_sites(path: str | Path, fmt: Format = "auto", instance: int = 0) -> SiteTable:
    """Read the sites of one instance. ``instance`` picks the line of a Fu file.

    CSV and GeoJSON may give geographic sites with ids, ``alt_m`` and ``hold_s``;
    TSPLIB and Fu files give planar sites without ids.
    """
    p = Path(path)
    if not p.is_file():
        raise InvalidInputError("INPUT", f"no such file: {p}")
    kind = detect_format(p) if fmt == "auto" else fmt
    if kind == "fu":
        return SiteTable(coords=read_fu(p, instance)[0], kind="planar")
    if kind == "tsplib":
        return SiteTable(coords=read_tsplib(p), kind="planar")
    if kind == "csv":
        return read_csv_sites(p)
    if kind == "geojson":
        return read_geojson_sites(p)
    raise InvalidInputError("format", f"unknown format {fmt!r}; valid: {', '.join(FORMATS)}")


def read_instance(path: str | Path, fmt: Format = "auto", instance: int = 0) -> np.ndarray:
    """Read one instance as float64 (n, 2) (see :func:`read_sites`; geographic sites
    come as (lat, lon) degrees)."""
    return read_sites(path, fmt, instance).coords
