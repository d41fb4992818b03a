"""JSON objects that arrive as text inside another message (gRPC's ``*_json`` fields).

Bounded before and after parsing: at most :data:`MAX_JSON_BYTES` of UTF-8 and
:data:`MAX_JSON_DEPTH` levels of nesting, so a hostile text costs neither memory nor a
``RecursionError`` (Python's parser recurses once a level); every failure is an
:class:`~dttgf_core.errors.InvalidInputError` naming the field.
"""

from __future__ import annotations

import json
from typing import Any

from dttgf_core.errors import InvalidInputError

# Solver and decoder parameters are a flat object of numbers and names: far below both.
MAX_JSON_BYTES = 64 * 1024
MAX_JSON_DEPTH = 16


def json_depth(value: Any, limit: int | None = None) -> int:
    """Levels of nesting of a parsed JSON value (a scalar: 0, ``{}``/``[]``: 1), found
    without recursion; stops counting once past ``limit``."""
    depth = 0
    level = [value]
    while True:
        containers = [v for v in level if isinstance(v, (dict, list))]
        if not containers or (limit is not None and depth > limit):
            return depth
        depth += 1
        level = [c for v in containers for c in (v.values() if isinstance(v, dict) else v)]


def json_object(text: str, field: str, *, max_bytes: int = MAX_JSON_BYTES,
                max_depth: int = MAX_JSON_DEPTH) -> dict[str, Any] | None:
    """``text`` parsed as a JSON object (empty text: None)."""
    if not text:
        return None
    size = len(text.encode("utf-8", "surrogatepass"))
    if size > max_bytes:
        raise InvalidInputError(field, f"{size} bytes of JSON exceed the limit of {max_bytes}")
    try:
        val = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InvalidInputError(field, f"not JSON: {exc}") from None
    except RecursionError:
        raise InvalidInputError(field, f"JSON nested deeper than {max_depth} levels") from None
    if not isinstance(val, dict):
        raise InvalidInputError(field, "expected a JSON object")
    if json_depth(val, max_depth) > max_depth:
        raise InvalidInputError(field, f"JSON nested deeper than {max_depth} levels")
    return val
