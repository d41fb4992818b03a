"""`insertion`: farthest insertion, the classical baseline sub-solver."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from dttgf_core.sampling import SubgraphBatch

from dttgf_core._lazy import lazy_module
from dttgf_core.params import bounded, build_params
from dttgf_core.subsolvers.base import SUBSOLVERS

_kernels = lazy_module("dttgf_core.subsolvers._kernels")


@dataclass(frozen=True)
class InsertionParams:
    subgraph_size: int = bounded(200, default=100)

    def __post_init__(self) -> None:
        if self.subgraph_size < 4:
            raise ValueError(f"subgraph_size must be >= 4, got {self.subgraph_size}")


class Insertion:
    name = "insertion"
    version = "1"

    def __init__(self, params: InsertionParams) -> None:
        self.params = params
        self.subgraph_size = params.subgraph_size

    def solve_tours(self, batch: SubgraphBatch, seed: int) -> np.ndarray:
        """int32 (k, s) sub-tours; farthest insertion is deterministic, ``seed`` is unused."""
        return _kernels.insertion_batch(np.ascontiguousarray(batch.coords))


@SUBSOLVERS.register("insertion", params_class=InsertionParams, kind="one-stage")
def _make(**params: object) -> Insertion:
    return Insertion(build_params(InsertionParams, "solver_params", params))
