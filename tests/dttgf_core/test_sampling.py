import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from dttgf_core.delaunay import delaunay_graph
from dttgf_core.sampling import SamplingParams, sample_subgraphs, subgraph_count


def _sub_connected(g, nodes) -> bool:
    a = csr_matrix((np.ones(g.indices.shape[0]), g.indices, g.indptr), shape=(g.n, g.n))
    sub = a[nodes][:, nodes]
    return connected_components(sub, directed=False)[0] == 1


@pytest.mark.parametrize(("n", "size"), [(200, 50), (1000, 100), (333, 50)])
def test_covers_every_node_with_connected_subgraphs(n, size):
    rng = np.random.default_rng(n)
    c = rng.random((n, 2))
    g = delaunay_graph(c)
    b = sample_subgraphs(g, c, size)
    assert b.count >= subgraph_count(n, size, 5.0)
    assert b.nodes.shape[1] == size
    assert np.bincount(b.nodes.ravel(), minlength=n).min() >= 1
    for row in b.nodes:
        assert len(set(row.tolist())) == size
        assert _sub_connected(g, row)


def test_walk_is_nearest_first_depth_first():
    # On a path graph the DFS from the least-covered node (0) walks straight on.
    c = np.array([[i / 9, 0.0] for i in range(10)])
    g = delaunay_graph(c)
    b = sample_subgraphs(g, c, 4, SamplingParams(omega=1.0))
    assert b.nodes[0].tolist() == [0, 1, 2, 3]
    # The next walk starts at the least-covered, lowest-index node, 4, and
    # stays a contiguous run of the path.
    assert b.nodes[1][0] == 4
    run = sorted(b.nodes[1].tolist())
    assert run == list(range(run[0], run[0] + 4))


def test_count_formula():
    assert subgraph_count(500, 50, 5) == 50
    assert subgraph_count(1001, 100, 5) == 51


def test_renormalised_to_unit_square():
    rng = np.random.default_rng(1)
    c = rng.random((400, 2))
    b = sample_subgraphs(delaunay_graph(c), c, 50)
    assert np.allclose(b.coords.min(axis=1), 0.0)
    assert np.allclose(b.coords.max(axis=(1, 2)), 1.0)
    # Scaling back recovers the parent's pairwise distances.
    l = 7
    d_sub = np.hypot(*(b.coords[l, 0] - b.coords[l, 1]))
    d_par = np.hypot(*(c[b.nodes[l, 0]] - c[b.nodes[l, 1]]))
    assert d_sub * b.scale[l] == pytest.approx(d_par)


def test_small_instance_is_one_subgraph():
    c = np.random.default_rng(2).random((30, 2))
    b = sample_subgraphs(delaunay_graph(c), c, 50)
    assert b.count == 1 and sorted(b.nodes[0].tolist()) == list(range(30))


@settings(max_examples=30, deadline=None)
@given(st.integers(5, 120), st.integers(4, 30), st.integers(0, 10_000))
def test_random_sizes_cover_everything(n, size, seed):
    # n <= size is one sub-graph of the whole instance (test_small_instance_is_one_subgraph).
    assume(n > size)
    c = np.random.default_rng(seed).random((n, 2))
    g = delaunay_graph(c)
    b = sample_subgraphs(g, c, size)
    assert np.bincount(b.nodes.ravel(), minlength=n).min() >= 1
    assert b.nodes.shape[1] == size
    for row in b.nodes:
        assert len(set(row.tolist())) == b.nodes.shape[1]
        assert _sub_connected(g, row)
