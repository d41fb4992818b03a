"""`gcn`: a residual gated graph-conv edge classifier as a two-stage sub-solver.

The network (``dttgf_core.nn.gcn``) scores the k-nearest-neighbour edges of
each sub-graph; the sub-heatmap is the sigmoid of those scores, symmetrised,
and zero elsewhere. Weights: ``dttgf train gcn`` on uniform TSP-50 with
labels from our ``heuristic`` sub-solver (``dttgf_core/data/checkpoints/gcn/``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from dttgf_core.sampling import SubgraphBatch

from dttgf_core.nn.config import GCN_VERSION as VERSION
from dttgf_core.params import bounded, build_params, host_only
from dttgf_core.subsolvers.base import SUBSOLVERS
from dttgf_core.subsolvers.learned import (
    LearnedParamsMixin,
    checkpoint_version,
    load_model,
    require_torch,
)

CHECKPOINT = "gcn/gcn.pt"


@dataclass(frozen=True)
class GcnParams(LearnedParamsMixin):
    """batch_size: sub-graphs per forward pass. checkpoint: a file from
    ``dttgf train gcn`` (None: the bundled weights). device: cpu | cuda | auto
    (None: the process default). threads: torch intra-op threads."""

    batch_size: int = bounded(256, default=256)
    checkpoint: str | None = host_only(default=None)
    device: str | None = host_only(default=None)
    threads: int | None = host_only(default=None)
    subgraph_size: int = bounded(100, default=50)

    def __post_init__(self) -> None:
        self.check_common()


class Gcn:
    name = "gcn"

    def __init__(self, params: GcnParams) -> None:
        self.params = params
        self.subgraph_size = params.subgraph_size
        require_torch(self.name)
        self.version = checkpoint_version(VERSION, params.checkpoint, CHECKPOINT)

    def solve_heatmaps(self, batch: SubgraphBatch, seed: int) -> np.ndarray:
        """float64 (k, s, s) symmetric sub-heatmaps in [0, 1]; ``seed`` is unused."""
        import torch

        from dttgf_core.nn.gcn import GatedGCN, edge_heatmaps

        s = batch.size
        out = np.zeros((batch.count, s, s), dtype=np.float64)
        if s < 2:
            return out
        if s <= 3:
            # Every pair is a tour edge of the only tour.
            out[:] = 1.0
            out[:, np.arange(s), np.arange(s)] = 0.0
            return out
        model, dev = load_model(self.params, CHECKPOINT, "gcn", VERSION, GatedGCN)
        step = self.params.batch_size
        with torch.inference_mode():
            for i in range(0, batch.count, step):
                x = torch.from_numpy(batch.coords[i : i + step]).float().to(dev)
                out[i : i + step] = edge_heatmaps(model, x).double().cpu().numpy()
        return out


@SUBSOLVERS.register("gcn", params_class=GcnParams, kind="two-stage")
def _make(**params: object) -> Gcn:
    return Gcn(build_params(GcnParams, "solver_params", params))
