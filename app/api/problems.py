"""RFC 9457 problem details: the one error body of the REST API, and its OpenAPI form.

Every error the API answers (the service's :class:`~dttgf_core.errors.DTTGFError`
hierarchy, request validation, unknown routes and methods, an unreadable body, the body
limit) is a :class:`Problem` with media type ``application/problem+json``;
:func:`problems` documents the codes an operation can answer with that schema, so the
OpenAPI document and the wire agree.
"""

from __future__ import annotations

from typing import Any

from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field

from app.service.errors import TITLES

MEDIA_TYPE = "application/problem+json"


class FieldError(BaseModel):
    """One invalid field of a request (a 422 lists every one it found)."""

    field: str = Field(description="the field's path in the request, e.g. sites[3].lat")
    message: str
    type: str = Field(description="the validator's error type, e.g. greater_than_equal")


class Problem(BaseModel):
    """An RFC 9457 problem: what went wrong, for a person (detail) and a program (status,
    field)."""

    type: str = Field("about:blank", description="always about:blank: the status says it")
    title: str = Field(description="the status code's phrase, e.g. Invalid input")
    status: int = Field(description="the HTTP status code, repeated")
    detail: str = Field(description="what went wrong, naming the field and the site")
    field: str | None = Field(None, description="the request field at fault, when one is "
                              "(e.g. sites[12].lat, vehicles[0].max_distance_m, cursor)")
    errors: list[FieldError] | None = Field(None, description="every invalid field (422 "
                                            "from validation)")


# What each status means on this API, for the OpenAPI response descriptions.
MEANINGS: dict[int, str] = {
    400: "the body could not be read (not JSON, not UTF-8, wrong content type)",
    401: "an API key is needed (Authorization: Bearer <key>) and none was sent, or the key "
         "is unknown or revoked",
    404: "no such job (or route), or its state was lost",
    405: "the path does not take this method",
    409: "the job has no result (or tour) yet, or it failed; or the first request with "
         "this Idempotency-Key is still being submitted",
    413: "the body, or the site count, exceeds the server's limit",
    415: "the body's content type is not one this operation reads",
    422: "a field is invalid: detail and field name it (and the site); or the "
         "Idempotency-Key was used with a different request",
    429: "the API key is over its request rate, or holds as many queued or running jobs "
         "or as much queued work as its limits allow; Retry-After says when to retry",
    503: "the job store is unreachable or full, the queue is full, as many synchronous "
         "solves as the server runs at once are running, or no worker is alive; "
         "Retry-After says when to retry",
}

# The header that 503s, 429s and 409s of a submit in progress carry
# (app/service/errors.py: retry_after).
RETRY_AFTER = {"Retry-After": {"description": "seconds to wait before retrying (an "
                               "estimate for a full queue)",
                               "schema": {"type": "integer", "minimum": 1}}}


def problem(status: int, detail: str, **extra: Any) -> JSONResponse:
    """The problem+json response for ``status`` (``extra``: field, errors)."""
    body = {"type": "about:blank", "title": TITLES.get(status, "Error"), "status": status,
            "detail": detail, **extra}
    return JSONResponse(body, status_code=status, media_type=MEDIA_TYPE)


def problems(*codes: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` for these error codes, each a :class:`Problem` body."""
    return {code: {"description": MEANINGS.get(code, TITLES.get(code, "error")),
                   "content": {MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/Problem"}}},
                   **({"headers": RETRY_AFTER} if code in (429, 503) else {})}
            for code in codes}


def component_schemas() -> dict[str, Any]:
    """:class:`Problem` and :class:`FieldError` as OpenAPI components (the responses of
    :func:`problems` refer to them; FastAPI registers only models that routes return)."""
    schema = Problem.model_json_schema(ref_template="#/components/schemas/{model}")
    defs = schema.pop("$defs", {})
    return {"Problem": schema, **defs}
