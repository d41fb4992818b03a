"""Reading sites: TSPLIB EUC_2D, CSV (lat/lon or x/y), GeoJSON points and Fu et al.'s format.

:func:`read_sites` gives a :class:`SiteTable` (coordinates, their kind, and the optional
per-site ids, altitudes and hold times); :func:`read_instance` keeps giving the bare
coordinates to the callers that only plan.
"""

from __future__ import annotations

import csv
import functools
import gzip
import io
import json
import math
import re
from collections.abc import Callable, Iterable, Sequence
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


@dataclass(frozen=True)
class Rejection:
    """One site row that a lenient read (:func:`parse_sites`) skipped.

    Attributes:
        where: the place, as a strict read names it in its error: ``name:line`` (CSV,
            1-based file line) or ``name:features[k]`` (GeoJSON).
        row: the 0-based data row (CSV: the records after the header, blank lines not
            counted; GeoJSON: the index in ``features``). Each row is either a site of
            the table or rejected once (its first reason), so the table's sites are the
            rows not rejected, in order.
        message: why, in the words of the strict reader's error.
    """

    where: str
    row: int | None
    message: str


# A check of one parsed site, called with its fields as the service's request schema
# names them (``id``, ``lat``/``lon`` or ``x``/``y``, ``alt_m``, ``hold_s``; None where
# unset); raising ValueError (InvalidInputError included) rejects the row with its text.
SiteCheck = Callable[[dict[str, Any]], None]


@dataclass
class _Rows:
    """The sites of a CSV or GeoJSON read as they are accepted, row by row: the one
    place where a bad row raises (strict) or becomes a :class:`Rejection` (lenient)."""

    kind: SiteKind
    rejects: list[Rejection] | None
    check: SiteCheck | None = None

    def __post_init__(self) -> None:
        self.coords: list[tuple[float, float]] = []
        self.ids: list[SiteId] = []
        self.alt: list[float] = []
        self.hold: list[float] = []
        self.first: dict[SiteId, str] = {}

    def add(self, row: int, where: str, read: Callable[[], tuple[float, float, SiteId | None,
                                                                   float, float]]) -> None:
        """``read()`` parses the row (raising InvalidInputError naming ``where``) into
        (c0, c1, id or None, alt_m or NaN, hold_s or NaN)."""
        try:
            c0, c1, sid, alt, hold = read()
            if self.check is not None:
                self._check(where, c0, c1, sid, alt, hold)
            if sid is not None and sid in self.first:
                raise InvalidInputError(where, f"duplicate id {sid!r} (first at "
                                        f"{self.first[sid]})")
        except InvalidInputError as exc:
            self.reject(exc, row)
            return
        if sid is not None:
            self.first[sid] = where
            self.ids.append(sid)
        self.coords.append((c0, c1))
        self.alt.append(alt)
        self.hold.append(hold)

    def _check(self, where: str, c0: float, c1: float, sid: SiteId | None, alt: float,
               hold: float) -> None:
        assert self.check is not None
        a, b = ("lat", "lon") if self.kind == "geo" else ("x", "y")
        site: dict[str, Any] = {"id": sid, a: c0, b: c1,
                                "alt_m": None if math.isnan(alt) else alt,
                                "hold_s": None if math.isnan(hold) else hold}
        try:
            self.check(site)
        except InvalidInputError as exc:
            raise InvalidInputError(where, exc.message) from None
        except ValueError as exc:
            raise InvalidInputError(where, str(exc)) from None

    def reject(self, exc: InvalidInputError, row: int | None) -> None:
        if self.rejects is None:
            raise exc
        self.rejects.append(Rejection(exc.field, row, exc.message))

    def table(self, name: str, has_ids: bool, has_alt: bool, has_hold: bool) -> SiteTable:
        """The accepted sites. Lenient: nothing accepted raises, naming the first
        rejection (a table of no site plans nothing)."""
        if not self.coords:
            assert self.rejects, "a read with no rows raises before this"
            first = self.rejects[0]
            raise InvalidInputError(first.where, f"no valid site in {name} "
                                    f"({len(self.rejects)} rejected; the first: "
                                    f"{first.message})")
        n = len(self.coords)
        assert not has_ids or len(self.ids) == n, "every site has an id or none"
        alt = np.asarray(self.alt, dtype=np.float64)
        hold = np.asarray(self.hold, dtype=np.float64)
        return SiteTable(coords=np.asarray(self.coords, dtype=np.float64).reshape(n, 2),
                         kind=self.kind, ids=list(self.ids) if has_ids else None,
                         alt_m=alt if has_alt else None, hold_s=hold if has_hold else None)


def _csv_rows(fh: Iterable[str], name: str = "csv") -> list[tuple[int, list[str]]]:
    reader = csv.reader(fh)
    rows: list[tuple[int, list[str]]] = []
    try:
        for r in reader:
            if r and any(c.strip() for c in r):
                rows.append((reader.line_num, r))
    except csv.Error as exc:  # a NUL byte, an unterminated quote at the end, ...
        raise InvalidInputError(f"{name}:{reader.line_num}", f"not CSV: {exc}") from None
    return rows


def _csv_table(fh: Iterable[str], name: str, rejects: list[Rejection] | None,
               check: SiteCheck | None = None) -> SiteTable:
    """The CSV reader of :func:`read_csv_sites` (``rejects`` None: strict) and of
    :func:`parse_sites` (lenient: bad rows go to ``rejects``)."""
    rows = _csv_rows(fh, name)
    if not rows:
        raise InvalidInputError(name, "the CSV file is empty")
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
            raise InvalidInputError(f"{name}:{rows[0][0]}",
                                    "a latitude column needs a longitude column and back")
        if lat is not None and lon is not None:
            if x is not None or y is not None:
                raise InvalidInputError(f"{name}:{rows[0][0]}", "both lat/lon and x/y "
                                        "columns: keep one pair")
            kind, ci, cj = "geo", lat, lon
        elif x is not None and y is not None:
            ci, cj = x, y
        id_col = _column(header, ("id",))
        alt_col = _column(header, ("alt_m",))
        hold_col = _column(header, ("hold_s",))
    if not body:
        raise InvalidInputError(name, "the CSV file has a header but no sites")
    names = ("lat", "lon") if kind == "geo" else ("x", "y")
    out = _Rows(kind, rejects, check)

    def read(r: list[str], where: str) -> tuple[float, float, SiteId | None, float, float]:
        def cell(col: int) -> str:
            if col >= len(r):
                raise InvalidInputError(where, f"expected at least {col + 1} columns, got "
                                        f"{len(r)}")
            return r[col]

        c0 = _number(cell(ci), where, names[0])
        c1 = _number(cell(cj), where, names[1])
        if kind == "geo":
            _check_latlon(c0, c1, where)
        sid: SiteId | None = None
        if id_col is not None:
            sid = _csv_id(cell(id_col))
            if sid == "":
                raise InvalidInputError(where, "empty id")
        alt = _optional(cell(alt_col), where, "alt_m") if alt_col is not None else math.nan
        hold = math.nan
        if hold_col is not None:
            hold = _optional(cell(hold_col), where, "hold_s")
            _check_hold(hold, where)
        return c0, c1, sid, alt, hold

    for k, (line, r) in enumerate(body):
        where = f"{name}:{line}"
        out.add(k, where, functools.partial(read, r, where))
    return out.table(name, id_col is not None, alt_col is not None, hold_col is not None)


def read_csv_sites(path: Path) -> SiteTable:
    """A CSV of sites.

    With a header (case-insensitive): ``lat``/``latitude`` and ``lon``/``lng``/
    ``longitude`` columns give geographic sites, ``x`` and ``y`` planar ones; optional
    ``id``, ``alt_m`` (metres above home) and ``hold_s`` columns; a header naming neither
    pair reads its first two columns as x, y. Without a header the first two columns
    are x, y. Every error names ``file:line``.
    """
    with _open_text(path) as fh:
        return _csv_table(fh, path.name, None)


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


def _feature_id(f: object) -> object:
    if not isinstance(f, dict):
        return None
    props = f.get("properties")
    return (props if isinstance(props, dict) else {}).get("id", f.get("id"))


def _geojson_table(text: str, name: str, rejects: list[Rejection] | None,
                   check: SiteCheck | None = None) -> SiteTable:
    """The GeoJSON reader of :func:`read_geojson_sites` (``rejects`` None: strict) and of
    :func:`parse_sites` (lenient: bad features go to ``rejects``)."""
    import geojson

    try:
        # The positions from json itself: geojson's reader rounds them to 6 decimals
        # (about 0.1 m). Geometries go through geojson one by one (below), so that one
        # bad feature is that feature's error, not the file's.
        raw = json.loads(text)
    except ValueError as exc:
        raise InvalidInputError(name, f"not JSON: {exc}") from None
    kind = raw.get("type") if isinstance(raw, dict) else type(raw).__name__
    feats = raw.get("features") if isinstance(raw, dict) else None
    if kind != "FeatureCollection":
        raise InvalidInputError(name, f"expected a GeoJSON FeatureCollection of "
                                f"Point features, got {kind!r}")
    if not isinstance(feats or [], list):
        raise InvalidInputError(name, f"features must be an array, got "
                                f"{type(feats).__name__}")
    if not feats:
        raise InvalidInputError(name, "the FeatureCollection has no features")
    out = _Rows("geo", rejects, check)
    any_alt = any_hold = False

    def read(k: int, where: str) -> tuple[float, float, SiteId | None, float, float]:
        f = feats[k]
        raw_geom = f.get("geometry") if isinstance(f, dict) else None
        got = raw_geom.get("type") if isinstance(raw_geom, dict) else raw_geom
        try:
            geom = geojson.GeoJSON.to_instance(raw_geom, strict=True) if got == "Point" \
                else None
        except (ValueError, TypeError, AttributeError) as exc:
            raise InvalidInputError(where, f"invalid Point: {exc}") from None
        if not isinstance(geom, geojson.Point):
            raise InvalidInputError(where, f"expected a Point geometry, got {got!r}")
        if not geom.is_valid:
            raise InvalidInputError(where, f"invalid Point: {geom.errors()}")
        assert isinstance(raw_geom, dict)  # geojson made a Point of it
        pos = raw_geom["coordinates"]
        lon = _json_number(pos[0], where, "longitude")
        lat = _json_number(pos[1], where, "latitude")
        if math.isnan(lon) or math.isnan(lat):
            raise InvalidInputError(where, "a Point needs a longitude and a latitude")
        _check_latlon(lat, lon, where)
        props = f.get("properties") or {}
        if not isinstance(props, dict):
            raise InvalidInputError(where, "properties must be an object")
        sid = props.get("id", f.get("id"))
        if sid is not None and (isinstance(sid, bool) or not isinstance(sid, int | str)):
            raise InvalidInputError(where, f"id must be a string or an integer, got {sid!r}")
        alt = _json_number(props.get("alt_m"), where, "alt_m")
        hold = _json_number(props.get("hold_s"), where, "hold_s")
        if not math.isnan(hold):
            _check_hold(hold, where)
        return lat, lon, sid, alt, hold

    wheres = [f"{name}:features[{k}]" for k in range(len(feats))]
    kept: list[int] = []
    for k, where in enumerate(wheres):
        before = len(out.coords)
        out.add(k, where, functools.partial(read, k, where))
        if len(out.coords) > before:
            kept.append(k)
            any_alt = any_alt or not math.isnan(out.alt[-1])
            any_hold = any_hold or not math.isnan(out.hold[-1])
    if out.ids and len(out.ids) != len(out.coords):
        # Ids on some features only: the ones without are rejected (strict: the first).
        idless = [k for k in kept if _feature_id(feats[k]) is None]
        for k in idless:
            out.reject(InvalidInputError(wheres[k], "some features have an id and this "
                                         "one has none"), k)
        assert out.rejects is not None
        out.rejects.sort(key=lambda r: -1 if r.row is None else r.row)
        gone = set(idless)
        keep = [i for i, k in enumerate(kept) if k not in gone]
        out.coords = [out.coords[i] for i in keep]
        out.alt = [out.alt[i] for i in keep]
        out.hold = [out.hold[i] for i in keep]
    return out.table(name, bool(out.ids), any_alt, any_hold)


def read_geojson_sites(path: Path) -> SiteTable:
    """A GeoJSON FeatureCollection of Point features: geographic sites.

    A feature's ``properties.id`` (else its ``id`` member) names it; optional
    ``properties.alt_m`` (metres above home) and ``properties.hold_s``. A point's third
    coordinate is not read: RFC 7946 makes it a height above the ellipsoid, not above
    home. Errors name ``file:features[k]``.
    """
    with _open_text(path) as fh:
        return _geojson_table(fh.read(), path.name, None)


def parse_sites(text: str, fmt: Literal["auto", "csv", "geojson"] = "auto", *,
                name: str = "upload", lenient: bool = False,
                check: SiteCheck | None = None) -> tuple[SiteTable, list[Rejection]]:
    """Read CSV or GeoJSON sites from ``text`` (an upload) with the readers of
    :func:`read_sites` (same rules, same messages; ``name`` stands for the file name).

    ``fmt="auto"``: GeoJSON when the first non-space character is ``{``, else CSV.
    ``lenient``: a bad row (a bad number, a latitude out of range, missing columns, a
    duplicate id, a feature that is not a Point, ...) is skipped and recorded as a
    :class:`Rejection` instead of raising; the table holds the other rows, in order.
    File-level errors (empty, a header without sites, not JSON, not a FeatureCollection)
    raise InvalidInputError in both modes, and so does a lenient read with no valid row
    (naming the first rejection). Strict (the default) raises at the first bad row, and
    the rejections are always empty. ``check``: see :data:`SiteCheck` (the service
    passes its request schema's site validation, so a site it would refuse is
    rejected here with its message).
    """
    if fmt not in ("auto", "csv", "geojson"):
        raise InvalidInputError("format", f"unknown format {fmt!r}; valid: auto, csv, "
                                "geojson")
    text = text.removeprefix("\ufeff")
    if fmt == "auto":
        fmt = "geojson" if text.lstrip().startswith("{") else "csv"
    rejects: list[Rejection] | None = [] if lenient else None
    if fmt == "geojson":
        table = _geojson_table(text, name, rejects, check)
    else:
        # newline="": the csv module sees every line end (\r, \n, \r\n) itself.
        table = _csv_table(io.StringIO(text, newline=""), name, rejects, check)
    return table, rejects or []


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
