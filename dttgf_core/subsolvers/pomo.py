"""`pomo`: the POMO attention model as a one-stage sub-solver (paper: |Vsub| = 100).

Our weights are trained in-house on uniform TSP-50 by ``dttgf train pomo``
(``dttgf_core/data/checkpoints/pomo/``: config, curve and checkpoint). Every
sub-graph of a chunk is solved in one batched forward pass per ``batch_size``
sub-graphs: ``augment`` symmetries x ``starts`` greedy rollouts, best kept.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from dttgf_core.sampling import SubgraphBatch

from dttgf_core.nn.config import POMO_VERSION as VERSION
from dttgf_core.params import bounded, build_params, host_only
from dttgf_core.subsolvers.base import SUBSOLVERS
from dttgf_core.subsolvers.learned import (
    LearnedParamsMixin,
    checkpoint_version,
    load_model,
    require_torch,
    trivial_tours,
)

CHECKPOINT = "pomo/pomo.pt"


@dataclass(frozen=True)
class PomoParams(LearnedParamsMixin):
    """augment: POMO's symmetries used (1..8). starts: greedy rollouts per symmetry
    (None: one from every node, as in POMO). batch_size: sub-graphs per forward pass.
    checkpoint: a file from ``dttgf train pomo`` (None: the bundled weights).
    device: cpu | cuda | auto (None: the process default, ``DTTGF_TORCH_DEVICE``
    in workers). threads: torch intra-op threads (None: OMP_NUM_THREADS)."""

    augment: int = bounded(8, default=8)
    starts: int | None = bounded(200, default=None)
    batch_size: int = bounded(128, default=64)
    checkpoint: str | None = host_only(default=None)
    device: str | None = host_only(default=None)
    threads: int | None = host_only(default=None)
    subgraph_size: int = bounded(200, default=100)

    def __post_init__(self) -> None:
        if not 1 <= self.augment <= 8:
            raise ValueError(f"augment must be in 1..8, got {self.augment}")
        if self.starts is not None and self.starts < 1:
            raise ValueError(f"starts must be >= 1, got {self.starts}")
        self.check_common()


class Pomo:
    name = "pomo"

    def __init__(self, params: PomoParams) -> None:
        self.params = params
        self.subgraph_size = params.subgraph_size
        require_torch(self.name)
        self.version = checkpoint_version(VERSION, params.checkpoint, CHECKPOINT)

    def solve_tours(self, batch: SubgraphBatch, seed: int) -> np.ndarray:
        """int32 (k, s) sub-tours; greedy decoding, so ``seed`` is unused."""
        import torch

        from dttgf_core.nn.pomo import POMO, pomo_tours

        if batch.size <= 3:
            return trivial_tours(batch)
        model, dev = load_model(self.params, CHECKPOINT, "pomo", VERSION, POMO)
        out = np.empty(batch.nodes.shape, dtype=np.int32)
        step = self.params.batch_size
        with torch.inference_mode():
            for i in range(0, batch.count, step):
                x = torch.from_numpy(batch.coords[i : i + step]).float().to(dev)
                tours = pomo_tours(model, x, self.params.augment, self.params.starts)
                out[i : i + step] = tours.cpu().numpy()
        return out


@SUBSOLVERS.register("pomo", params_class=PomoParams, kind="one-stage")
def _make(**params: object) -> Pomo:
    return Pomo(build_params(PomoParams, "solver_params", params))
