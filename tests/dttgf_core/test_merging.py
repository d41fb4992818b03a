import numpy as np
import pytest

from dttgf_core.graph import EdgeSet
from dttgf_core.merging import HeatmapMerger, merge_heatmaps, merge_tours

# Five nodes; the graph (standing in for the Delaunay graph) has the 4-cycle
# 0-1-2-3 with chord 0-2 and the pendant edge 3-4, but not 1-3.
COORDS = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [-1, 1]], dtype=float)
GRAPH = EdgeSet.from_pairs(5, np.array([[0, 1], [1, 2], [2, 3], [3, 0], [0, 2], [3, 4]]), COORDS)


def p_of(hm, a, b):
    return hm.p[hm.edges.find(np.array([a]), np.array([b]))[0]]


def test_one_stage_merge_by_hand():
    # Sub-graph A = {0,1,2,3} with tour 0-1-3-2 (1-3 is not a graph edge);
    # sub-graph B = {0,2,3} with tour 0-2-3.
    nodes = np.array([[0, 1, 2, 3], [0, 2, 3, -1]], dtype=np.int32)
    hm_a = merge_tours(GRAPH, nodes[:1], np.array([[0, 1, 3, 2]], dtype=np.int32))
    m = HeatmapMerger(GRAPH)
    m.add_tours(nodes[:1], np.array([[0, 1, 3, 2]], dtype=np.int32))
    m.add_tours(np.array([[0, 2, 3]], dtype=np.int32), np.array([[0, 1, 2]], dtype=np.int32))
    hm = m.result()
    # S: (0,1)=1 (1,2)=1 (2,3)=2 (0,3)=2 (0,2)=2 (3,4)=0.
    # Tour uses: A: 0-1, 2-0 (1-3 dropped by the filter, 3-2); B: 0-2, 2-3, 3-0.
    assert p_of(hm, 0, 1) == pytest.approx(1 / 1)
    assert p_of(hm, 1, 2) == pytest.approx(0 / 1)
    assert p_of(hm, 2, 3) == pytest.approx(2 / 2)
    assert p_of(hm, 0, 3) == pytest.approx(1 / 2)
    assert p_of(hm, 0, 2) == pytest.approx(2 / 2)
    assert p_of(hm, 3, 4) == 0.0
    # The filter of eq. (3): nothing is stored for 1-3.
    assert hm.edges.find(np.array([1]), np.array([3]))[0] == -1
    assert p_of(hm_a, 0, 3) == 0.0


def test_two_stage_merge_by_hand():
    sub_a = np.zeros((1, 3, 3))
    sub_a[0, 0, 1] = sub_a[0, 1, 0] = 0.8   # (0,1)
    sub_a[0, 1, 2] = sub_a[0, 2, 1] = 0.4   # (1,2)
    sub_a[0, 0, 2] = sub_a[0, 2, 0] = 0.2   # (0,2)
    sub_b = np.zeros((1, 3, 3))
    sub_b[0, 0, 1] = sub_b[0, 1, 0] = 0.6   # nodes [0,2,3]: (0,2)
    sub_b[0, 1, 2] = sub_b[0, 2, 1] = 0.9   # (2,3)
    m = HeatmapMerger(GRAPH)
    m.add_heatmaps(np.array([[0, 1, 2]], dtype=np.int32), sub_a)
    m.add_heatmaps(np.array([[0, 2, 3]], dtype=np.int32), sub_b)
    hm = m.result()
    assert p_of(hm, 0, 1) == pytest.approx(0.8)
    assert p_of(hm, 1, 2) == pytest.approx(0.4)
    assert p_of(hm, 0, 2) == pytest.approx((0.2 + 0.6) / 2)
    assert p_of(hm, 2, 3) == pytest.approx(0.9)
    assert p_of(hm, 0, 3) == pytest.approx(0.0)  # in B (S = 1) with P_B = 0


def test_shape_mismatch_is_rejected():
    with pytest.raises(ValueError, match="do not match"):
        merge_heatmaps(GRAPH, np.array([[0, 1, 2]], np.int32), np.zeros((1, 2, 2)))
