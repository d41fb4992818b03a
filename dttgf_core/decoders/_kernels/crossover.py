"""Partition crossover of two tours (GPX, Whitley, Hains and Howe 2009), the merge of
``ls``'s two walks (docs/decisions.md §31).

The union of two tours A and B over the same nodes, less the edges they share, falls
apart into components (connected by the edges only one tour has). A path of shared edges
between two nodes of the same component belongs to it; every other shared path is outside
every component. A component that A enters exactly once and B enters exactly once is one
run of consecutive positions in each tour; both runs start and end at the same two nodes
(the edges leaving the component are shared), so either run can replace the other, in the
child, independently of every other such component. The child is A with each of those
runs replaced by B's where B's is shorter: never longer than A, and shorter than both
parents whenever each improved a different part of a common ancestor, which is what two
walks of local search do between two merges.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from dttgf_core._kernels import GAIN_EPS
from dttgf_core._kernels.tour import dist


@nb.njit(cache=True)
def _find(parent, x):
    root = x
    while parent[root] != root:
        root = parent[root]
    while parent[x] != root:
        nxt = parent[x]
        parent[x] = root
        x = nxt
    return root


@nb.njit(cache=True)
def _union(parent, x, y):
    rx = _find(parent, x)
    ry = _find(parent, y)
    if rx != ry:
        parent[rx] = ry


@nb.njit(cache=True)
def _link_unshared(t, pos_other, other, parent, differs):
    """Join the ends of every edge of tour ``t`` that tour ``other`` lacks."""
    n = t.shape[0]
    for i in range(n):
        u = t[i]
        v = t[i + 1] if i + 1 < n else t[0]
        p = pos_other[u]
        nxt = other[p + 1] if p + 1 < n else other[0]
        prv = other[p - 1] if p > 0 else other[n - 1]
        if v != nxt and v != prv:
            _union(parent, u, v)
            differs[u] = True
            differs[v] = True


@nb.njit(cache=True)
def _runs_and_lengths(coords, t, lab, entries, inner):
    """Per component: how often tour ``t`` enters it, and the length of t's edges inside."""
    n = t.shape[0]
    for i in range(n):
        u = t[i]
        c = lab[u]
        if c < 0:
            continue
        before = lab[t[i - 1] if i > 0 else t[n - 1]]
        if before != c:
            entries[c] += 1
        v = t[i + 1] if i + 1 < n else t[0]
        if lab[v] == c:
            inner[c] += dist(coords, u, v)


@nb.njit(cache=True, nogil=True)
def partition_crossover(coords, a, b, out):
    """Merge tour ``b`` into tour ``a`` by partition crossover.

    Args:
        coords: float64 (n, 2) points, or a path problem's ``(xy, mark)``
            (:func:`dttgf_core._kernels.tour.path_coords`): lengths as every search kernel
            measures them.
        a, b: int32 (n,) tours over the same nodes (a is the base, usually the shorter).
        out: int32 (n,) written with the child.
    Returns (gain, components, recombined): gain float64 = length(a) - length(child) >= 0,
    the number of components the two tours' differences form, and how many of them were
    taken from ``b``. With no component taken, ``out`` is a copy of ``a``.
    """
    n = a.shape[0]
    pos_a = np.empty(n, dtype=np.int64)
    pos_b = np.empty(n, dtype=np.int64)
    for i in range(n):
        pos_a[a[i]] = i
        pos_b[b[i]] = i
    parent = np.arange(n, dtype=np.int64)
    differs = np.zeros(n, dtype=np.bool_)
    _link_unshared(a, pos_b, b, parent, differs)
    _link_unshared(b, pos_a, a, parent, differs)

    # Components numbered 0..m-1; -1: a node whose two edges both tours share.
    lab = np.full(n, -1, dtype=np.int64)
    root_id = np.full(n, -1, dtype=np.int64)
    m = 0
    for u in range(n):
        if differs[u]:
            r = _find(parent, u)
            if root_id[r] < 0:
                root_id[r] = m
                m += 1
            lab[u] = root_id[r]
    out[:] = a
    if m == 0:
        return 0.0, 0, 0

    # A shared path between two nodes of one component belongs to it. Walk a from a
    # labelled node; such paths read the same in b (every edge on them is shared).
    i0 = 0
    while lab[a[i0]] < 0:
        i0 += 1
    last = lab[a[i0]]
    k = 1
    while k <= n:
        i = (i0 + k) % n
        if lab[a[i]] >= 0:
            last = lab[a[i]]
            k += 1
            continue
        j = k
        while lab[a[(i0 + j) % n]] < 0:
            j += 1
        if lab[a[(i0 + j) % n]] == last:
            for q in range(k, j):
                lab[a[(i0 + q) % n]] = last
        k = j

    size = np.zeros(m, dtype=np.int64)
    for u in range(n):
        if lab[u] >= 0:
            size[lab[u]] += 1
    entries_a = np.zeros(m, dtype=np.int64)
    entries_b = np.zeros(m, dtype=np.int64)
    inner_a = np.zeros(m)
    inner_b = np.zeros(m)
    _runs_and_lengths(coords, a, lab, entries_a, inner_a)
    _runs_and_lengths(coords, b, lab, entries_b, inner_b)
    take = np.zeros(m, dtype=np.bool_)
    gain = 0.0
    taken = 0
    for c in range(m):
        if (entries_a[c] == 1 and entries_b[c] == 1 and size[c] < n
                and inner_b[c] < inner_a[c] - GAIN_EPS):
            take[c] = True
            gain += inner_a[c] - inner_b[c]
            taken += 1
    if taken == 0:
        return 0.0, m, 0

    # Start at a run boundary of a, so that every component's run is met at its first node.
    s0 = 0
    while lab[a[s0]] == lab[a[s0 - 1 if s0 > 0 else n - 1]]:
        s0 += 1
    w = 0
    i = s0
    while w < n:
        u = a[i]
        c = lab[u]
        if c >= 0 and take[c]:
            # u's edge into the run is shared, so u ends b's run too: walk b inward.
            p = pos_b[u]
            step = 1 if lab[b[p + 1 if p + 1 < n else 0]] == c else n - 1
            for _ in range(size[c]):
                out[w] = b[p]
                w += 1
                p += step
                if p >= n:
                    p -= n
            i += size[c]
        else:
            out[w] = u
            w += 1
            i += 1
        if i >= n:
            i -= n
    return gain, m, taken
