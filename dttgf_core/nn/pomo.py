"""POMO (Kwon et al., NeurIPS 2020): attention encoder-decoder, multi-start rollouts.

The architecture follows the POMO TSP model (attention encoder with instance
norm, a decoder whose query is the first plus the last node, single-head
pointer scores clipped by C·tanh). Only the size is ours: the defaults are
3 layers instead of 6 so that training on two CPU cores is practical.

Inference (:func:`pomo_tours`, POMO's x8 augmentation and one greedy rollout
per start node) lives here beside the network; training is in ``train.py``.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from torch.nn import functional as F  # noqa: N812 (torch's own idiom)

from dttgf_core.nn.config import POMO_VERSION as VERSION

__all__ = ["POMO", "VERSION", "augment8", "pomo_tours", "tour_lengths"]


class _InstanceNorm(nn.Module):
    """Normalises every feature over the nodes of each instance (POMO's choice)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.norm = nn.InstanceNorm1d(dim, affine=True, track_running_stats=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(x.transpose(1, 2)).transpose(1, 2)


class _EncoderLayer(nn.Module):
    def __init__(self, dim: int, heads: int, ff_dim: int) -> None:
        super().__init__()
        self.heads = heads
        self.qkv = nn.Linear(dim, 3 * dim, bias=False)
        self.combine = nn.Linear(dim, dim)
        self.norm1 = _InstanceNorm(dim)
        self.ff = nn.Sequential(nn.Linear(dim, ff_dim), nn.ReLU(), nn.Linear(ff_dim, dim))
        self.norm2 = _InstanceNorm(dim)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b, n, d = x.shape
        q, k, v = self.qkv(x).view(b, n, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)
        att = F.scaled_dot_product_attention(q, k, v).transpose(1, 2).reshape(b, n, d)
        x = self.norm1(x + self.combine(att))
        return self.norm2(x + self.ff(x))


class POMO(nn.Module):
    """Tours for batches of instances in [0, 1]^2.

    Args:
        embed_dim, heads, layers, ff_dim: encoder size.
        clip: the C of the pointer's C·tanh logit clipping.
    """

    def __init__(self, embed_dim: int = 128, heads: int = 8, layers: int = 3,
                 ff_dim: int = 512, clip: float = 10.0) -> None:
        super().__init__()
        if embed_dim % heads:
            raise ValueError(f"embed_dim {embed_dim} is not a multiple of heads {heads}")
        self.embed_dim, self.heads, self.clip = embed_dim, heads, clip
        self.embed = nn.Linear(2, embed_dim)
        self.encoder = nn.ModuleList(_EncoderLayer(embed_dim, heads, ff_dim)
                                     for _ in range(layers))
        self.wq_first = nn.Linear(embed_dim, embed_dim, bias=False)
        self.wq_last = nn.Linear(embed_dim, embed_dim, bias=False)
        self.wkv = nn.Linear(embed_dim, 2 * embed_dim, bias=False)
        self.combine = nn.Linear(embed_dim, embed_dim)

    def encode(self, coords: torch.Tensor) -> torch.Tensor:
        """coords float32 (B, n, 2) -> node embeddings float32 (B, n, d)."""
        h = self.embed(coords)
        for layer in self.encoder:
            h = layer(h)
        return h

    def rollout(self, coords: torch.Tensor, starts: torch.Tensor, greedy: bool,
                generator: torch.Generator | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """Builds one tour per (instance, start node).

        Args:
            coords: float32 (B, n, 2).
            starts: int64 (P,), the first node of each of the P rollouts.
            greedy: argmax decoding (inference) or sampling (training).
        Returns:
            tours int64 (B, P, n) and the summed log-probabilities float32 (B, P)
            of the sampled choices (the fixed first node contributes nothing).
        """
        b, n, _ = coords.shape
        p = starts.shape[0]
        d, hd = self.embed_dim, self.heads
        h = self.encode(coords)
        k, v = self.wkv(h).view(b, n, 2, hd, d // hd).permute(2, 0, 3, 1, 4)  # (B, H, n, dh)
        q_last_all = self.wq_last(h)
        h_t = h.transpose(1, 2)  # (B, d, n)
        bi = torch.arange(b, device=coords.device)[:, None]
        cur = starts[None, :].expand(b, p)
        q_first = self.wq_first(h[bi, cur])
        mask = torch.zeros(b, p, n, device=coords.device)
        bp = (bi, torch.arange(p, device=coords.device)[None, :])
        mask[bp[0], bp[1], cur] = -math.inf
        tours = [cur]
        logp = torch.zeros(b, p, device=coords.device)
        scale = 1.0 / math.sqrt(d)
        for _ in range(n - 1):
            q = (q_first + q_last_all[bi, cur]).view(b, p, hd, d // hd).transpose(1, 2)
            att = F.scaled_dot_product_attention(q, k, v, attn_mask=mask[:, None])
            g = self.combine(att.transpose(1, 2).reshape(b, p, d))
            score = self.clip * torch.tanh(torch.bmm(g, h_t) * scale) + mask
            if greedy:
                cur = score.argmax(dim=2)
            else:
                log_probs = F.log_softmax(score, dim=2)
                cur = torch.multinomial(log_probs.exp().view(b * p, n), 1,
                                        generator=generator).view(b, p)
                logp = logp + log_probs.gather(2, cur[:, :, None]).squeeze(2)
            mask = mask.clone() if not greedy else mask
            mask[bp[0], bp[1], cur] = -math.inf
            tours.append(cur)
        return torch.stack(tours, dim=2), logp


def tour_lengths(coords: torch.Tensor, tours: torch.Tensor) -> torch.Tensor:
    """coords (B, n, 2), tours int64 (B, P, n) -> closed-tour lengths (B, P)."""
    b, p, n = tours.shape
    pts = coords[:, None].expand(b, p, n, 2).gather(2, tours[..., None].expand(b, p, n, 2))
    return (pts - pts.roll(-1, dims=2)).norm(dim=3).sum(dim=2)


def augment8(coords: torch.Tensor, folds: int = 8) -> torch.Tensor:
    """The first ``folds`` of POMO's 8 symmetries of the unit square, stacked.

    coords (B, n, 2) -> (folds·B, n, 2), fold-major.
    """
    x, y = coords[..., :1], coords[..., 1:]
    variants = [(x, y), (y, x), (1 - x, y), (y, 1 - x), (x, 1 - y), (1 - y, x),
                (1 - x, 1 - y), (1 - y, 1 - x)]
    return torch.cat([torch.cat(v, dim=2) for v in variants[:folds]], dim=0)


@torch.no_grad()
def pomo_tours(model: POMO, coords: torch.Tensor, folds: int = 8,
               starts: int | None = None) -> torch.Tensor:
    """Best tour over ``folds`` augmentations x ``starts`` greedy rollouts.

    coords float32 (B, n, 2) -> int64 (B, n).
    """
    model.eval()
    b, n, _ = coords.shape
    p = n if starts is None else min(starts, n)
    # Evenly spread start nodes when fewer than n are asked for.
    start_ids = torch.linspace(0, n - 1, p, device=coords.device).round().long()
    aug = augment8(coords, folds)
    tours, _ = model.rollout(aug, start_ids, greedy=True)
    # Lengths on the original coordinates (the symmetries preserve them).
    lengths = tour_lengths(coords.repeat(folds, 1, 1), tours)
    lengths = lengths.view(folds, b, p).permute(1, 0, 2).reshape(b, folds * p)
    tours = tours.view(folds, b, p, n).permute(1, 0, 2, 3).reshape(b, folds * p, n)
    best = lengths.argmin(dim=1)
    return tours[torch.arange(b, device=coords.device), best]
