"""Sparse undirected edge sets and heatmaps on them.

Every graph in the pipeline (the Delaunay graph, candidate sets, heatmaps) is
an :class:`EdgeSet`: a sorted list of undirected edges plus a symmetric CSR
view whose rows are sorted nearest-first. Nothing here is ever n x n.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class EdgeSet:
    """Undirected simple graph on n nodes.

    Attributes:
        n: number of nodes.
        u, v: int32 (m,), endpoints with u < v, sorted by (u, v).
        length: float64 (m,), Euclidean edge lengths in the coordinates it was built on.
        indptr: int32 (n + 1,), CSR row pointers of the symmetric adjacency.
        indices: int32 (2m,), neighbour of each CSR slot; every row is sorted
            by distance, nearest first.
        slot_edge: int32 (2m,), the edge id of each CSR slot.
    """

    n: int
    u: np.ndarray
    v: np.ndarray
    length: np.ndarray
    indptr: np.ndarray
    indices: np.ndarray
    slot_edge: np.ndarray
    _keys: np.ndarray = field(repr=False, compare=False)

    @property
    def m(self) -> int:
        return int(self.u.shape[0])

    @classmethod
    def from_pairs(cls, n: int, pairs: np.ndarray, coords: np.ndarray) -> EdgeSet:
        """Build from int (k, 2) node pairs, dropping self-loops and repeats.

        coords: float64 (n, 2), used for edge lengths and the nearest-first row order.
        """
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        a = np.minimum(pairs[:, 0], pairs[:, 1])
        b = np.maximum(pairs[:, 0], pairs[:, 1])
        keep = a != b
        keys = np.unique(a[keep] * n + b[keep])
        u = (keys // n).astype(np.int32)
        v = (keys % n).astype(np.int32)
        length = np.hypot(*(coords[u] - coords[v]).T) if keys.size else np.zeros(0)
        m = u.shape[0]
        src = np.concatenate([u, v])
        dst = np.concatenate([v, u])
        eid = np.concatenate([np.arange(m), np.arange(m)]).astype(np.int32)
        order = np.lexsort((np.concatenate([length, length]), src))
        indptr = np.zeros(n + 1, dtype=np.int64)
        np.cumsum(np.bincount(src, minlength=n), out=indptr[1:])
        return cls(
            n=n,
            u=u,
            v=v,
            length=np.ascontiguousarray(length, dtype=np.float64),
            indptr=indptr.astype(np.int32),
            indices=np.ascontiguousarray(dst[order], dtype=np.int32),
            slot_edge=np.ascontiguousarray(eid[order], dtype=np.int32),
            _keys=keys,
        )

    def find(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Edge ids of the pairs (a[k], b[k]) in either order, -1 where absent. int64 (k,)."""
        a = np.asarray(a, dtype=np.int64)
        b = np.asarray(b, dtype=np.int64)
        keys = np.minimum(a, b) * self.n + np.maximum(a, b)
        pos = np.searchsorted(self._keys, keys)
        pos_c = np.minimum(pos, max(self.m - 1, 0))
        hit = (pos < self.m) & (self._keys[pos_c] == keys) if self.m else np.zeros(keys.shape, bool)
        return np.where(hit, pos_c, -1)

    def pairs(self) -> np.ndarray:
        """int32 (m, 2) edge endpoints."""
        return np.stack([self.u, self.v], axis=1)

    def degree(self) -> np.ndarray:
        """int32 (n,) number of neighbours per node."""
        return np.diff(self.indptr).astype(np.int32)


@dataclass(frozen=True)
class Heatmap:
    """Edge probabilities on a sparse edge set; symmetric by construction.

    Attributes:
        edges: the support. Pairs outside it have P = 0.
        p: float64 (m,), non-negative edge scores, one per edge of ``edges``.
    """

    edges: EdgeSet
    p: np.ndarray

    def __post_init__(self) -> None:
        if self.p.shape != (self.edges.m,):
            raise ValueError(f"p has shape {self.p.shape}, expected ({self.edges.m},)")

    @property
    def n(self) -> int:
        return self.edges.n

    def slot_p(self) -> np.ndarray:
        """float64 (2m,), P of every CSR slot, aligned with ``edges.indices``."""
        return np.ascontiguousarray(self.p[self.edges.slot_edge])

    def triplets(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(i, j, p) arrays of the non-zero entries with i < j, the wire format."""
        nz = self.p > 0
        return self.edges.u[nz], self.edges.v[nz], self.p[nz]


def tour_edge_ids(edges: EdgeSet, tour: np.ndarray) -> np.ndarray:
    """Edge ids of the n closed-tour edges of ``tour`` (int (n,)), -1 where not in ``edges``."""
    return edges.find(tour, np.roll(tour, -1))


def knn_lists(coords: np.ndarray, k: int) -> np.ndarray:
    """k nearest neighbours of every point, nearest first, from a k-d tree.

    coords: float64 (n, 2). Returns int32 (n, min(k, n - 1)); never a dense n x n.
    """
    from scipy.spatial import cKDTree

    n = coords.shape[0]
    k = min(k, n - 1)
    if k <= 0:
        return np.zeros((n, 0), dtype=np.int32)
    _, idx = cKDTree(coords).query(coords, k=k + 1)
    idx = np.asarray(idx).reshape(n, k + 1)
    # Row i normally starts with i itself; with coincident points it may not,
    # so drop i wherever it is and keep the first k others.
    out = np.empty((n, k), dtype=np.int32)
    self_mask = idx == np.arange(n)[:, None]
    has_self = self_mask.any(axis=1)
    # Rows without themselves lose their last (farthest) entry instead.
    self_mask[~has_self, k] = True
    out[:] = idx[~self_mask].reshape(n, k)
    return out
