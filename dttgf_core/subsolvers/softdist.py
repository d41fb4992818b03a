"""`softdist`: the SoftDist distance prior (Xia et al., ICML 2024) as a two-stage solver.

P_ij = softmax_j(-d_ij / tau) over the k nearest neighbours j of i, with no
training. tau is a length on the *parent* instance's unit square (the SoftDist
paper tuned it on whole instances), so distances inside a re-normalised
sub-graph are scaled back by the sub-graph's scale before the softmax
(docs/decisions.md §10).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from dttgf_core.sampling import SubgraphBatch

from dttgf_core.params import bounded, build_params
from dttgf_core.subsolvers.base import SUBSOLVERS

# The SoftDist paper's tuned temperatures (n, tau).
_TAU_TABLE = ((500, 0.0066), (1000, 0.0051), (10000, 0.0018))


def default_tau(n: int) -> float:
    """tau(n): interpolated linearly in (log n, log tau) between the paper's points.

    Outside [500, 10000] the nearest segment is extended, which keeps tau
    roughly proportional to the typical edge length ~ 1/sqrt(n).
    """
    ln = np.log([p[0] for p in _TAU_TABLE])
    lt = np.log([p[1] for p in _TAU_TABLE])
    x = np.log(max(n, 2))
    seg = 0 if x <= ln[1] else 1
    slope = (lt[seg + 1] - lt[seg]) / (ln[seg + 1] - ln[seg])
    return float(np.exp(lt[seg] + slope * (x - ln[seg])))


@dataclass(frozen=True)
class SoftDistParams:
    """k: neighbours per row. tau: temperature on the parent's unit square (None: tau(n))."""

    k: int = bounded(200, default=10)
    tau: float | None = None
    subgraph_size: int = bounded(200, default=50)

    def __post_init__(self) -> None:
        if self.k < 1:
            raise ValueError(f"k must be >= 1, got {self.k}")
        if self.tau is not None and not self.tau > 0:
            raise ValueError(f"tau must be > 0, got {self.tau}")
        if self.subgraph_size < 4:
            raise ValueError(f"subgraph_size must be >= 4, got {self.subgraph_size}")


class SoftDist:
    name = "softdist"
    version = "1"

    def __init__(self, params: SoftDistParams) -> None:
        self.params = params
        self.subgraph_size = params.subgraph_size

    def solve_heatmaps(self, batch: SubgraphBatch, seed: int) -> np.ndarray:
        """float64 (k, s, s) symmetrised row-softmax heatmaps; ``seed`` is unused."""
        tau = self.params.tau if self.params.tau is not None else default_tau(batch.n_parent)
        c = batch.coords
        s = c.shape[1]
        diff = c[:, :, None, :] - c[:, None, :, :]
        d = np.sqrt((diff * diff).sum(axis=-1)) * batch.scale[:, None, None]
        idx = np.arange(s)
        d[:, idx, idx] = np.inf
        k = min(self.params.k, s - 1)
        if k < s - 1:
            kth = np.partition(d, k - 1, axis=2)[:, :, k - 1 : k]
            d = np.where(d <= kth, d, np.inf)
        logits = -d / tau
        logits -= logits.max(axis=2, keepdims=True)
        w = np.exp(logits)
        p = w / w.sum(axis=2, keepdims=True)
        # Row softmax is asymmetric; the heatmap of an undirected tour is not.
        return 0.5 * (p + p.transpose(0, 2, 1))


@SUBSOLVERS.register("softdist", params_class=SoftDistParams, kind="two-stage")
def _make(**params: object) -> SoftDist:
    return SoftDist(build_params(SoftDistParams, "solver_params", params))
