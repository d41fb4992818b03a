import math

import numpy as np
import pytest

from dttgf_core import warmup
from dttgf_core.callbacks import SearchContext
from dttgf_core.delaunay import delaunay_graph
from dttgf_core.graph import Heatmap
from dttgf_core.warmup import WarmupParams, default_iterations, warm_up
from tests.naive import is_permutation, tour_edges, tour_length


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


@pytest.mark.parametrize("sign", ["intent", "printed"])
def test_backprop_moves_p_by_g_on_the_edges_the_tours_do_not_share(sign, monkeypatch):
    # The decodes are scripted, so the one back-propagation step is known exactly: the
    # first call gives the baseline T_b, the second (with the longest edge deleted) a
    # shorter T_del, whose edges need not all be in the support.
    rng = np.random.default_rng(1)
    c = rng.random((12, 2))
    g = delaunay_graph(c)
    hm = Heatmap(g, np.full(g.m, 0.5))
    tour_b = np.arange(12, dtype=np.int32)
    tour_d = rng.permutation(12).astype(np.int32)
    len_b, len_d = 10.0, 9.0
    script = iter([(tour_b, len_b), (tour_d, len_d)])
    monkeypatch.setattr(warmup, "sample_and_improve", lambda *a, **k: next(script))
    res = warm_up(hm, c, SearchContext(seed=0), WarmupParams(iterations=1, sign=sign))
    assert res.improvements == 1 and res.length == len_d
    assert np.array_equal(res.tour, tour_d)

    gain = 20.0 * (math.exp((len_b - len_d) / len_b) - 1.0)
    sgn = 1.0 if sign == "intent" else -1.0
    deleted = frozenset(map(int, (g.u[np.argmax(g.length)], g.v[np.argmax(g.length)])))
    in_b, in_d = tour_edges(tour_b), tour_edges(tour_d)
    old = {frozenset((int(a), int(b))) for a, b in zip(g.u, g.v, strict=True)}
    e = res.heatmap.edges
    assert old | in_d == {frozenset((int(a), int(b))) for a, b in zip(e.u, e.v, strict=True)}
    for a, b, p in zip(e.u, e.v, res.heatmap.p, strict=True):
        edge = frozenset((int(a), int(b)))
        base = 0.0 if edge == deleted or edge not in old else 0.5
        want = base + sgn * gain * ((edge in in_d and edge not in in_b)
                                    - (edge in in_b and edge not in in_d))
        assert p == pytest.approx(max(want, 0.0), abs=1e-12)
