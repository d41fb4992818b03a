"""Helpers for the frozen per-plug-in params dataclasses."""

from __future__ import annotations

import dataclasses
from typing import Any, TypeVar

from dttgf_core.errors import InvalidInputError

P = TypeVar("P")


def build_params(cls: type[P], field: str, values: dict[str, Any]) -> P:
    """Instantiate the params dataclass ``cls`` from a dict, naming bad keys and values."""
    if not dataclasses.is_dataclass(cls):
        raise TypeError(f"{cls!r} is not a params dataclass")
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise InvalidInputError(
            f"{field}.{unknown[0]}",
            f"unknown parameter; valid parameters are {', '.join(sorted(known))}",
        )
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(field, str(exc)) from None


def describe_params(cls: type) -> dict[str, Any]:
    """name -> default of every field, for listings such as ``GET /v1/solvers``."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
        else:
            out[f.name] = None
    return out
