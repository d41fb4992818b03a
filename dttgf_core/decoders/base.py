"""The decoder protocol and registry."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from dttgf_core.callbacks import SearchContext
from dttgf_core.graph import Heatmap
from dttgf_core.registry import Registry


@runtime_checkable
class Decoder(Protocol):
    """Turns a sparse heatmap into a tour.

    ``decode`` must return a valid tour even when the context's deadline has
    already passed or the caller cancels (then the best tour found so far),
    and must give the same tour for the same seed when run on one thread.
    """

    name: str

    def decode(self, heatmap: Heatmap, coords: np.ndarray, ctx: SearchContext) -> np.ndarray:
        """coords: float64 (n, 2) on the unit square. Returns int32 (n,) permutation."""
        ...


DECODERS: Registry[Decoder] = Registry("decoder")


def grid_side(n: int) -> int:
    """Grid cells per side for nearest-point queries: about two points a cell."""
    return max(1, int(np.ceil(np.sqrt(n / 2.0))))
