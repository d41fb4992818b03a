"""parse_sites: sites from text, strict or lenient (per-row rejections), against the
strict file reader read_sites."""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from dttgf_core.errors import InvalidInputError
from dttgf_core.io import Rejection, SiteTable, parse_sites, read_sites

# What each kind of bad row must be rejected for (a piece of the strict reader's message).
CSV_BAD = {"not_a_number": "is not a number", "lat_range": "outside [-90, 90]",
           "missing": "expected at least", "dup": "duplicate id", "empty_id": "empty id",
           "neg_hold": "is negative", "inf": "is not finite"}
GEO_BAD = {"not_point": "expected a Point geometry", "lat_range": "outside [-90, 90]",
           "bad_number": "invalid Point", "dup": "duplicate id",
           "props": "properties must be an object", "neg_hold": "is negative",
           "bad_id": "id must be a string or an integer", "short": "invalid Point"}

lat_st = st.floats(-90, 90, allow_nan=False)
lon_st = st.floats(-180, 180, allow_nan=False)


def _strict_file(text: str, suffix: str) -> SiteTable | InvalidInputError:
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"upload{suffix}"
        path.write_text(text, encoding="utf-8")
        try:
            return read_sites(path)
        except InvalidInputError as exc:
            return exc


def _same_table(a: SiteTable, b: SiteTable) -> None:
    assert a.kind == b.kind and a.ids == b.ids
    np.testing.assert_array_equal(a.coords, b.coords)
    for name in ("alt_m", "hold_s"):
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            np.testing.assert_array_equal(x, y)


@st.composite
def csv_files(draw: st.DrawFn, bad_only: bool = False
              ) -> tuple[str, list[tuple], list[str | None]]:
    """A lat/lon CSV with an id column: its text, the good rows (id, lat, lon, alt, hold)
    and per data row the bad kind (None: good); ``bad_only``: no good row."""
    n = draw(st.integers(1, 25))
    lines = ["id,lat,lon,alt_m,hold_s"]
    good: list[tuple] = []
    kinds: list[str | None] = []
    for k in range(n):
        choices = [*([] if bad_only else [None]), *sorted(CSV_BAD)]
        if not good:
            choices.remove("dup")
        kind = draw(st.sampled_from(choices))
        sid = f"s{k}"
        lat, lon = draw(lat_st), draw(lon_st)
        alt = draw(st.one_of(st.none(), st.floats(-50, 500, allow_nan=False)))
        hold = draw(st.one_of(st.none(), st.floats(0, 60, allow_nan=False)))
        cells = [sid, repr(lat), repr(lon), "" if alt is None else repr(alt),
                 "" if hold is None else repr(hold)]
        if kind == "not_a_number":
            cells[draw(st.sampled_from([1, 2, 3, 4]))] = "abc"
        elif kind == "inf":
            cells[draw(st.sampled_from([1, 2]))] = "inf"
        elif kind == "lat_range":
            cells[1] = repr(draw(st.floats(90.001, 1e6) | st.floats(-1e6, -90.001)))
        elif kind == "missing":
            cells = cells[:draw(st.integers(1, 2))]
        elif kind == "dup":
            cells[0] = draw(st.sampled_from([g[0] for g in good]))
        elif kind == "empty_id":
            cells[0] = " "
        elif kind == "neg_hold":
            cells[4] = repr(-draw(st.floats(0.001, 100)))
        lines.append(",".join(cells))
        kinds.append(kind)
        if kind is None:
            good.append((sid, lat, lon, math.nan if alt is None else alt,
                         math.nan if hold is None else hold))
    return "\n".join(lines) + "\n", good, kinds


@settings(max_examples=150, deadline=None)
@given(csv_files())
def test_lenient_csv_keeps_the_good_rows_and_says_why_for_the_others(f) -> None:
    text, good, kinds = f
    assume(good)
    table, rejected = parse_sites(text, "csv", lenient=True)
    assert table.kind == "geo" and table.n == len(good)
    assert table.ids == [g[0] for g in good]
    np.testing.assert_array_equal(table.coords, [[g[1], g[2]] for g in good])
    assert table.alt_m is not None and table.hold_s is not None
    np.testing.assert_array_equal(table.alt_m, [g[3] for g in good])
    np.testing.assert_array_equal(table.hold_s, [g[4] for g in good])
    bad = [k for k, kind in enumerate(kinds) if kind is not None]
    assert [r.row for r in rejected] == bad
    for r in rejected:
        assert r.row is not None and r.where == f"upload:{r.row + 2}"  # header: line 1
        assert CSV_BAD[kinds[r.row]] in r.message, (kinds[r.row], r)


@settings(max_examples=150, deadline=None)
@given(csv_files(), st.sampled_from(["auto", "csv"]))
def test_strict_csv_is_the_file_reader(f, fmt) -> None:
    text, good, kinds = f
    strict = _strict_file(text, ".csv")
    try:
        table, rejected = parse_sites(text, fmt)
    except InvalidInputError as exc:
        # The same error as the file reader, and the first row a lenient read rejects.
        assert any(kinds)
        assert isinstance(strict, InvalidInputError)
        assert (exc.field, exc.message) == (strict.field.replace(".csv", ""),
                                            strict.message.replace(".csv", ""))
        if good:
            first = parse_sites(text, fmt, lenient=True)[1][0]
            assert (first.where, first.message) == (exc.field, exc.message)
        return
    assert not any(kinds) and rejected == []
    assert isinstance(strict, SiteTable)
    _same_table(table, strict)
    # With nothing to reject, lenient reads the same table.
    _same_table(parse_sites(text, fmt, lenient=True)[0], table)


@settings(max_examples=40, deadline=None)
@given(csv_files(bad_only=True))
def test_nothing_valid_raises_naming_the_first_rejection(f) -> None:
    text, good, _kinds = f
    # Drawn bad only: an assume(not good) filtered out too many files (a flaky health check).
    assert not good
    with pytest.raises(InvalidInputError, match="no valid site in upload") as err:
        parse_sites(text, lenient=True)
    assert err.value.field == "upload:2"


@st.composite
def geojson_files(draw: st.DrawFn) -> tuple[str, list[tuple], list[str | None], bool]:
    """A FeatureCollection: its text, the good features (id, lat, lon), per feature the
    bad kind (None: good; "no_id": good but without the id the others have)."""
    n = draw(st.integers(1, 20))
    with_ids = draw(st.booleans())
    feats = []
    good: list[tuple] = []
    kinds: list[str | None] = []
    for k in range(n):
        choices = [None, *sorted(GEO_BAD)]
        if not good or not with_ids:
            choices.remove("dup")
        if not with_ids:
            choices.remove("bad_id")
        if with_ids:
            choices.append("no_id")
        kind = draw(st.sampled_from(choices))
        lat, lon = draw(lat_st), draw(lon_st)
        props: object = {"id": f"f{k}"} if with_ids else {}
        geom: dict = {"type": "Point", "coordinates": [lon, lat]}
        if kind == "not_point":
            geom = {"type": "LineString", "coordinates": [[lon, lat], [0.0, 0.0]]}
        elif kind == "lat_range":
            geom["coordinates"][1] = draw(st.floats(90.001, 1e6) | st.floats(-1e6, -90.001))
        elif kind == "bad_number":
            geom["coordinates"][draw(st.sampled_from([0, 1]))] = "x"
        elif kind == "short":
            geom["coordinates"] = geom["coordinates"][:1]
        elif kind == "dup":
            props = {"id": draw(st.sampled_from([g[0] for g in good]))}
        elif kind == "props":
            props = ["not", "an", "object"]
        elif kind == "neg_hold":
            props = {**props, "hold_s": -1.5}  # type: ignore[dict-item]
        elif kind == "bad_id":
            props = {"id": draw(st.sampled_from([True, 1.5, [1], {"a": 1}]))}
        elif kind == "no_id":
            props = {}
        feats.append({"type": "Feature", "geometry": geom, "properties": props})
        kinds.append(kind)
        if kind is None:
            good.append((f"f{k}" if with_ids else None, lat, lon))
    text = json.dumps({"type": "FeatureCollection", "features": feats})
    return text, good, kinds, with_ids


@settings(max_examples=150, deadline=None)
@given(geojson_files(), st.sampled_from(["auto", "geojson"]))
def test_lenient_geojson_against_the_strict_reader(f, fmt) -> None:
    text, good, kinds, with_ids = f
    assume(good)
    table, rejected = parse_sites(text, fmt, lenient=True)
    assert table.kind == "geo" and table.n == len(good)
    assert table.ids == ([g[0] for g in good] if with_ids else None)
    np.testing.assert_array_equal(table.coords, [[g[1], g[2]] for g in good])
    assert [r.row for r in rejected] == [k for k, kind in enumerate(kinds) if kind]
    for r in rejected:
        assert isinstance(r, Rejection) and r.where == f"upload:features[{r.row}]"
        kind = kinds[r.row]
        want = "some features have an id" if kind == "no_id" else GEO_BAD[str(kind)]
        assert want in r.message, (kind, r)
    strict = _strict_file(text, ".geojson")
    if not rejected:
        assert isinstance(strict, SiteTable)
        _same_table(strict, table)
        _same_table(parse_sites(text, fmt)[0], table)
        return
    # Strict raises at the first bad feature (features without the id the others have
    # are found after the pass over all features), with the same words.
    assert isinstance(strict, InvalidInputError)
    order = [r for r in rejected if kinds[r.row] != "no_id"] or rejected
    assert (strict.field.replace(".geojson", ""), strict.message.replace(".geojson", "")) \
        == (order[0].where, order[0].message)
    with pytest.raises(InvalidInputError) as err:
        parse_sites(text, fmt)
    assert (err.value.field, err.value.message) == (order[0].where, order[0].message)


@pytest.mark.parametrize("text, needle", [
    ("", "empty"), ("  \n \n", "empty"), ("id,lat,lon\n", "header but no sites"),
    ("lat,x,y\n1,2,3\n", "latitude column needs a longitude"),
    ("{", "not JSON"), ('{"type": "Feature"}', "expected a GeoJSON FeatureCollection"),
    ('{"type": "FeatureCollection", "features": []}', "no features"),
    ('{"type": "FeatureCollection", "features": 5}', "features must be an array"),
])
def test_file_level_errors_raise_even_when_lenient(text: str, needle: str) -> None:
    for lenient in (False, True):
        with pytest.raises(InvalidInputError, match=needle) as err:
            parse_sites(text, lenient=lenient)
        assert err.value.field.startswith("upload")


def test_auto_sniffs_the_first_non_space_character_and_strips_a_bom() -> None:
    geo = '\ufeff \n {"type": "FeatureCollection", "features": [{"type": "Feature", ' \
          '"geometry": {"type": "Point", "coordinates": [8.5, 47.4]}, "properties": {}}]}'
    table, _ = parse_sites(geo, name="drop")
    assert table.kind == "geo" and table.coords.tolist() == [[47.4, 8.5]]
    table, _ = parse_sites("\ufeffx,y\n1,2\n3,4\n")
    assert table.kind == "planar" and table.n == 2
    with pytest.raises(InvalidInputError, match="format"):
        parse_sites("1,2", "tsplib")  # type: ignore[arg-type]


def test_a_check_rejects_sites_with_its_message() -> None:
    def check(site: dict) -> None:
        assert set(site) == {"id", "x", "y", "alt_m", "hold_s"}
        if site["alt_m"] is not None and site["alt_m"] > 100:
            raise ValueError("alt_m: too high")

    text = "id,x,y,alt_m\na,0,0,50\nb,1,1,500\nc,2,2,\nb,3,3,10\n"
    table, rejected = parse_sites(text, lenient=True, check=check)
    # b's first row was rejected, so the later b is no duplicate.
    assert table.ids == ["a", "c", "b"]
    assert rejected == [Rejection("upload:3", 1, "alt_m: too high")]
    with pytest.raises(InvalidInputError, match="alt_m: too high"):
        parse_sites(text, check=check)


@pytest.mark.parametrize("end", ["\n", "\r\n", "\r"])
def test_every_line_end_reads_the_same(end: str) -> None:
    text = end.join(["x,y,id", "1,2,a", "3,4,b", "5.5,-6,c"]) + end
    table, rejects = parse_sites(text, "csv")
    assert rejects == [] and table.ids == ["a", "b", "c"]
    assert np.array_equal(table.coords, np.array([[1, 2], [3, 4], [5.5, -6]]))


@given(st.text(alphabet="\r\n\x00\",0123456789xy.-", max_size=40))
@settings(max_examples=200, deadline=None)
def test_any_text_is_a_table_or_an_invalid_input_error(text: str) -> None:
    # Whatever the bytes, the reader answers with sites or a message naming the place,
    # never the csv module's own exception (found by schemathesis: "\r0").
    for lenient in (False, True):
        try:
            parse_sites(text, "csv", lenient=lenient)
        except InvalidInputError as exc:
            assert exc.field
