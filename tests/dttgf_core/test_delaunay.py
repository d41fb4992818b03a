import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from dttgf_core.delaunay import delaunay_graph
from dttgf_core.instance import make_instance


def _connected(g) -> bool:
    a = csr_matrix((np.ones(g.indices.shape[0]), g.indices, g.indptr), shape=(g.n, g.n))
    return connected_components(a, directed=False)[0] == 1


def test_square_with_centre_has_eight_edges():
    g = delaunay_graph(np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]], float))
    assert g.m == 8
    assert set(g.indices[g.indptr[4]:g.indptr[5]].tolist()) == {0, 1, 2, 3}


def test_collinear_points_give_the_path_in_order():
    pts = np.array([[3, 3], [0, 0], [2, 2], [1, 1], [0.5, 0.5]], float)
    unit = make_instance(pts).unit
    g = delaunay_graph(unit)
    along = np.argsort(unit[:, 0])
    expected = {tuple(sorted(p)) for p in zip(along[:-1].tolist(), along[1:].tolist(), strict=True)}
    assert set(map(tuple, g.pairs().tolist())) == expected


def test_rows_are_sorted_nearest_first_and_symmetric():
    rng = np.random.default_rng(0)
    c = rng.random((300, 2))
    g = delaunay_graph(c)
    for i in range(g.n):
        row = g.indices[g.indptr[i]:g.indptr[i + 1]]
        d = np.hypot(*(c[row] - c[i]).T)
        assert np.all(np.diff(d) >= 0)
        for j in row:
            assert i in g.indices[g.indptr[j]:g.indptr[j + 1]]
    assert g.m <= 3 * g.n - 6


def test_one_distinct_point_has_no_edge():
    inst = make_instance(np.array([[3.0, 1.0], [3.0, 1.0]]))
    g = delaunay_graph(inst.unit)
    assert g.n == 1 and g.m == 0


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 4), st.integers(0, 4)), min_size=2, max_size=25),
       st.booleans())
def test_degenerate_inputs_give_a_connected_graph(points, on_line):
    pts = np.array([(x, x if on_line else y) for x, y in points], float)
    inst = make_instance(pts)
    # A single distinct point has its own test; here every node must get an edge.
    assume(inst.n_unique > 1)
    g = delaunay_graph(inst.unit)
    assert g.n == inst.n_unique
    assert _connected(g)
    assert g.degree().min() >= 1
