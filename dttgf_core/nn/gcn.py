"""Residual gated graph-conv edge classifier (Joshi et al. 2019; the Att-GCN backbone).

The graph is each node's k nearest neighbours (directed edges i -> j), so the
work is O(s·k) per instance rather than Joshi's dense O(s²). Layer update, with
LayerNorm in place of BatchNorm so training and inference behave alike::

    e'_ij = C e_ij + A h_i + B h_j
    h'_i  = U h_i + sum_j sigmoid(e'_ij) * V h_j / (sum_j sigmoid(e'_ij) + eps)
    h, e  = h + ReLU(LN(h')), e + ReLU(LN(e'))

The head maps each edge embedding to the logit of "edge (i, j) is in the
optimal tour". Inference (:func:`edge_heatmaps`, the symmetrised sigmoid of
those logits) lives here beside the network; training is in ``train.py``.
"""

from __future__ import annotations

import torch
from torch import nn

from dttgf_core.nn.config import GCN_VERSION as VERSION

__all__ = ["VERSION", "GatedGCN", "dense_heatmap", "edge_heatmaps", "knn", "tour_edge_labels"]


def knn(coords: torch.Tensor, k: int) -> tuple[torch.Tensor, torch.Tensor]:
    """coords (B, s, 2) -> neighbour ids int64 (B, s, k) nearest first, distances (B, s, k)."""
    d = torch.cdist(coords, coords)
    d.diagonal(dim1=1, dim2=2).fill_(float("inf"))
    dist, nbr = d.topk(k, dim=2, largest=False)
    return nbr, dist


def _gather(x: torch.Tensor, nbr: torch.Tensor) -> torch.Tensor:
    """x (B, s, h), nbr (B, s, k) -> x[b, nbr[b, i, j]] as (B, s, k, h)."""
    bi = torch.arange(x.shape[0], device=x.device)[:, None, None]
    return x[bi, nbr]


class _GatedLayer(nn.Module):
    def __init__(self, hidden: int) -> None:
        super().__init__()
        self.u, self.v = nn.Linear(hidden, hidden), nn.Linear(hidden, hidden)
        self.a, self.b = nn.Linear(hidden, hidden), nn.Linear(hidden, hidden)
        self.c = nn.Linear(hidden, hidden)
        self.norm_h, self.norm_e = nn.LayerNorm(hidden), nn.LayerNorm(hidden)

    def forward(self, h: torch.Tensor, e: torch.Tensor, nbr: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        e_new = self.c(e) + self.a(h)[:, :, None, :] + _gather(self.b(h), nbr)
        gate = torch.sigmoid(e_new)
        agg = (gate * _gather(self.v(h), nbr)).sum(2) / (gate.sum(2) + 1e-6)
        h_new = self.u(h) + agg
        return (h + torch.relu(self.norm_h(h_new)), e + torch.relu(self.norm_e(e_new)))


class GatedGCN(nn.Module):
    """Edge logits for the k-nearest-neighbour graph of instances in [0, 1]^2."""

    def __init__(self, hidden: int = 64, layers: int = 8, k: int = 12) -> None:
        super().__init__()
        self.k = k
        self.node_embed = nn.Linear(2, hidden)
        # Distance plus its rank among the node's neighbours: rank tells the
        # network "nearest" vs "12th nearest" independently of local density.
        self.edge_embed = nn.Linear(2, hidden)
        self.layers = nn.ModuleList(_GatedLayer(hidden) for _ in range(layers))
        self.head = nn.Sequential(nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1))

    def forward(self, coords: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """coords float32 (B, s, 2) -> logits float32 (B, s, k'), nbr int64 (B, s, k').

        k' = min(k, s - 1).
        """
        s = coords.shape[1]
        k = min(self.k, s - 1)
        nbr, dist = knn(coords, k)
        rank = torch.arange(k, device=coords.device, dtype=coords.dtype) / max(self.k - 1, 1)
        # Distances in units of the mean nearest-neighbour distance, which
        # keeps sub-graphs of any spread on the training scale.
        dist = dist / (dist[:, :, :1].mean(dim=1, keepdim=True) * 2.0 + 1e-9)
        e = self.edge_embed(torch.stack([dist, rank.expand_as(dist)], dim=3))
        h = self.node_embed(coords)
        for layer in self.layers:
            h, e = layer(h, e, nbr)
        return self.head(e).squeeze(3), nbr


def tour_edge_labels(tours: torch.Tensor, nbr: torch.Tensor) -> torch.Tensor:
    """tours int64 (B, s), nbr (B, s, k) -> float32 (B, s, k): 1 where i-j is a tour edge."""
    succ = torch.empty_like(tours)
    succ.scatter_(1, tours, tours.roll(-1, dims=1))
    pred = torch.empty_like(tours)
    pred.scatter_(1, tours, tours.roll(1, dims=1))
    return ((nbr == succ[:, :, None]) | (nbr == pred[:, :, None])).float()


def dense_heatmap(prob: torch.Tensor, nbr: torch.Tensor) -> torch.Tensor:
    """Per-edge probabilities (B, s, k) -> symmetric (B, s, s), zero off the k-NN graph.

    Where both i -> j and j -> i are k-NN edges the two predictions are averaged;
    where only one is, it is used as is.
    """
    b, s, _ = prob.shape
    h = prob.new_zeros(b, s, s).scatter_(2, nbr, prob)
    m = prob.new_zeros(b, s, s).scatter_(2, nbr, torch.ones_like(prob))
    return (h + h.transpose(1, 2)) / (m + m.transpose(1, 2)).clamp(min=1.0)


@torch.no_grad()
def edge_heatmaps(model: GatedGCN, coords: torch.Tensor) -> torch.Tensor:
    """coords float32 (B, s, 2) -> symmetric edge probabilities float32 (B, s, s).

    Zero off the k-nearest-neighbour graph and on the diagonal.
    """
    model.eval()
    logits, nbr = model(coords)
    return dense_heatmap(torch.sigmoid(logits), nbr)
