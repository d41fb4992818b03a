"""Partition crossover of two tours (after GPX, Whitley, Hains and Howe 2009), the merge
of ``ls``'s two walks (docs/decisions.md §31).

The union of two tours A and B over the same nodes, less the edges they share, falls
apart into components (connected by the edges only one tour has). A path of shared edges
between two nodes of the same component belongs to it. Every edge that leaves a component
is shared, so in the child a component's nodes can take their neighbours from either
parent: each keeps its degree two, and the child is a set of cycles. A component that
each parent visits as one run of consecutive nodes is GPX's feasible partition: swapping
it always leaves one cycle. Many components of two walks of local search are not (a 2-opt
move whose reversed stretch holds the other walk's changes touches the tour at two places),
yet swapping them leaves one cycle too: those are tried on the child, and kept when it
still is one (a walk over the child, O(n) a try, at most ``max_tests`` tries a merge).
The child is A with every component swapped in where B is shorter, best gain first: never
longer than A, and shorter than both parents whenever each improved parts of a common
ancestor that the other did not touch, which is what two walks do between two merges.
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
def partition_crossover(coords, a, b, out, max_tests):
    """Merge tour ``b`` into tour ``a`` by partition crossover.

    Args:
        coords: float64 (n, 2) points, or a path problem's ``(xy, mark)``
            (:func:`dttgf_core._kernels.tour.path_coords`): lengths as every search kernel
            measures them.
        a, b: int32 (n,) tours over the same nodes (a is the base, usually the shorter).
        out: int32 (n,) written with the child.
        max_tests: at most this many components that a parent visits in several runs are
            tried (each try walks the child: O(n)).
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
    # Candidates: the components in which b is shorter, best gain first (ties by number).
    # A component visited as one run by both tours can always be swapped; any other is
    # tried on the child so far and kept when the child is still one cycle.
    delta = inner_a - inner_b
    order = np.argsort(-delta, kind="mergesort")
    members = np.empty(n, dtype=np.int64)
    first = np.zeros(m + 1, dtype=np.int64)
    for c in range(m):
        first[c + 1] = first[c] + size[c]
    fill = first[:m].copy()
    for u in range(n):
        c = lab[u]
        if c >= 0:
            members[fill[c]] = u
            fill[c] += 1
    nbr = np.empty((n, 2), dtype=np.int64)
    for i in range(n):
        nbr[a[i], 0] = a[i - 1] if i > 0 else a[n - 1]
        nbr[a[i], 1] = a[i + 1] if i + 1 < n else a[0]
    saved = np.empty((n, 2), dtype=np.int64)
    gain = 0.0
    taken = 0
    tested = 0
    for t in range(m):
        c = order[t]
        if not delta[c] > GAIN_EPS:
            break
        if size[c] >= n:
            continue
        simple = entries_a[c] == 1 and entries_b[c] == 1
        if not simple:
            if tested >= max_tests:
                continue
            tested += 1
        for q in range(first[c], first[c + 1]):
            u = members[q]
            saved[u, 0] = nbr[u, 0]
            saved[u, 1] = nbr[u, 1]
            # u's edges that leave the component are shared, so its neighbours in the
            # child are its neighbours in b.
            p = pos_b[u]
            nbr[u, 0] = b[p - 1] if p > 0 else b[n - 1]
            nbr[u, 1] = b[p + 1] if p + 1 < n else b[0]
        if simple or _one_cycle(nbr, n):
            gain += delta[c]
            taken += 1
        else:
            for q in range(first[c], first[c + 1]):
                u = members[q]
                nbr[u, 0] = saved[u, 0]
                nbr[u, 1] = saved[u, 1]
    if taken == 0:
        return 0.0, m, 0
    prev = a[n - 1]
    u = a[0]
    for w in range(n):
        out[w] = u
        nxt = nbr[u, 0] if nbr[u, 0] != prev else nbr[u, 1]
        prev = u
        u = nxt
    return gain, m, taken


@nb.njit(cache=True)
def _one_cycle(nbr, n):
    """Whether the 2-regular graph ``nbr`` (int64 (n, 2), symmetric) is one cycle."""
    prev = -1
    u = 0
    for k in range(n):
        nxt = nbr[u, 0] if nbr[u, 0] != prev else nbr[u, 1]
        prev = u
        u = nxt
        if u == 0:
            return k == n - 1
    return False
