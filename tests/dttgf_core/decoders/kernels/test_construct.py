"""The one sampling decoder over both row layouts, against the literal reference."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dttgf_core._kernels.rng import seed_state
from dttgf_core.decoders.base import grid_side
from dttgf_core.decoders.tours import sample_tour
from dttgf_core.delaunay import delaunay_graph
from dttgf_core.graph import Heatmap
from tests.naive import is_permutation, sample_tour_naive


def _rows(seed, n, zero_share):
    """Random points, their Delaunay heatmap with some P = 0, as CSR and as lists."""
    rng = np.random.default_rng(seed)
    c = rng.random((n, 2))
    g = delaunay_graph(c)
    p = rng.random(g.m) * (rng.random(g.m) >= zero_share)
    slot_p = Heatmap(g, p).slot_p()
    rows = [[(int(g.indices[t]), float(slot_p[t])) for t in range(g.indptr[i], g.indptr[i + 1])]
            for i in range(n)]
    return c, g, slot_p, rows


def _padded(rows, n, cap, rng):
    """The rows as (n, cap) arrays with garbage past each row's end, which must be ignored."""
    cand = rng.integers(0, n, size=(n, cap)).astype(np.int32)
    w = rng.random((n, cap)) * 10
    ncand = np.zeros(n, dtype=np.int64)
    for i, row in enumerate(rows):
        for s, (j, p) in enumerate(row):
            cand[i, s] = j
            w[i, s] = p
        ncand[i] = len(row)
    return cand, w, ncand


@settings(max_examples=40, deadline=None)
@given(n=st.integers(4, 60), seed=st.integers(0, 10**6), zero_share=st.floats(0, 1),
       stream=st.integers(0, 1000))
def test_both_layouts_draw_the_reference_tour(n, seed, zero_share, stream):
    c, g, slot_p, rows = _rows(seed, n, zero_share)
    start = stream % n
    ref_state = [int(v) for v in seed_state(seed, stream)]
    want = sample_tour_naive(c, rows, start, ref_state)
    grid = grid_side(n)

    state = seed_state(seed, stream)
    csr = sample_tour(c, g.indptr[:-1].astype(np.int64), g.indptr[1:].astype(np.int64),
                      g.indices, slot_p, start, grid, state)
    assert csr.tolist() == want
    assert state.tolist() == ref_state  # the same number of draws

    cap = max(len(r) for r in rows) + 2
    cand, w, ncand = _padded(rows, n, cap, np.random.default_rng(seed + 1))
    row_start = np.arange(n, dtype=np.int64) * cap
    state = seed_state(seed, stream)
    padded = sample_tour(c, row_start, row_start + ncand, cand.ravel(), w.ravel(), start, grid,
                         state)
    assert padded.tolist() == want
    assert padded.dtype == np.int32 and is_permutation(padded, n)


def test_rows_without_weight_fall_back_to_nearest_unvisited():
    c, g, _, rows = _rows(3, 30, 1.0)
    zero = np.zeros(g.indices.shape[0])
    tour = sample_tour(c, g.indptr[:-1].astype(np.int64), g.indptr[1:].astype(np.int64),
                       g.indices, zero, 5, grid_side(30), seed_state(0, 0))
    assert tour.tolist() == sample_tour_naive(c, rows, 5, [2, 8, 16])


@pytest.mark.parametrize("bad", ["row_start", "nbr", "weight", "state", "start"])
def test_the_front_rejects_wrong_types(bad):
    c, g, slot_p, _ = _rows(1, 10, 0.0)
    args = {"row_start": g.indptr[:-1].astype(np.int64),
            "row_end": g.indptr[1:].astype(np.int64), "nbr": g.indices, "weight": slot_p,
            "start": 0, "grid": 2, "state": seed_state(0, 0)}
    args[bad] = {"row_start": g.indptr[:-1], "nbr": g.indices.astype(np.int64),
                 "weight": slot_p.astype(np.float32), "state": np.zeros(3, np.int32),
                 "start": 10}[bad]
    with pytest.raises(ValueError, match=bad):
        sample_tour(c, **args)
