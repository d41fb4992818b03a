"""The partitioned search of `ls` (docs/decisions.md §28): cells, a cell's sub-problem,
splicing a solved sub-problem back, and the whole search."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from dttgf_core.callbacks import SearchContext
from dttgf_core.decoders import get_decoder
from dttgf_core.decoders._kernels.partition import splice
from dttgf_core.decoders.ls import LSParams
from dttgf_core.decoders.partition import cells, improve_partitioned, subproblem, with_partners
from dttgf_core.delaunay import delaunay_graph
from dttgf_core.graph import Heatmap, knn_lists
from dttgf_core.instance import make_instance
from tests.naive import cell_subproblem_naive, is_permutation, tour_edges, tour_length


def _pos(tour):
    pos = np.empty(tour.shape[0], dtype=np.int64)
    pos[tour] = np.arange(tour.shape[0])
    return pos


@given(n=st.integers(1, 400), size=st.integers(1, 120), angle=st.floats(0, 7),
       seed=st.integers(0, 2**31), dup=st.booleans())
@settings(max_examples=60, deadline=None)
def test_cells_cover_every_row_once_within_the_size(n, size, angle, seed, dup):
    rng = np.random.default_rng(seed)
    pts = rng.random((n, 2))
    if dup:
        # Coincident and collinear points: a median split must still halve them.
        pts[: n // 2] = pts[0]
        pts[n // 2:, 1] = 0.5
    out = cells(pts, size, angle)
    rows = np.concatenate(out)
    assert is_permutation(rows, n)
    assert all(1 <= c.shape[0] <= size for c in out)


def _path_tour(rng, n):
    """A cycle in which nodes n - 1 and 0 are neighbours (a path closed by its fixed edge),
    rotated anywhere."""
    inner = rng.permutation(np.arange(1, n - 1))
    return np.roll(np.concatenate([[0], inner, [n - 1]]), rng.integers(n)).astype(np.int32)


@given(n=st.integers(6, 200), seed=st.integers(0, 2**31), frac=st.floats(0.05, 1.0),
       closed=st.booleans())
@settings(max_examples=120, deadline=None)
def test_subproblem_matches_a_walk_of_the_tour(n, seed, frac, closed):
    rng = np.random.default_rng(seed)
    tour = rng.permutation(n).astype(np.int32) if closed else _path_tour(rng, n)
    # Cells as a spatial cell would give them: some long runs, some isolated nodes.
    cell = np.flatnonzero(rng.random(n) < frac)
    assume(cell.shape[0] >= 1)
    got = subproblem(tour, _pos(tour), cell.astype(np.int64), closed)
    kept, pairs, exits = cell_subproblem_naive(tour, cell, None if closed else (0, n - 1))
    assert (got is None) == (len(kept) == 0)
    assume(got is not None)
    assert got is not None
    nodes, partner, is_exit = got
    # Same cyclic order, same direction (the tour's).
    at = kept.index(int(nodes[0]))
    assert nodes.tolist() == kept[at:] + kept[:at]
    got_pairs = {frozenset((int(nodes[i]), int(nodes[j]))) for i, j in enumerate(partner)
                 if j >= 0}
    assert got_pairs == pairs
    assert {int(nodes[i]) for i in np.flatnonzero(is_exit)} == exits
    assert ((partner >= 0) == np.isin(nodes, list({v for p in pairs for v in p}))).all()


def _random_fixed_respecting_cycle(m, partner, rng, moves):
    """Random 2-opt moves on the cycle 0..m-1 that keep every fixed pair adjacent."""
    cyc = list(range(m))
    for _ in range(moves):
        i, j = sorted(rng.choice(m, 2, replace=False).tolist())
        cand = cyc[:i] + cyc[i:j + 1][::-1] + cyc[j + 1:]
        adj = {frozenset((cand[k], cand[(k + 1) % m])) for k in range(m)}
        if all(partner[a] < 0 or frozenset((a, int(partner[a]))) in adj for a in range(m)):
            cyc = cand
    return np.array(cyc, dtype=np.int32)


@given(n=st.integers(8, 150), seed=st.integers(0, 2**31), frac=st.floats(0.2, 1.0),
       closed=st.booleans())
@settings(max_examples=120, deadline=None)
def test_splice_swaps_exactly_the_free_edges_of_the_cell(n, seed, frac, closed):
    rng = np.random.default_rng(seed)
    tour = rng.permutation(n).astype(np.int32) if closed else _path_tour(rng, n)
    cell = np.flatnonzero(rng.random(n) < frac).astype(np.int64)
    assume(cell.shape[0] >= 2)
    sub = subproblem(tour, _pos(tour), cell, closed)
    assume(sub is not None and sub[0].shape[0] >= 4)
    assert sub is not None
    nodes, partner, is_exit = sub
    m = nodes.shape[0]
    cyc = _random_fixed_respecting_cycle(m, partner, rng, 20)

    def free(order):
        g = [int(nodes[v]) for v in order]
        return {frozenset((g[k], g[(k + 1) % m])) for k in range(m)
                if partner[order[k]] != order[(k + 1) % m]}

    want = (tour_edges(tour) - free(np.arange(m))) | free(cyc)
    new = tour.copy()
    pos = _pos(new)
    w = splice(new, pos, nodes, cyc, partner, is_exit, np.empty(n, dtype=np.int32))
    assert w == n
    assert is_permutation(new, n) and np.array_equal(pos[new], np.arange(n))
    assert tour_edges(new) == want
    if not closed:
        assert frozenset((0, n - 1)) in tour_edges(new)


def test_with_partners_puts_the_partner_first_and_keeps_the_rest_in_order():
    neigh = np.array([[1, 2, 3], [0, 2, 3], [3, 1, 0], [2, 1, 0]], dtype=np.int32)
    partner = np.array([3, -1, 1, 0])
    out = with_partners(neigh, partner)
    assert out[0].tolist() == [3, 1, 2]
    assert out[1].tolist() == [0, 2, 3]
    assert out[2].tolist() == [1, 3, 0]
    assert out[3].tolist() == [0, 2, 1]


def _greedy(unit):
    from dttgf_core.decoders._kernels.construct import greedy_tour
    from dttgf_core.decoders.base import grid_side

    g = delaunay_graph(unit)
    order = np.argsort(g.length, kind="stable").astype(np.int64)
    return greedy_tour(unit, g.u, g.v, order, grid_side(unit.shape[0]))


@pytest.mark.parametrize("cell_size,threads", [(100, 1), (400, 1), (150, 2)])
def test_partitioned_search_gives_a_shorter_tour_over_every_node(cell_size, threads):
    unit = make_instance(np.random.default_rng(5).random((1500, 2))).unit
    start = _greedy(unit)
    p = LSParams(partition_n=0, cell_size=cell_size, partition_rounds=2, max_kicks=300,
                 threads=threads)
    out = improve_partitioned(unit, start, SearchContext(seed=1), p)
    assert is_permutation(out, 1500)
    # The greedy tour is far from a local optimum: a search that only spliced cells back
    # unchanged, or lost the long edges between cells, would not get within 2% of a
    # 2-opt local optimum of the whole tour.
    from dttgf_core.decoders.ls import descend

    two_opt = descend(unit, start, knn_lists(unit, 8), None, 0)
    assert tour_length(unit, out) < 1.02 * tour_length(unit, two_opt)
    assert tour_length(unit, out) < tour_length(unit, start)


@pytest.mark.parametrize("threads", [1, 2])
def test_partitioned_search_is_reproducible_in_deterministic_mode(threads):
    unit = make_instance(np.random.default_rng(8).random((1200, 2))).unit
    p = LSParams(partition_n=0, cell_size=300, threads=threads)

    def run():
        return improve_partitioned(unit, _greedy(unit), SearchContext(seed=3, work_s=0.3), p)

    a = run()
    assert is_permutation(a, 1200)
    assert np.array_equal(a, run())


def test_a_deadline_ends_the_partitioned_search_and_a_cancel_too():
    import time

    from dttgf_core.callbacks import NullCallbacks

    unit = make_instance(np.random.default_rng(9).random((3000, 2))).unit
    p = LSParams(partition_n=0, cell_size=300, threads=2)
    t = time.monotonic()
    out = improve_partitioned(unit, _greedy(unit), SearchContext(deadline=t + 1.0), p)
    assert is_permutation(out, 3000)
    # A deadline is polled between cells and inside each cell's search.
    assert time.monotonic() - t < 1.0 + 5.0

    class Cancel(NullCallbacks):
        def should_stop(self):
            return True

    start = _greedy(unit)
    out = improve_partitioned(unit, start, SearchContext(callbacks=Cancel()), p)
    assert np.array_equal(out, start)


def test_ls_partitions_above_partition_n_only(monkeypatch):
    import dttgf_core.decoders.partition as part

    calls: list[int] = []
    real = part.improve_partitioned

    def counted(*a, **k):
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(part, "improve_partitioned", counted)
    unit = make_instance(np.random.default_rng(2).random((600, 2))).unit
    g = delaunay_graph(unit)
    hm = Heatmap(g, np.ones(g.m))
    for pn, want in ((10_000, 0), (500, 1)):
        dec = get_decoder("ls", partition_n=pn, cell_size=200, max_kicks=100)
        tour = dec.decode(hm, unit, SearchContext(seed=0))
        assert is_permutation(tour, 600)
        assert len(calls) == want


@pytest.mark.parametrize("field,value", [("cell_size", 50), ("partition_rounds", 0),
                                         ("partition_n", -1)])
def test_partition_params_reject_bad_values_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        LSParams(**{field: value})


@given(seed=st.integers(0, 2**31), k=st.integers(4, 8))
@settings(max_examples=30, deadline=None)
def test_mend_undoes_a_damaging_move_from_the_strays_alone(seed, k):
    from dttgf_core.decoders._kernels.search import two_opt_from
    from dttgf_core.decoders.ls import descend
    from dttgf_core.decoders.partition import strays

    rng = np.random.default_rng(seed)
    unit = make_instance(rng.random((300, 2))).unit
    neigh = knn_lists(unit, k)
    opt = descend(unit, _greedy(unit), neigh, None, 0)
    # One long reversal: two edges between far-apart nodes, the kind of stray a round of
    # cells leaves.
    i, j = sorted(rng.choice(300, 2, replace=False).tolist())
    assume(j - i >= 3 and i >= 1 and j <= 298)

    def listed(a, b):
        return b in neigh[a] or a in neigh[b]

    # The move that undoes it adds the two removed edges back: they must be candidates.
    assume(listed(opt[i - 1], opt[i]) and listed(opt[j], opt[j + 1]))
    bad = opt.copy()
    bad[i:j + 1] = bad[i:j + 1][::-1].copy()
    start = strays(bad, neigh)
    assume(tour_length(unit, bad) > tour_length(unit, opt) + 1e-9)
    out = bad.copy()
    two_opt_from(unit, out, neigh, start, -1, False, 0)
    assert is_permutation(out, 300)
    # A 2-opt move at the strays' ends undoes the reversal, so one improving move exists
    # there; first improvement may then end in another local optimum than ``opt``.
    assert tour_length(unit, out) < tour_length(unit, bad) - 1e-9
    # Nothing active, nothing moves.
    same = bad.copy()
    assert two_opt_from(unit, same, neigh, np.zeros(0, dtype=np.int64), -1, True, 5) == 0
    assert np.array_equal(same, bad)


def test_strays_are_the_ends_of_edges_outside_both_neighbour_rows():
    unit = make_instance(np.random.default_rng(4).random((200, 2))).unit
    neigh = knn_lists(unit, 5)
    tour = np.random.default_rng(5).permutation(200).astype(np.int32)
    want = set()
    for a, b in zip(tour, np.roll(tour, -1), strict=True):
        if b not in neigh[a] and a not in neigh[b]:
            want |= {int(a), int(b)}
    from dttgf_core.decoders.partition import strays

    assert set(strays(tour, neigh).tolist()) == want
    # Two consecutive edges along a nearest-neighbour path are no strays.
    assert strays(np.arange(200, dtype=np.int32), np.roll(np.arange(200), -1)[:, None]
                  .astype(np.int32)).tolist() == []


@pytest.mark.parametrize("stall,want", [(None, False), (20, True)])
def test_cells_restart_only_when_asked(monkeypatch, stall, want):
    # docs/decisions.md §34: the default restarts of one walk stay out of the cells.
    from dttgf_core.decoders import ls as ls_mod

    real = ls_mod._merge_elite
    calls: list[int] = []

    def counted(*args):
        calls.append(1)
        return real(*args)

    monkeypatch.setattr(ls_mod, "_merge_elite", counted)
    unit = make_instance(np.random.default_rng(10).random((900, 2))).unit
    p = LSParams(partition_n=0, cell_size=300, restart_stall=stall)
    out = improve_partitioned(unit, _greedy(unit), SearchContext(seed=2, work_s=0.5), p)
    assert is_permutation(out, 900)
    assert bool(calls) is want
