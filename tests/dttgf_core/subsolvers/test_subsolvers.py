import numpy as np
import pytest

from dttgf_core.delaunay import delaunay_graph
from dttgf_core.errors import InvalidInputError, UnknownNameError
from dttgf_core.sampling import sample_subgraphs
from dttgf_core.subsolvers import SUBSOLVERS, OneStageSolver, TwoStageSolver, get_subsolver
from dttgf_core.subsolvers.softdist import SoftDist, SoftDistParams, default_tau
from tests.naive import is_permutation


def batch_for(solver, n=400, seed=0):
    c = np.random.default_rng(seed).random((n, 2))
    return sample_subgraphs(delaunay_graph(c), c, solver.subgraph_size)


@pytest.mark.parametrize("name", SUBSOLVERS.names())
def test_every_subsolver_satisfies_one_protocol(name):
    solver = get_subsolver(name)
    assert isinstance(solver, OneStageSolver) != isinstance(solver, TwoStageSolver)
    batch = batch_for(solver)
    if isinstance(solver, OneStageSolver):
        tours = solver.solve_tours(batch, seed=1)
        assert tours.dtype == np.int32 and tours.shape == batch.nodes.shape
        assert all(is_permutation(t, batch.size) for t in tours)
    else:
        p = solver.solve_heatmaps(batch, seed=1)
        assert p.dtype == np.float64 and p.shape == (batch.count, batch.size, batch.size)
        assert (p >= 0).all()
        assert np.allclose(p, p.transpose(0, 2, 1))
        assert np.allclose(np.diagonal(p, axis1=1, axis2=2), 0.0)


@pytest.mark.parametrize("name", SUBSOLVERS.names())
def test_every_subsolver_is_deterministic(name):
    solver = get_subsolver(name)
    batch = batch_for(solver, seed=3)
    fn = solver.solve_tours if isinstance(solver, OneStageSolver) else solver.solve_heatmaps
    assert np.array_equal(fn(batch, seed=4), fn(batch, seed=4))


@pytest.mark.parametrize("name", SUBSOLVERS.names())
def test_bad_params_name_the_field(name):
    with pytest.raises(InvalidInputError) as err:
        get_subsolver(name, no_such_param=1)
    assert err.value.field == "solver_params.no_such_param"
    with pytest.raises(InvalidInputError, match="subgraph_size"):
        get_subsolver(name, subgraph_size=1)


def test_unknown_subsolver_lists_the_valid_names():
    with pytest.raises(UnknownNameError) as err:
        get_subsolver("att-gcn-v9")
    assert err.value.valid == SUBSOLVERS.names()


def test_softdist_tau_hits_the_papers_points_and_interpolates():
    assert default_tau(500) == pytest.approx(0.0066)
    assert default_tau(1000) == pytest.approx(0.0051)
    assert default_tau(10000) == pytest.approx(0.0018)
    assert 0.0051 < default_tau(700) < 0.0066
    assert default_tau(100_000) < 0.0018 < default_tau(5000)


def test_softdist_rows_are_softmax_of_distance_on_k_nearest():
    solver = get_subsolver("softdist", k=3, tau=0.05)
    assert isinstance(solver, SoftDist)
    assert solver.params == SoftDistParams(k=3, tau=0.05)
    batch = batch_for(solver, n=200, seed=5)
    p = solver.solve_heatmaps(batch, seed=0)[0]
    c = batch.coords[0]
    d = np.hypot(*(c[:, None, :] - c[None, :, :]).transpose(2, 0, 1)) * batch.scale[0]
    np.fill_diagonal(d, np.inf)
    i = 0
    nn = np.argsort(d[i])[:3]
    w = np.exp(-d[i, nn] / 0.05)
    row = np.zeros(len(c))
    row[nn] = w / w.sum()
    # p is the symmetrisation (row + column) / 2 of the row-softmax matrix.
    col = np.zeros(len(c))
    for j in range(len(c)):
        nn_j = np.argsort(d[j])[:3]
        if i in nn_j:
            wj = np.exp(-d[j, nn_j] / 0.05)
            col[j] = wj[list(nn_j).index(i)] / wj.sum()
    assert np.allclose(p[i], 0.5 * (row + col))
