"""Helpers for the frozen per-plug-in params dataclasses.

:func:`build_params` checks every value against its field's annotation before the
dataclass's own checks run, so a wrong type is named (``decoder_params.k: expected an
integer, got 'five'``) instead of surfacing as whatever the first comparison raises.
Types are strict, as JSON has them: a number is a number (never a string or a bool), an
int is fine where a float is expected, a bool is not an int.

Fields may declare, in their ``metadata``, what a *service* lets its clients choose
(the library itself enforces neither; notebooks and the CLI may go past them):

- ``{HOST_ONLY: True}``: the host picks it (files, devices, threads); a client may not.
- ``{CLIENT_MAX: x}``: the largest value a client may send (work or memory grows with it).

:func:`client_limits` reads them; ``app/service/limits.py`` enforces them.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import types
import typing
from typing import Any, Literal, TypeVar, Union

from dttgf_core.errors import InvalidInputError

P = TypeVar("P")

HOST_ONLY = "host_only"
CLIENT_MAX = "client_max"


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
    hints = field_types(cls)
    for name in sorted(values):
        problem = type_problem(hints[name], values[name])
        if problem is not None:
            raise InvalidInputError(f"{field}.{name}", problem)
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        msg = str(exc)
        # The dataclasses' own checks start with the field's name ("k must be >= 1").
        first = msg.split(" ", 1)[0]
        raise InvalidInputError(f"{field}.{first}" if first in known else field, msg) from None


@functools.cache
def field_types(cls: type) -> dict[str, Any]:
    """Each field's resolved annotation (the modules use postponed annotations)."""
    return typing.get_type_hints(cls)


def _is_union(tp: Any) -> bool:
    return typing.get_origin(tp) in (Union, types.UnionType)


def describe_type(tp: Any) -> str:
    """``int`` -> "an integer", ``int | None`` -> "an integer or null", ..."""
    if _is_union(tp):
        parts = [describe_type(a) for a in typing.get_args(tp)]
        return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " or " + parts[-1]
    if typing.get_origin(tp) is Literal:
        vals = [repr(v) if v is not None else "null" for v in typing.get_args(tp)]
        return vals[0] if len(vals) == 1 else "one of " + ", ".join(vals)
    return {int: "an integer", float: "a number", bool: "a boolean", str: "a string",
            type(None): "null"}.get(tp, getattr(tp, "__name__", str(tp)))


def _matches(tp: Any, value: Any) -> bool:
    if tp is Any:
        return True
    if _is_union(tp):
        return any(_matches(a, value) for a in typing.get_args(tp))
    if typing.get_origin(tp) is Literal:
        return any(type(value) is type(v) and value == v for v in typing.get_args(tp))
    if tp is type(None) or tp is None:
        return value is None
    if tp is bool:
        return isinstance(value, bool)
    if tp is int:
        # numbers.Integral: numpy integers too, for library callers.
        return isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if tp is float:
        return isinstance(value, numbers.Real) and not isinstance(value, bool) and \
            math.isfinite(value)
    if tp is str:
        return isinstance(value, str)
    if isinstance(tp, type):
        return isinstance(value, tp)
    return True  # an annotation this check does not know: the dataclass decides


def type_problem(tp: Any, value: Any) -> str | None:
    """Why ``value`` does not fit the annotation ``tp`` (None when it does)."""
    if _matches(tp, value):
        return None
    got = repr(value)
    if len(got) > 60:
        got = got[:57] + "..."
    if isinstance(value, float) and not math.isfinite(value):
        return f"expected a finite number, got {got}"
    return f"expected {describe_type(tp)}, got {got}"


@dataclasses.dataclass(frozen=True)
class ClientLimit:
    """What a service lets clients send for one field (see the module doc)."""

    name: str
    host_only: bool
    maximum: float | None


def client_limits(cls: type) -> dict[str, ClientLimit]:
    """name -> :class:`ClientLimit` of every field of ``cls`` that declares one."""
    out = {}
    for f in dataclasses.fields(cls):
        md = f.metadata
        if HOST_ONLY in md or CLIENT_MAX in md:
            out[f.name] = ClientLimit(f.name, bool(md.get(HOST_ONLY, False)),
                                      md.get(CLIENT_MAX))
    return out


def bounded(maximum: float, **kw: Any) -> Any:
    """``dataclasses.field`` with a client bound: ``k: int = bounded(100, default=10)``."""
    return dataclasses.field(metadata={CLIENT_MAX: maximum}, **kw)


def host_only(**kw: Any) -> Any:
    """``dataclasses.field`` that clients of a service may not set."""
    return dataclasses.field(metadata={HOST_ONLY: True}, **kw)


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
