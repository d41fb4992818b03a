"""optimise_route: closed routes, fixed-end paths and free-end paths."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dttgf_core._kernels import tour as ktour
from dttgf_core._kernels.rng import seed_state
from dttgf_core.callbacks import NullCallbacks, SearchContext
from dttgf_core.decoders._kernels.search import ils
from dttgf_core.decoders.ls import LSParams, alpha_candidates
from dttgf_core.delaunay import delaunay_graph
from dttgf_core.errors import InvalidInputError
from dttgf_core.routing.paths import (
    EXACT_MAX,
    exact_order,
    greedy_order,
    optimise_route,
    search_order,
)
from tests.naive import brute_force_route, is_permutation, path_length
from tests.naive import tour_length as naive_closed

MODES = [(True, False), (False, True), (False, False)]


def _length(coords, order, closed):
    return naive_closed(coords, order) if closed else path_length(coords, order)


def _route(seed, n_rows, m, grid):
    """coords float64 (n_rows, 2) in metres, on a ``grid`` x ``grid`` lattice when grid > 0
    (duplicates likely), and m distinct rows in random order."""
    rng = np.random.default_rng(seed)
    if grid:
        coords = rng.integers(0, grid, size=(n_rows, 2)).astype(np.float64) * 250.0 + 1e5
    else:
        coords = rng.random((n_rows, 2)) * 5000.0 - 1e4
    sites = rng.permutation(n_rows)[:m].astype(np.int32)
    return coords, sites


def _check_shape(out, sites, closed, fixed_end):
    assert out.dtype == np.int32 and out.shape == sites.shape
    assert sorted(out.tolist()) == sorted(sites.tolist())
    assert out[0] == sites[0]
    if fixed_end and not closed:
        assert out[-1] == sites[-1]


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 10**6), m=st.integers(1, 8), extra=st.integers(0, 4),
       grid=st.sampled_from([0, 2, 3]), mode=st.sampled_from(MODES))
def test_small_routes_are_optimal(seed, m, extra, grid, mode):
    closed, fixed_end = mode
    coords, sites = _route(seed, m + extra, m, grid)
    out = optimise_route(coords, sites, closed=closed, fixed_end=fixed_end,
                         ctx=SearchContext(seed=seed))
    _check_shape(out, sites, closed, fixed_end)
    sub = coords[sites]
    end = m - 1 if fixed_end else None
    _, best = brute_force_route(sub, 0, end, closed)
    assert _length(coords, out, closed) == pytest.approx(best, rel=1e-9, abs=1e-6)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10**6), k=st.integers(8, 9), mode=st.sampled_from(MODES))
def test_kernel_search_finds_small_optima(seed, k, mode):
    # The kernels' search itself (not the enumeration optimise_route uses at this size),
    # with every other point as a candidate and 2000 kicks.
    closed, fixed_end = mode
    rng = np.random.default_rng(seed)
    unit = rng.random((k, 2))
    order = rng.permutation(k).astype(np.int32)
    out = search_order(unit, order, closed=closed, fixed_end=fixed_end,
                       ctx=SearchContext(seed=seed, work_s=1.0), params=LSParams(k=8))
    assert is_permutation(out, k) and out[0] == order[0]
    if fixed_end and not closed:
        assert out[-1] == order[-1]
    _, best = brute_force_route(unit, int(order[0]), int(order[-1]) if fixed_end else None,
                                closed)
    assert _length(unit, out, closed) == pytest.approx(best, rel=1e-9)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10**6), m=st.integers(9, 90), grid=st.sampled_from([0, 5, 8]),
       mode=st.sampled_from(MODES))
def test_never_longer_ends_kept_duplicates_together(seed, m, grid, mode):
    closed, fixed_end = mode
    coords, sites = _route(seed, m + 5, m, grid)
    out = optimise_route(coords, sites, closed=closed, fixed_end=fixed_end,
                         ctx=SearchContext(seed=seed, work_s=0.02))
    _check_shape(out, sites, closed, fixed_end)
    before = _length(coords, sites, closed)
    assert _length(coords, out, closed) <= before * (1 + 1e-12) + 1e-9
    # Each point's rows are flown one after the other (a fixed end on the start's point
    # is the one exception: it closes the route).
    pts = [tuple(p) for p in coords[out]]
    runs = 1 + sum(pts[q] != pts[q - 1] for q in range(1, m))
    split_end = fixed_end and not closed and pts[-1] == pts[0] and m > 1
    assert runs == len(set(pts)) + (1 if split_end and len(set(pts)) > 1 else 0)


@pytest.mark.parametrize("mode", MODES)
def test_search_shortens_a_random_order_and_is_reproducible(mode):
    closed, fixed_end = mode
    coords, sites = _route(7, 400, 300, 0)
    runs = [optimise_route(coords, sites, closed=closed, fixed_end=fixed_end,
                           ctx=SearchContext(seed=3, work_s=0.1)) for _ in range(2)]
    assert np.array_equal(runs[0], runs[1])
    _check_shape(runs[0], sites, closed, fixed_end)
    # A random order over 300 uniform points is several times the optimum.
    assert _length(coords, runs[0], closed) < 0.5 * _length(coords, sites, closed)


def test_free_end_picks_its_end():
    # Points on a line, start in the middle: the best open path runs to the nearer end
    # and back to the farther one, ending there, which a fixed end elsewhere cannot.
    x = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14], dtype=np.float64)
    coords = np.stack([x * 10.0, np.zeros_like(x)], axis=1)
    rng = np.random.default_rng(0)
    rest = rng.permutation(np.delete(np.arange(15), 5))
    sites = np.concatenate([[5], rest]).astype(np.int32)
    out = optimise_route(coords, sites, closed=False, fixed_end=False,
                         ctx=SearchContext(seed=0, work_s=0.1))
    _check_shape(out, sites, False, False)
    assert path_length(coords, out) == pytest.approx(50.0 + 140.0)
    assert out[-1] == 14


@pytest.mark.parametrize("free", [False, True])
def test_fixed_edge_survives_kicks(free):
    # The ILS kernel's current tour (not only its best) keeps the fixed edge through
    # every chunk of kicks, with a generous acceptance threshold.
    rng = np.random.default_rng(11)
    k = 120
    unit = rng.random((k, 2))
    s, e = 3, 77
    mark = np.full(k + free, -1, dtype=np.int64)
    if free:
        xy = np.vstack([unit, unit[s:s + 1]])
        e = k
        mark[e] = ktour.FREE_MARK - s
    else:
        xy = unit
        mark[e] = s
    mark[s] = e
    coords = ktour.path_coords(xy, mark)
    neigh = alpha_candidates(unit, delaunay_graph(unit), 5)
    if free:
        dummy_row = np.array([s, *[v for v in range(6) if v != s][:5]], dtype=np.int32)
        neigh = np.vstack([np.hstack([np.full((k, 1), k, dtype=np.int32), neigh]),
                           dummy_row[None]])
    else:
        for a, b in ((s, e), (e, s)):
            neigh[a] = np.concatenate([[b], [v for v in neigh[a] if v != b][:4]])
    n = xy.shape[0]
    order = [v for v in rng.permutation(k).tolist() if v not in (s, e)]
    tour = np.array([s, *order, e], dtype=np.int32)
    best = tour.copy()
    best_len = float(ktour.tour_length(coords, tour))
    state = seed_state(np.int64(5), np.int64(0))
    jour = np.empty((1 << 16, 2), dtype=np.int64)
    ubuf = np.zeros(max(1 << 16, 8 * n) + 1, dtype=np.int32)
    for _ in range(20):
        _, best_len, _ = ils(coords, tour, best, best_len, neigh, 100, state, 60, True, jour,
                             0, 3, 0.5, 5, ubuf, 3)
        for t in (tour, best):
            at = int(np.flatnonzero(t == s)[0])
            assert e in (t[(at + 1) % n], t[at - 1])
    assert best_len < 0.0  # the fixed edge's bonus is in the closed length


def test_path_distance_reference_and_kernels_agree():
    rng = np.random.default_rng(2)
    unit = rng.random((6, 2))
    xy = np.vstack([unit, unit[1:2]])
    mark = np.array([-1, 6, -1, -1, -1, -1, ktour.FREE_MARK - 1], dtype=np.int64)
    coords = ktour.path_coords(xy, mark)
    tour = np.array([1, 4, 0, 2, 5, 3, 6], dtype=np.int32)
    # The path 1 4 0 2 5 3, then 0 to the dummy and the fixed edge's -FIXED_BONUS.
    want = path_length(unit, tour[:-1]) - ktour.FIXED_BONUS
    assert float(ktour.tour_length(coords, tour)) == pytest.approx(want, abs=1e-12)
    assert ktour.dist(coords, 1, 6) == pytest.approx(-ktour.FIXED_BONUS)
    assert ktour.dist(coords, 6, 2) == 0.0
    assert ktour.dist(coords, 0, 2) == pytest.approx(float(np.hypot(*(unit[0] - unit[2]))))
    plain = np.ascontiguousarray(unit)
    assert ktour.dist(plain, 0, 2) == ktour.dist(coords, 0, 2)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 10**6), k=st.integers(3, 60), mode=st.sampled_from(MODES))
def test_greedy_start_keeps_the_ends(seed, k, mode):
    closed, fixed_end = mode
    rng = np.random.default_rng(seed)
    unit = rng.random((k, 2))
    s, e = (int(v) for v in rng.choice(k, 2, replace=False))
    got = greedy_order(unit, delaunay_graph(unit), s, e if fixed_end else -1, closed=closed)
    assert is_permutation(got, k) and got[0] == s
    if fixed_end:
        assert got[-1] == e
    if not closed and not fixed_end:
        # The path drops the longer of the start's two tour edges.
        first = float(np.hypot(*(unit[got[1]] - unit[s])))
        assert first <= float(np.hypot(*(unit[got[-1]] - unit[s]))) + 1e-15


def test_exact_order_is_the_brute_force_optimum():
    rng = np.random.default_rng(4)
    unit = rng.random((EXACT_MAX, 2))
    for closed, end in ((True, -1), (False, 6), (False, -1)):
        got = exact_order(unit, 2, end, closed=closed)
        _, best = brute_force_route(unit, 2, end if end >= 0 else None, closed)
        assert got[0] == 2 and is_permutation(got, EXACT_MAX)
        assert _length(unit, got, closed) == pytest.approx(best, rel=1e-12)


def test_a_stopped_context_returns_the_input():
    class Stop(NullCallbacks):
        def should_stop(self) -> bool:
            return True

    coords, sites = _route(1, 50, 40, 0)
    out = optimise_route(coords, sites, closed=False, fixed_end=True,
                         ctx=SearchContext(callbacks=Stop()))
    assert np.array_equal(out, sites)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 10**6), m=st.integers(1, 12))
def test_all_on_one_point(seed, m):
    coords = np.full((m + 2, 2), 3.5)
    sites = np.random.default_rng(seed).permutation(m + 2)[:m].astype(np.int32)
    for closed, fixed_end in MODES:
        out = optimise_route(coords, sites, closed=closed, fixed_end=fixed_end,
                             ctx=SearchContext(seed=seed))
        _check_shape(out, sites, closed, fixed_end)


def test_bad_input_is_rejected():
    coords = np.zeros((4, 2))
    ctx = SearchContext()
    for sites in (np.array([], np.int32), np.array([0, 0], np.int32),
                  np.array([0, 4], np.int32), np.array([[0, 1]], np.int32),
                  np.array([0.0, 1.0])):
        with pytest.raises(InvalidInputError):
            optimise_route(coords, sites, closed=True, fixed_end=False, ctx=ctx)
    with pytest.raises(InvalidInputError):
        optimise_route(np.zeros((4, 3)), np.array([0, 1], np.int32), closed=True,
                       fixed_end=False, ctx=ctx)
    bad = np.zeros((4, 2))
    bad[2, 0] = np.nan
    with pytest.raises(InvalidInputError):
        optimise_route(bad, np.array([0, 2], np.int32), closed=True, fixed_end=False,
                       ctx=ctx)
