"""The spatial grid of the decoders' nearest-unvisited jumps, against brute force."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dttgf_core.decoders._kernels.grid import grid_build, grid_nearest, grid_remove


@settings(max_examples=40, deadline=None)
@given(n=st.integers(1, 200), seed=st.integers(0, 10_000), removed=st.floats(0, 0.95))
def test_grid_nearest_matches_brute_force(n, seed, removed):
    rng = np.random.default_rng(seed)
    c = rng.random((n, 2))
    g = max(1, int(np.sqrt(n / 2)))
    start, nodes, slot, alive = grid_build(c, g)
    gone = rng.random(n) < removed
    for i in np.flatnonzero(gone):
        grid_remove(c, g, start, nodes, slot, alive, i)
    q = int(rng.integers(n))
    got = grid_nearest(c, g, start, nodes, alive, q)
    left = np.flatnonzero(~gone)
    if left.size == 0:
        assert got == -1
    else:
        d = np.hypot(*(c[left] - c[q]).T)
        assert np.hypot(*(c[got] - c[q])) == pytest.approx(d.min())
