"""Stage 1: validate coordinates and normalise them to the unit square."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dttgf_core.errors import InvalidInputError


@dataclass(frozen=True)
class Instance:
    """A validated TSP instance.

    Attributes:
        coords: float64 (n, 2), the input coordinates as given.
        unit: float64 (n_unique, 2), the distinct points scaled into [0, 1]^2
            with the aspect ratio kept (the longer side spans [0, 1]).
        scale: input units per unit-square unit; a unit-square length times
            ``scale`` is a length in input units.
        unique_index: int32 (n,), the row of ``unit`` that each input point maps
            to. Duplicate input points share one row, so the pipeline never
            sees zero-length edges or degenerate triangles from them.
    """

    coords: np.ndarray
    unit: np.ndarray
    scale: float
    unique_index: np.ndarray

    @property
    def n(self) -> int:
        return int(self.coords.shape[0])

    @property
    def n_unique(self) -> int:
        return int(self.unit.shape[0])


def make_instance(coords: object, *, field: str = "coords") -> Instance:
    """Validate ``coords`` (array-like (n, 2), any finite range) into an :class:`Instance`.

    Raises:
        InvalidInputError: wrong shape, n < 1, or a NaN / infinite value; the
            message names the field and the first bad row.
    """
    try:
        arr = np.asarray(coords, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInputError(field, f"not a numeric array: {exc}") from None
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise InvalidInputError(field, f"expected shape (n, 2), got {arr.shape}")
    if arr.shape[0] < 1:
        raise InvalidInputError(field, "needs at least 1 point, got 0")
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise InvalidInputError(
            field, f"row {row} is not finite ({arr[row, 0]!r}, {arr[row, 1]!r}); NaN and inf "
            f"are rejected ({int(bad.sum())} bad rows)"
        )
    arr = np.ascontiguousarray(arr)
    uniq, inverse = np.unique(arr, axis=0, return_inverse=True)
    lo = uniq.min(axis=0)
    span = float((uniq.max(axis=0) - lo).max())
    # A single distinct point has no extent; any positive scale keeps lengths at 0.
    scale = span if span > 0.0 else 1.0
    unit = np.ascontiguousarray((uniq - lo) / scale)
    return Instance(
        coords=arr,
        unit=unit,
        scale=scale,
        unique_index=inverse.reshape(-1).astype(np.int32),
    )


def tour_length(coords: np.ndarray, tour: np.ndarray) -> float:
    """Closed-tour Euclidean length. coords float64 (n, 2), tour int (n,)."""
    if tour.shape[0] < 2:
        return 0.0
    p = coords[tour]
    d = np.diff(np.vstack([p, p[:1]]), axis=0)
    return float(np.sqrt((d * d).sum(axis=1)).sum())


def expand_tour(instance: Instance, unique_tour: np.ndarray) -> np.ndarray:
    """Map a tour over the distinct points back to all input points.

    Duplicates are visited right after their representative, which costs
    nothing, so the expanded tour has the same length as the unique one.

    Args:
        unique_tour: int32 (n_unique,), a permutation of the distinct points.
    Returns:
        int32 (n,), a permutation of the input rows.
    """
    return TourExpander(instance)(unique_tour)


class TourExpander:
    """:func:`expand_tour` for many tours of one instance (the best tours a search
    reports as it goes): the grouping of input rows by distinct point is computed once,
    on the first call (O(n log n)), and each call after it is O(n) gathers, with no sort.
    A call returns a fresh int32 (n,) array, so the caller's tour may change after it.
    """

    def __init__(self, instance: Instance) -> None:
        self.instance = instance
        self._rows: np.ndarray | None = None
        self._counts: np.ndarray | None = None
        self._ptr: np.ndarray | None = None

    def __call__(self, unique_tour: np.ndarray) -> np.ndarray:
        inst = self.instance
        if self._rows is None:
            # Input rows grouped by their distinct point, each group in row order.
            self._rows = np.argsort(inst.unique_index, kind="stable").astype(np.int32)
            if inst.n != inst.n_unique:
                self._counts = np.bincount(inst.unique_index, minlength=inst.n_unique)
                self._ptr = np.concatenate(([0], np.cumsum(self._counts)))
        tour = np.asarray(unique_tour, dtype=np.int64)
        if self._counts is None or self._ptr is None:
            return self._rows[tour]
        c = self._counts[tour]
        # Position j of the output, in the block of tour[k], reads group row
        # ptr[tour[k]] + (j - first output position of the block).
        shift = self._ptr[tour] - (np.cumsum(c) - c)
        return self._rows[np.repeat(shift, c) + np.arange(inst.n)]
