"""dttgf_core: the DTTGF large-scale TSP pipeline as a library.

    >>> import numpy as np, dttgf_core
    >>> result = dttgf_core.solve(np.random.rand(1000, 2), seed=1)
    >>> result.tour, result.length, result.stats.n_unique

Solves of the same points can share their Delaunay graph and heatmap through
one cache, e.g. ``cache = dttgf_core.MemoryCache()`` passed as
``dttgf_core.solve(pts, cache=cache)`` on every call.

Attributes are resolved lazily (PEP 562) so that importing a sub-module, e.g.
``dttgf_core.decoders`` for its registry, does not pull in scipy or numba.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

_EXPORTS = {
    "MemoryCache": "dttgf_core.cache",
    "StageCache": "dttgf_core.cache",
    "Callbacks": "dttgf_core.callbacks",
    "NullCallbacks": "dttgf_core.callbacks",
    "SearchContext": "dttgf_core.callbacks",
    "TourCallbacks": "dttgf_core.callbacks",
    "DECODERS": "dttgf_core.decoders",
    "get_decoder": "dttgf_core.decoders",
    "SUBSOLVERS": "dttgf_core.subsolvers",
    "get_subsolver": "dttgf_core.subsolvers",
    "CancelledError": "dttgf_core.errors",
    "DTTGFError": "dttgf_core.errors",
    "InvalidInputError": "dttgf_core.errors",
    "ModelError": "dttgf_core.errors",
    "TooLargeError": "dttgf_core.errors",
    "UnknownNameError": "dttgf_core.errors",
    "STAGES": "dttgf_core.pipeline",
    "SolveResult": "dttgf_core.pipeline",
    "SolveStats": "dttgf_core.pipeline",
    "build_heatmap": "dttgf_core.pipeline",
    "solve": "dttgf_core.pipeline",
}

__all__ = [
    "DECODERS",
    "STAGES",
    "SUBSOLVERS",
    "Callbacks",
    "CancelledError",
    "DTTGFError",
    "InvalidInputError",
    "MemoryCache",
    "ModelError",
    "NullCallbacks",
    "SearchContext",
    "SolveResult",
    "SolveStats",
    "StageCache",
    "TooLargeError",
    "TourCallbacks",
    "UnknownNameError",
    "build_heatmap",
    "get_decoder",
    "get_subsolver",
    "solve",
]

if TYPE_CHECKING:
    from dttgf_core.cache import MemoryCache, StageCache
    from dttgf_core.callbacks import Callbacks, NullCallbacks, SearchContext, TourCallbacks
    from dttgf_core.decoders import DECODERS, get_decoder
    from dttgf_core.errors import (
        CancelledError,
        DTTGFError,
        InvalidInputError,
        ModelError,
        TooLargeError,
        UnknownNameError,
    )
    from dttgf_core.pipeline import STAGES, SolveResult, SolveStats, build_heatmap, solve
    from dttgf_core.subsolvers import SUBSOLVERS, get_subsolver


def __getattr__(name: str) -> Any:
    try:
        module = _EXPORTS[name]
    except KeyError:
        raise AttributeError(f"module 'dttgf_core' has no attribute {name!r}") from None
    return getattr(importlib.import_module(module), name)


def __dir__() -> list[str]:
    return [*__all__, "__version__"]
