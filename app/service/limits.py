"""What clients may set in ``solver_params`` and ``decoder_params`` (docs/decisions.md §19).

The bounds live where each parameter does, as field metadata of the plug-in's params
dataclass (:func:`dttgf_core.params.bounded`, :func:`dttgf_core.params.host_only`); this
module enforces them for every client, REST and gRPC alike:

- a host-only parameter (files, devices, threads) is refused, naming it;
- every value is checked against its field's type (:func:`dttgf_core.params.build_params`,
  which also runs the plug-in's own checks);
- a number above its field's ``client_max`` is refused, naming it and the bound.
"""

from __future__ import annotations

import functools
from types import MappingProxyType
from typing import Any

from dttgf_core.errors import InvalidInputError
from dttgf_core.params import build_params, client_limits
from dttgf_core.registry import Registry


def host_only_params(cls: type | None) -> frozenset[str]:
    """The fields of ``cls`` that only the host chooses (hidden from the catalog too)."""
    if cls is None:
        return frozenset()
    return _limits(cls)[0]


def client_maxima(cls: type | None) -> dict[str, int | float]:
    """name -> the largest value a client may send, for the fields of ``cls`` with one."""
    if cls is None:
        return {}
    return dict(_limits(cls)[1])


@functools.cache
def _limits(cls: type) -> tuple[frozenset[str], MappingProxyType[str, int | float]]:
    # Once per params class: a class's fields and their metadata do not change, and every
    # submit checks its solver's and decoder's (docs/decisions.md §29).
    limits = client_limits(cls)
    return (frozenset(k for k, v in limits.items() if v.host_only),
            MappingProxyType({k: v.maximum for k, v in limits.items()
                              if v.maximum is not None}))


def check_client_params(field: str, registry: Registry[Any], name: str,
                        params: dict[str, Any] | None) -> None:
    """Validate a client's ``{field}_params`` for plug-in ``name`` of ``registry``: raises
    InvalidInputError naming ``{field}_params.<key>`` (an unknown ``name``: naming
    ``field``)."""
    cls = registry.params_class(name)  # raises UnknownNameError naming the field
    if cls is None:
        return
    values = params or {}
    where = f"{field}_params"
    hidden, maxima = _limits(cls)
    for key in sorted(set(values) & hidden):
        raise InvalidInputError(f"{where}.{key}",
                                "chosen by the server's settings, not by clients")
    build_params(cls, where, values)
    for key in sorted(values):
        value = values[key]
        top = maxima.get(key)
        if top is not None and isinstance(value, int | float) and \
                not isinstance(value, bool) and value > top:
            raise InvalidInputError(f"{where}.{key}", f"{value!r} exceeds {top:g}, the largest "
                                    f"value this service takes for {name}'s {key}")
