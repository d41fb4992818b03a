"""Typed fronts of the local-search kernels shared by decoders and the warm-up."""

from __future__ import annotations

import numpy as np

from dttgf_core._lazy import lazy_module
from dttgf_core.callbacks import SearchContext

_kernels = lazy_module("dttgf_core.decoders._kernels")

# Moves per kernel call: small enough that the deadline and cancel flag are
# polled every few tens of milliseconds even at n = 100k.
_CHUNK_MOVES = 20_000


def two_opt(coords: np.ndarray, tour: np.ndarray, neigh: np.ndarray,
            ctx: SearchContext | None = None, or_opt: bool = False,
            kopt: int = 0) -> np.ndarray:
    """2-opt ``tour`` to a local optimum over ``neigh``, or until ``ctx`` says stop.

    With ``or_opt`` the neighbourhood also moves segments of 1-3 nodes (Or-opt),
    with ``kopt`` >= 3 also sequential k-opt moves up to that k.

    coords float64 (n, 2); tour int32 (n,) (copied, not modified); neigh int32 (n, k).
    Returns the improved int32 (n,) tour.
    """
    if coords.dtype != np.float64 or coords.ndim != 2 or coords.shape[1] != 2:
        raise ValueError("coords must be float64 (n, 2)")
    if neigh.dtype != np.int32 or neigh.shape[0] != coords.shape[0]:
        raise ValueError("neigh must be int32 (n, k)")
    out = np.ascontiguousarray(tour, dtype=np.int32).copy()
    if out.shape != (coords.shape[0],):
        raise ValueError(f"tour has shape {out.shape}, expected ({coords.shape[0]},)")
    c = np.ascontiguousarray(coords)
    nb_ = np.ascontiguousarray(neigh)
    while True:
        moves = _kernels.two_opt(c, out, nb_, _CHUNK_MOVES, or_opt, kopt)
        if moves < _CHUNK_MOVES or (ctx is not None and ctx.should_stop()):
            return out


def tour_length(coords: np.ndarray, tour: np.ndarray) -> float:
    """Closed length of an int32 (n,) tour over float64 (n, 2) coords."""
    return float(_kernels.tour_length(np.ascontiguousarray(coords, dtype=np.float64),
                                      np.ascontiguousarray(tour, dtype=np.int32)))
