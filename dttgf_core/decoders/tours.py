"""Typed fronts of the tour kernels shared by the decoders and the warm-up: sampling a tour
from weighted candidate rows, improving it by local search, and its length."""

from __future__ import annotations

import numpy as np

from dttgf_core._lazy import lazy_module
from dttgf_core.callbacks import SearchContext

_construct = lazy_module("dttgf_core.decoders._kernels.construct")
_search = lazy_module("dttgf_core.decoders._kernels.search")
_tour = lazy_module("dttgf_core._kernels.tour")

# Moves per kernel call: small enough that the deadline and cancel flag are
# polled every few tens of milliseconds even at n = 100k.
_CHUNK_MOVES = 20_000


def sample_tour(coords: np.ndarray, row_start: np.ndarray, row_end: np.ndarray,
                nbr: np.ndarray, weight: np.ndarray, start: int, grid: int,
                state: np.ndarray) -> np.ndarray:
    """A tour drawn by the sampling decoder over weighted candidate rows.

    coords float64 (n, 2) on [0, 1]^2; row_start / row_end int64 (n,): node i's slots are
    row_start[i]:row_end[i] of nbr (int32, flat) and weight (float64 >= 0, flat); grid:
    the side of the jump grid; state int64 (3,), the RNG state (advanced in place).
    Returns int32 (n,) starting at ``start``. The arrays are passed as they are (no copy),
    so padded (n, cap) rows can be given as ravelled views.
    """
    n = coords.shape[0]
    if coords.dtype != np.float64 or coords.ndim != 2 or coords.shape[1] != 2:
        raise ValueError("coords must be float64 (n, 2)")
    for name, arr in (("row_start", row_start), ("row_end", row_end)):
        if arr.dtype != np.int64 or arr.shape != (n,):
            raise ValueError(f"{name} must be int64 ({n},)")
    if nbr.dtype != np.int32 or weight.dtype != np.float64 or nbr.ndim != 1 \
            or weight.shape != nbr.shape:
        raise ValueError("nbr must be int32 (s,) and weight float64 (s,)")
    if n and (row_end.max() > nbr.shape[0] or row_start.min() < 0):
        raise ValueError("row ranges run outside nbr")
    if state.dtype != np.int64 or state.shape != (3,):
        raise ValueError("state must be int64 (3,)")
    if not 0 <= start < max(n, 1):
        raise ValueError(f"start must be in [0, {n}), got {start}")
    return _construct.sample_tour(coords, row_start, row_end, nbr, weight, start, grid,
                                  state)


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
        moves = _search.two_opt(c, out, nb_, _CHUNK_MOVES, or_opt, kopt)
        if moves < _CHUNK_MOVES or (ctx is not None and ctx.should_stop()):
            return out


def tour_length(coords: np.ndarray, tour: np.ndarray) -> float:
    """Closed length of an int32 (n,) tour over float64 (n, 2) coords."""
    return float(_tour.tour_length(np.ascontiguousarray(coords, dtype=np.float64),
                                   np.ascontiguousarray(tour, dtype=np.int32)))
