"""dttgf_core: the DTTGF large-scale TSP pipeline as a library.

    >>> import numpy as np, dttgf_core
    >>> result = dttgf_core.solve(np.random.rand(1000, 2), seed=1)
    >>> result.tour, result.length
"""

from dttgf_core.callbacks import Callbacks, NullCallbacks, SearchContext
from dttgf_core.decoders import DECODERS, get_decoder
from dttgf_core.errors import (
    CancelledError,
    DTTGFError,
    InvalidInputError,
    ModelError,
    TooLargeError,
    UnknownNameError,
)
from dttgf_core.pipeline import STAGES, SolveResult, build_heatmap, solve
from dttgf_core.subsolvers import SUBSOLVERS, get_subsolver

__version__ = "0.1.0"

__all__ = [
    "DECODERS",
    "STAGES",
    "SUBSOLVERS",
    "Callbacks",
    "CancelledError",
    "DTTGFError",
    "InvalidInputError",
    "ModelError",
    "NullCallbacks",
    "SearchContext",
    "SolveResult",
    "TooLargeError",
    "UnknownNameError",
    "build_heatmap",
    "get_decoder",
    "get_subsolver",
    "solve",
]
