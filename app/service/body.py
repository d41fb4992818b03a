"""A plan request's JSON body, read within the limits (docs/decisions.md §19).

Building a request's models costs far more memory than its bytes: a 32 MB body of 1.86
million small sites took an API process from 85 MB to 1.5 GB before it could say the
sites were too many. So the body is first streamed through a C JSON tokenizer (ijson's
yajl2_c backend) that only counts: the elements of the top-level ``sites`` array, and
every JSON value of the body. The count stops, with a 413 naming ``sites`` (or ``body``),
as soon as it passes the limit, having read no more than that many sites; only a body
within the limits is validated into a :class:`~app.service.schemas.PlanRequest` (by
pydantic, from the bytes). Both steps run in the caller's thread: the API calls them off
its event loop.
"""

from __future__ import annotations

import ijson

from app.service.schemas import PlanRequest
from dttgf_core.errors import TooLargeError

# JSON values a site may hold: the object and its seven fields (id, lat/lon or x/y,
# alt_m, hold_s, with room to spare); the rest of a request (64 vehicle types, the
# params) fits in OTHER_VALUES.
VALUES_PER_SITE = 8
OTHER_VALUES = 10_000


def count_sites(body: bytes, max_sites: int, where: str = "a job") -> int:
    """The number of elements of the body's top-level ``sites`` array (0 when it has none
    or is not JSON: validation then says what is wrong), or TooLargeError as soon as
    they pass ``max_sites``, or the body's JSON values pass what ``max_sites`` sites and
    the rest of a request can hold."""
    max_values = max_sites * VALUES_PER_SITE + OTHER_VALUES
    depth = 0
    key: str | None = None
    in_sites = False
    n_sites = 0
    n_values = 0
    try:
        for event, value in ijson.basic_parse(body, use_float=True):
            if event == "map_key":
                if depth == 1:
                    key = value
                continue
            if event in ("end_map", "end_array"):
                depth -= 1
                if in_sites and depth == 1:
                    in_sites = False
                continue
            n_values += 1
            if in_sites and depth == 2:
                n_sites += 1
                if n_sites > max_sites:
                    raise TooLargeError(f"sites: more than {max_sites} sites, the limit for "
                                        f"{where}", field="sites")
            if n_values > max_values:
                raise TooLargeError(f"body: more than {max_values} JSON values, more than "
                                    f"{max_sites} sites and a request's other fields hold",
                                    field="body")
            if event in ("start_map", "start_array"):
                if depth == 1 and key == "sites" and event == "start_array":
                    in_sites = True
                depth += 1
    except ijson.JSONError:
        return 0
    return n_sites


def parse_plan(body: bytes, max_sites: int, where: str = "a job") -> PlanRequest:
    """The request of a JSON ``body`` with at most ``max_sites`` sites: TooLargeError
    (counted while streaming, see the module doc), else pydantic's ValidationError or the
    model."""
    if not fits_uncounted(len(body), max_sites):
        count_sites(body, max_sites, where)
    return PlanRequest.model_validate_json(body)


def fits_uncounted(n_bytes: int, max_sites: int) -> bool:
    """Whether a body of ``n_bytes`` is too short to pass the limits of
    :func:`count_sites`, so that counting can be skipped (it costs about as much as
    validating a small request). An array of k elements takes at least 2k - 1 bytes (a
    byte a value, a comma between them), and every JSON value starts at a byte of its own,
    so a body of at most 2 * ``max_sites`` bytes holds at most ``max_sites`` sites, and
    one of at most the value limit's bytes no more values than that."""
    return n_bytes <= min(2 * max_sites, max_sites * VALUES_PER_SITE + OTHER_VALUES)
