"""Reading instances: TSPLIB EUC_2D, CSV (x, y columns) and Fu et al.'s line format."""

from __future__ import annotations

import csv
import gzip
from pathlib import Path
from typing import Literal, TextIO

import numpy as np

from dttgf_core.errors import InvalidInputError

Format = Literal["auto", "tsplib", "csv", "fu"]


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
    with _open_text(path) as fh:
        first = fh.readline(1 << 20)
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


def read_csv(path: Path) -> np.ndarray:
    """Columns ``x``/``y`` by header (case-insensitive), else the first two columns."""
    with _open_text(path) as fh:
        rows = [r for r in csv.reader(fh) if r and any(c.strip() for c in r)]
    if not rows:
        raise InvalidInputError(path.name, "the CSV file is empty")
    header = [c.strip().lower() for c in rows[0]]
    xi, yi = 0, 1
    try:
        float(rows[0][0])
        body = rows
    except ValueError:
        body = rows[1:]
        if "x" in header and "y" in header:
            xi, yi = header.index("x"), header.index("y")
    try:
        return np.asarray([(float(r[xi]), float(r[yi])) for r in body], dtype=np.float64)
    except (ValueError, IndexError) as exc:
        raise InvalidInputError(path.name, f"bad CSV row: {exc}") from None


def read_instance(path: str | Path, fmt: Format = "auto", instance: int = 0) -> np.ndarray:
    """Read one instance as float64 (n, 2). ``instance`` picks the line of a Fu file."""
    p = Path(path)
    if not p.is_file():
        raise InvalidInputError("INPUT", f"no such file: {p}")
    kind = detect_format(p) if fmt == "auto" else fmt
    if kind == "fu":
        return read_fu(p, instance)[0]
    if kind == "tsplib":
        return read_tsplib(p)
    if kind == "csv":
        return read_csv(p)
    raise InvalidInputError("format", f"unknown format {fmt!r}; valid: auto, tsplib, csv, fu")
