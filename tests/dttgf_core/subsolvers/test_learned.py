"""The learned sub-solvers with their bundled checkpoints, and without PyTorch."""

import subprocess
import sys

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from dttgf_core.callbacks import SearchContext
from dttgf_core.decoders import get_decoder
from dttgf_core.decoders.tours import two_opt
from dttgf_core.errors import InvalidInputError, ModelError
from dttgf_core.graph import EdgeSet, Heatmap, knn_lists
from dttgf_core.pipeline import solve
from dttgf_core.sampling import SubgraphBatch
from dttgf_core.subsolvers import get_subsolver, one_stage_solver, two_stage_solver
from dttgf_core.subsolvers.gcn import Gcn
from dttgf_core.subsolvers.learned import load_model
from dttgf_core.subsolvers.pomo import Pomo
from tests.naive import is_permutation, tour_length


def random_batch(count, n, seed):
    c = np.random.default_rng(seed).random((count, n, 2))
    return SubgraphBatch(np.tile(np.arange(n, dtype=np.int32), (count, 1)), c,
                         np.ones(count), n)


def mean_length(batch, tours):
    return float(np.mean([tour_length(c, t) for c, t in zip(batch.coords, tours, strict=True)]))


def greedy_tours(batch, heat):
    """The sub-heatmaps decoded by heatmap-greedy edge insertion, then plain 2-opt."""
    dec = get_decoder("greedy", two_opt=True, or_opt=False)
    out = []
    for c, h in zip(batch.coords, heat, strict=True):
        edges = EdgeSet.from_pairs(len(c), np.argwhere(np.triu(h, 1) > 0).astype(np.int32), c)
        out.append(dec.decode(Heatmap(edges, h[edges.u, edges.v]), c, SearchContext()))
    return np.array(out)


@pytest.fixture(scope="module")
def tsp50():
    return random_batch(64, 50, seed=2024)


@pytest.fixture(scope="module")
def insertion_length(tsp50):
    return mean_length(tsp50, one_stage_solver("insertion").solve_tours(tsp50, 0))


def test_pomo_beats_insertion_on_tsp50(tsp50, insertion_length):
    tours = one_stage_solver("pomo", subgraph_size=50).solve_tours(tsp50, 0)
    assert all(is_permutation(t, 50) for t in tours)
    # Insertion is about 5.5% above optimal at TSP-50 (BENCHMARKS.md, issue 4); the
    # checkpoint must be clearly better.
    assert mean_length(tsp50, tours) <= 0.97 * insertion_length


def test_gcn_heatmap_beats_insertion_on_tsp50(tsp50):
    # A heatmap is not a tour: both sides get the same plain 2-opt, so the test
    # compares the starting points (greedy on the heatmap vs farthest insertion).
    insertion = one_stage_solver("insertion").solve_tours(tsp50, 0)
    polished = [two_opt(c, t, knn_lists(c, 10), SearchContext(), False)
                for c, t in zip(tsp50.coords, insertion, strict=True)]
    heat = two_stage_solver("gcn").solve_heatmaps(tsp50, 0)
    # The bound is the design's claim, not a measurement: greedy edge insertion on the
    # heatmap must start 2-opt from a better place than farthest insertion does, by a
    # margin (0.5%) that BLAS rounding across machines cannot close.
    assert mean_length(tsp50, greedy_tours(tsp50, heat)) <= 0.995 * mean_length(tsp50, polished)


@pytest.mark.parametrize("name", ["pomo", "gcn"])
def test_batch_size_does_not_change_the_answer(name):
    batch = random_batch(10, 30, seed=5)
    if name == "pomo":
        a = one_stage_solver(name, batch_size=3, subgraph_size=30)
        b = one_stage_solver(name, batch_size=64, subgraph_size=30)
        la = [tour_length(c, t) for c, t in zip(batch.coords, a.solve_tours(batch, 0),
                                                strict=True)]
        lb = [tour_length(c, t) for c, t in zip(batch.coords, b.solve_tours(batch, 0),
                                                strict=True)]
        assert np.allclose(la, lb, rtol=1e-5)
    else:
        ha = two_stage_solver(name, batch_size=3, subgraph_size=30).solve_heatmaps(batch, 0)
        hb = two_stage_solver(name, batch_size=64, subgraph_size=30).solve_heatmaps(batch, 0)
        assert np.allclose(ha, hb, atol=1e-5)


@pytest.mark.parametrize("name", ["pomo", "gcn"])
def test_model_is_loaded_once_per_process(name):
    from dttgf_core.nn import gcn, pomo

    solver = get_subsolver(name)
    assert isinstance(solver, Pomo | Gcn)
    net = {"pomo": pomo, "gcn": gcn}[name]
    cls = {"pomo": pomo.POMO, "gcn": gcn.GatedGCN}[name]
    bundled = f"{name}/{name}.pt"
    first, _ = load_model(solver.params, bundled, name, net.VERSION, cls)
    again_solver = get_subsolver(name)
    assert isinstance(again_solver, Pomo | Gcn)
    again, _ = load_model(again_solver.params, bundled, name, net.VERSION, cls)
    assert first is again and not first.training


@pytest.mark.parametrize("name", ["pomo", "gcn"])
def test_version_names_the_weights(name, tmp_path):
    bundled = get_subsolver(name).version
    assert bundled.startswith("1+") and len(bundled) == len("1+") + 12
    other = tmp_path / "w.pt"
    other.write_bytes(b"other weights")
    assert get_subsolver(name, checkpoint=str(other)).version != bundled


@pytest.mark.skipif(torch.cuda.is_available(), reason="this host has CUDA")
@pytest.mark.parametrize("name", ["pomo", "gcn"])
def test_cuda_without_a_gpu_is_a_clear_input_error(name):
    fn = (one_stage_solver(name, device="cuda", subgraph_size=20).solve_tours if name == "pomo"
          else two_stage_solver(name, device="cuda", subgraph_size=20).solve_heatmaps)
    with pytest.raises(InvalidInputError, match=r"solver_params\.device.*no CUDA"):
        fn(random_batch(2, 20, 0), 0)


@pytest.mark.parametrize("name", ["pomo", "gcn"])
@pytest.mark.parametrize("bad", [{"batch_size": 0}, {"device": "tpu"}, {"threads": 0}])
def test_bad_learned_params_name_the_field(name, bad):
    with pytest.raises(InvalidInputError, match=next(iter(bad))):
        get_subsolver(name, **bad)


@settings(max_examples=15, deadline=None)
@given(pts=st.lists(st.tuples(st.integers(-3, 3), st.integers(-3, 3)), min_size=1, max_size=40),
       collinear=st.booleans(), solver=st.sampled_from(["pomo", "gcn"]))
def test_learned_solvers_on_random_and_degenerate_inputs(pts, collinear, solver):
    # Duplicates and collinear points give sub-graphs of 1..40 distinct nodes, some
    # with zero extent along one axis.
    c = np.array([(x, -x if collinear else y) for x, y in pts], float) * 77.0
    res = solve(c, solver=solver, decoder="sample2opt", seed=1,
                solver_params={"subgraph_size": 12})
    assert is_permutation(res.tour, len(pts))
    assert res.length == pytest.approx(tour_length(c, res.tour), abs=1e-9)


@pytest.mark.parametrize("name", ["pomo", "gcn"])
def test_without_torch_the_solver_is_listed_but_building_it_names_the_extra(name,
                                                                            monkeypatch):
    from dttgf_core.subsolvers import SUBSOLVERS

    # A None entry makes both `import torch` and find_spec("torch") report it missing.
    monkeypatch.setitem(sys.modules, "torch", None)
    assert name in SUBSOLVERS.names()
    with pytest.raises(ModelError, match=rf"solver '{name}' needs PyTorch: "
                                         r"pip install 'dttgf\[learned\]'"):
        get_subsolver(name)
    with pytest.raises(ModelError, match="needs PyTorch"):
        solve(np.random.default_rng(0).random((40, 2)), solver=name, decoder="greedy")
    # Bad params are still reported as such, before the missing extra.
    with pytest.raises(InvalidInputError, match="batch_size"):
        get_subsolver(name, batch_size=0)


def test_numba_solvers_never_import_torch():
    code = ("import sys\n"
            "import numpy as np\n"
            "import dttgf_core\n"
            "pts = np.random.default_rng(0).random((300, 2))\n"
            "for s in ('softdist', 'heuristic', 'insertion'):\n"
            "    dttgf_core.solve(pts, solver=s, seed=1, time_limit=1.0,\n"
            "                     solver_params={'subgraph_size': 20})\n"
            "assert 'torch' not in sys.modules\n")
    subprocess.run([sys.executable, "-c", code], check=True)
