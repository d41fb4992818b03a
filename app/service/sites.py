"""Site files for clients (POST /v1/sites/parse): the library's readers
(:func:`dttgf_core.io.parse_sites`, lenient), then the request schema's own validation of
each site, so that what comes back can be sent as a PlanRequest's ``sites`` as it is, and
a site the request would refuse is refused here, with the request's words.

No gRPC counterpart: gRPC clients send sites as messages (docs/decisions.md §17).
"""

from __future__ import annotations

import math
from typing import Any, Literal

from pydantic import ValidationError

from app.service.errors import BadRequestError, UnsupportedMediaTypeError, field_path
from app.service.schemas import (
    MAX_REJECTIONS_LISTED,
    ParsedSites,
    Site,
    SiteRejection,
)
from dttgf_core.errors import TooLargeError

SiteFormat = Literal["auto", "csv", "geojson"]
# The media types of a site file; none (a bare upload) is read too.
MEDIA_TYPES = ("text/csv", "text/plain", "application/json", "application/geo+json")
# The name that rejections and errors give the upload (as a file name in a strict read).
UPLOAD = "upload"


def _check(site: dict[str, Any]) -> None:
    """The PlanRequest's validation of one site (pydantic's message, as a 422 gives it)."""
    try:
        Site(**site)
    except ValidationError as exc:
        err = exc.errors()[0]
        field = field_path(err.get("loc", ())) if err.get("loc") else "site"
        raise ValueError(f"{field}: {err.get('msg', 'invalid')}") from None


def check_media_type(content_type: str | None) -> None:
    mt = (content_type or "").split(";", 1)[0].strip().lower()
    if mt and mt not in MEDIA_TYPES:
        raise UnsupportedMediaTypeError(
            f"Content-Type {mt} is not a site file: send the file itself as the body, as "
            f"{', '.join(MEDIA_TYPES)} (not a form upload)")


def parse_upload(body: bytes, fmt: SiteFormat, *, max_sites: int) -> ParsedSites:
    """Read an uploaded site file (see the module doc). Raises InvalidInputError (422)
    for a file that holds no valid site or cannot be read at all, naming the place, and
    TooLargeError (413) for more valid sites than a job may have."""
    from dttgf_core.io import parse_sites

    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise BadRequestError(f"the body is not UTF-8 text: {exc}") from None
    table, rejections = parse_sites(text, fmt, name=UPLOAD, lenient=True, check=_check)
    if table.n > max_sites:
        raise TooLargeError(f"sites: {table.n} sites exceed the limit of {max_sites} for a job")
    a, b = ("lat", "lon") if table.kind == "geo" else ("x", "y")
    sites = []
    for i, (c0, c1) in enumerate(table.coords.tolist()):
        alt = table.altitude(i)
        hold = None if table.hold_s is None or math.isnan(table.hold_s[i]) \
            else float(table.hold_s[i])
        fields = {"id": table.ids[i] if table.ids is not None else None, a: c0, b: c1,
                  "alt_m": alt, "hold_s": hold}
        # Validated already (the check above); no second pass of pydantic.
        sites.append(Site.model_construct(**fields))
    return ParsedSites(
        kind=table.kind, n=table.n, sites=sites, n_rejected=len(rejections),
        rejected=[SiteRejection(field=r.where, row=r.row, detail=r.message)
                  for r in rejections[:MAX_REJECTIONS_LISTED]])
