"""The local-search driver of `ls`: the early stop when a kick is undone."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from dttgf_core._kernels.tour import tour_length
from dttgf_core.decoders._kernels.search import local_search
from dttgf_core.graph import knn_lists
from tests.naive import tour_edges

KOPT, CHAIN = 5, 3


def _search(coords, tour, neigh, start, kick, undo_gain, sweep=False):
    """local_search from the nodes ``start`` on (a copy of) ``tour``, as ils runs it.
    Returns (tour, total gain, nodes still queued)."""
    n = tour.shape[0]
    tour = tour.copy()
    pos = np.empty(n, dtype=np.int64)
    pos[tour] = np.arange(n)
    queue = np.empty(n, dtype=np.int64)
    inq = np.zeros(n, dtype=np.bool_)
    size = 0
    for x in start:
        if not inq[x]:
            inq[x] = True
            queue[size] = x
            size += 1
    jour = np.empty((1 << 16, 2), dtype=np.int64)
    ubuf = np.zeros(max(1 << 16, 8 * n) + 1, dtype=np.int32)
    _, gain, _, left, _ = local_search(coords, tour, pos, neigh, queue, inq, 0, size, True,
                                       -1, sweep, jour, 0, ubuf, kick, undo_gain, 0, 3,
                                       KOPT, CHAIN)
    return tour, gain, left


def _local_optimum(coords, neigh, rng):
    n = coords.shape[0]
    tour = rng.permutation(n).astype(np.int32)
    none = np.empty(0, dtype=np.int64)
    while True:
        # The journal bounds one call; repeat until a whole sweep moves nothing.
        new, gain, _ = _search(coords, tour, neigh, np.arange(n), none, 0.0, sweep=True)
        tour = new
        if gain == 0.0:
            return tour


def _double_bridge(tour, i, l1, l2, l3):
    """x [B][C][D] y -> x [D][C][B] y at position i; returns (tour, the 8 end nodes as
    the pairs of the removed edges)."""
    n = tour.shape[0]
    t = np.roll(tour, -(i + 1))
    b, c, d = t[:l1], t[l1:l1 + l2], t[l1 + l2:l1 + l2 + l3]
    out = np.concatenate([d, c, b, t[l1 + l2 + l3:]]).astype(np.int32)
    x, y = int(t[n - 1]), int(t[l1 + l2 + l3])
    kick = np.array([x, b[0], b[-1], c[0], c[-1], d[0], d[-1], y], dtype=np.int64)
    return out, kick


@settings(max_examples=15, deadline=None)
@given(n=st.integers(30, 120), seed=st.integers(0, 10**6))
def test_a_kick_undone_stops_the_search_on_the_tour_from_before(n, seed):
    rng = np.random.default_rng(seed)
    coords = rng.random((n, 2))
    neigh = knn_lists(coords, 5)
    base = _local_optimum(coords, neigh, rng)
    before = tour_edges(base)
    stopped = 0
    for _ in range(20):
        third = max(1, min(30, n - 2) // 3)
        l1, l2, l3 = (int(v) for v in 1 + rng.integers(0, third, size=3))
        if l1 + l2 + l3 + 2 > n:
            continue
        kicked, kick = _double_bridge(base, int(rng.integers(n)), l1, l2, l3)
        delta = float(tour_length(coords, kicked) - tour_length(coords, base))
        early, g_early, left = _search(coords, kicked, neigh, kick, kick, delta)
        full, g_full, rest = _search(coords, kicked, neigh, kick,
                                     np.empty(0, dtype=np.int64), delta)
        assert rest == 0
        if left > 0:
            # Stopped early: the kick is undone, and the full search, which went on through
            # the rest of the queue, found nothing more.
            stopped += 1
            assert tour_edges(early) == before
            assert abs(g_early - delta) <= 1e-9
            assert tour_edges(full) == before
        else:
            assert early.tolist() == full.tolist()
            assert g_early == g_full
    assert stopped > 0
