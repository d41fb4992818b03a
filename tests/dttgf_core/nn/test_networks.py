import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from dttgf_core.nn import gcn, pomo
from dttgf_core.nn.pomo import pomo_tours
from tests.naive import is_permutation, tour_length

SMALL = {"embed_dim": 16, "heads": 2, "layers": 1, "ff_dim": 32}


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    return pomo.POMO(**SMALL)


def test_pomo_rollout_shapes_dtypes_and_permutations(net):
    x = torch.rand(3, 9, 2)
    tours, logp = net.rollout(x, torch.arange(9), greedy=False,
                              generator=torch.Generator().manual_seed(1))
    assert tours.shape == (3, 9, 9) and tours.dtype == torch.int64
    assert logp.shape == (3, 9) and logp.dtype == torch.float32
    assert torch.isfinite(logp).all() and (logp <= 0).all()
    assert logp.requires_grad
    for t in tours.reshape(-1, 9):
        assert is_permutation(t.numpy(), 9)
    # Rollout p starts at node p.
    assert torch.equal(tours[:, :, 0], torch.arange(9).expand(3, 9))


def test_pomo_greedy_is_deterministic(net):
    x = torch.rand(2, 12, 2)
    with torch.no_grad():
        a, _ = net.rollout(x, torch.arange(12), greedy=True)
        b, _ = net.rollout(x, torch.arange(12), greedy=True)
    assert torch.equal(a, b)


@settings(max_examples=20, deadline=None)
@given(st.integers(4, 15), st.integers(1, 8), st.integers(0, 2**31 - 1))
def test_pomo_tours_are_permutations_and_the_best_of_their_rollouts(net, n, folds, seed):
    x = torch.rand(2, n, 2, generator=torch.Generator().manual_seed(seed))
    best = pomo_tours(net, x, folds)
    assert best.shape == (2, n)
    for b in range(2):
        assert is_permutation(best[b].numpy(), n)
    with torch.no_grad():
        one, _ = net.rollout(x, torch.arange(n), greedy=True)
    # Fold 0 is the identity, so the best over all folds is no longer than it.
    lengths = pomo.tour_lengths(x, one).min(dim=1).values
    chosen = pomo.tour_lengths(x, best[:, None, :])[:, 0]
    assert (chosen <= lengths + 1e-5).all()


@settings(max_examples=30, deadline=None)
@given(st.integers(3, 20), st.integers(0, 2**31 - 1))
def test_augmentations_preserve_tour_lengths(n, seed):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(1, n, 2, generator=g, dtype=torch.float64)
    tour = torch.randperm(n, generator=g)
    aug = pomo.augment8(x)
    assert aug.shape == (8, n, 2)
    want = tour_length(x[0].numpy(), tour.numpy())
    for f in range(8):
        assert tour_length(aug[f].numpy(), tour.numpy()) == pytest.approx(want)
    assert ((aug >= 0) & (aug <= 1)).all()


def test_tour_lengths_match_the_naive_length():
    x = torch.rand(2, 8, 2, dtype=torch.float64)
    tours = torch.stack([torch.randperm(8) for _ in range(6)]).view(2, 3, 8)
    got = pomo.tour_lengths(x, tours)
    for b in range(2):
        for p in range(3):
            assert float(got[b, p]) == pytest.approx(tour_length(x[b].numpy(),
                                                                 tours[b, p].numpy()))


def test_gcn_shapes_and_dtypes():
    torch.manual_seed(0)
    model = gcn.GatedGCN(hidden=16, layers=2, k=5)
    logits, nbr = model(torch.rand(4, 11, 2))
    assert logits.shape == (4, 11, 5) and logits.dtype == torch.float32
    assert nbr.shape == (4, 11, 5) and nbr.dtype == torch.int64
    # k is capped at s - 1 for tiny sub-graphs.
    logits, nbr = model(torch.rand(2, 4, 2))
    assert logits.shape == (2, 4, 3)


def test_knn_is_nearest_first_and_excludes_self():
    x = torch.rand(2, 30, 2, dtype=torch.float64)
    nbr, dist = gcn.knn(x, 6)
    d = torch.cdist(x, x)
    for b in range(2):
        for i in range(30):
            row = d[b, i].clone()
            row[i] = math.inf
            want = torch.sort(row).values[:6]
            assert torch.allclose(dist[b, i], want)
            assert i not in nbr[b, i].tolist()


@settings(max_examples=20, deadline=None)
@given(st.integers(4, 25), st.integers(0, 2**31 - 1))
def test_labels_mark_exactly_the_tour_edges(s, seed):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(1, s, 2, generator=g)
    tour = torch.randperm(s, generator=g)[None]
    nbr, _ = gcn.knn(x, s - 1)  # complete graph: both tour edges of every node appear
    lab = gcn.tour_edge_labels(tour, nbr)
    assert torch.equal(lab.sum(dim=2), torch.full((1, s), 2.0))
    t = tour[0].tolist()
    edges = {frozenset((t[i], t[(i + 1) % s])) for i in range(s)}
    for i in range(s):
        for j_slot in range(s - 1):
            j = int(nbr[0, i, j_slot])
            assert bool(lab[0, i, j_slot]) == (frozenset((i, j)) in edges)


def test_dense_heatmap_is_symmetric_and_zero_off_the_graph():
    x = torch.rand(3, 15, 2)
    nbr, _ = gcn.knn(x, 4)
    prob = torch.rand(3, 15, 4)
    h = gcn.dense_heatmap(prob, nbr).numpy()
    assert np.allclose(h, h.transpose(0, 2, 1))
    assert np.allclose(np.diagonal(h, axis1=1, axis2=2), 0)
    on = np.zeros_like(h, dtype=bool)
    for b in range(3):
        for i in range(15):
            on[b, i, nbr[b, i].numpy()] = True
    on |= on.transpose(0, 2, 1)
    assert (h[~on] == 0).all() and (h[on] > 0).all()
    # Where only i -> j is a k-NN edge, its probability is used as it is.
    b, i, j = next((b, i, int(j)) for b in range(3) for i in range(15) for j in nbr[b, i]
                   if i not in nbr[b, int(j)].tolist())
    slot = nbr[b, i].tolist().index(j)
    assert h[b, i, j] == pytest.approx(float(prob[b, i, slot]))
