import math

import numpy as np
import pytest

from dttgf_core.callbacks import SearchContext
from dttgf_core.delaunay import delaunay_graph
from dttgf_core.graph import Heatmap
from dttgf_core.warmup import WarmupParams, default_iterations, warm_up
from tests.naive import is_permutation, tour_length


def test_default_iterations_follow_the_appendix():
    assert default_iterations(500) == 50
    assert default_iterations(1000) == 25
    assert default_iterations(10000) == 5
    assert default_iterations(100) == 50 and default_iterations(100_000) == 5
    assert 5 < default_iterations(3000) < 25


@pytest.mark.parametrize("sign", ["intent", "printed"])
def test_warmup_never_returns_a_worse_tour_and_keeps_p_valid(sign):
    rng = np.random.default_rng(0)
    c = rng.random((300, 2))
    g = delaunay_graph(c)
    hm = Heatmap(g, rng.random(g.m))
    base_ctx = SearchContext(seed=3)
    res = warm_up(hm, c, base_ctx, WarmupParams(iterations=30, sign=sign))
    first = warm_up(hm, c, SearchContext(seed=3), WarmupParams(iterations=0))
    assert res.length <= first.length + 1e-12
    assert is_permutation(res.tour, 300)
    assert res.length == pytest.approx(tour_length(c, res.tour))
    assert (res.heatmap.p >= 0).all()
    assert res.iterations == 30


def test_backprop_rewards_the_better_tour_edges():
    rng = np.random.default_rng(1)
    c = rng.random((200, 2))
    g = delaunay_graph(c)
    hm = Heatmap(g, np.full(g.m, 0.5))
    res = warm_up(hm, c, SearchContext(seed=0), WarmupParams(iterations=40))
    if res.improvements == 0:
        pytest.skip("no improving deletion on this instance")
    ids = res.heatmap.edges.find(res.tour, np.roll(res.tour, -1))
    # Edges of the final baseline tour were only ever raised (or newly added).
    on_tour = res.heatmap.p[ids[ids >= 0]]
    assert on_tour.mean() > 0.5
    beta_gain = 20 * (math.exp(1e-9) - 1)
    assert on_tour.max() > 0.5 + beta_gain
