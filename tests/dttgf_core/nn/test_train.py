import json

import numpy as np
import pytest

from dttgf_core.nn.config import GcnTrainConfig, PomoTrainConfig
from dttgf_core.nn.train import train_gcn, train_pomo
from dttgf_core.sampling import SubgraphBatch
from dttgf_core.subsolvers import one_stage_solver, two_stage_solver
from dttgf_core.subsolvers.learned import reference_tours
from tests.naive import is_permutation

TINY_POMO = PomoTrainConfig(n=8, epochs=3, epoch_size=256, batch_size=32, lr=1e-3,
                            embed_dim=32, heads=4, layers=1, ff_dim=64, val_size=64,
                            device="cpu", threads=1, seed=3)
TINY_GCN = GcnTrainConfig(n=12, train_size=256, epochs=3, batch_size=32, lr=3e-3, hidden=16,
                          layers=2, k=6, label_iterations=20, val_size=64, device="cpu",
                          threads=1, seed=3)


@pytest.fixture(scope="module")
def pomo_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("pomo")
    return out, train_pomo(TINY_POMO, out, log=lambda _: None, labeller=reference_tours)


@pytest.fixture(scope="module")
def gcn_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("gcn")
    return out, train_gcn(TINY_GCN, out, log=lambda _: None, labeller=reference_tours)


def test_a_few_pomo_steps_lower_the_validation_gap(pomo_run):
    _, res = pomo_run
    gaps = [r["val_gap_pct"] for r in res.rows]
    assert res.rows[0]["step"] == 0 and len(gaps) == 4
    assert min(gaps[1:]) < gaps[0]


def test_a_few_gcn_steps_lower_the_loss(gcn_run):
    _, res = gcn_run
    losses = [r["val_loss"] for r in res.rows]
    assert min(losses[1:]) < losses[0]
    assert res.rows[-1]["loss"] < res.rows[1]["loss"] or losses[-1] < losses[0]


@pytest.mark.parametrize("run", ["pomo_run", "gcn_run"])
def test_run_writes_config_curve_and_plot(run, request):
    out, res = request.getfixturevalue(run)
    model = run.split("_")[0]
    doc = json.loads((out / "config.json").read_text())
    assert doc["model"] == model and doc["config"]["seed"] == 3
    assert (out / "curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    lines = (out / "curve.csv").read_text().splitlines()
    assert len(lines) == 1 + len(res.rows)
    assert res.checkpoint == out / f"{model}.pt" and res.checkpoint.is_file()


def test_same_seed_same_curve(pomo_run, tmp_path):
    _, first = pomo_run
    small = PomoTrainConfig(**{**TINY_POMO.__dict__, "epochs": 1})
    again = train_pomo(small, tmp_path, log=lambda _: None, labeller=reference_tours)
    assert again.rows[1]["loss"] == pytest.approx(first.rows[1]["loss"], rel=1e-6)
    assert again.rows[1]["val_gap_pct"] == pytest.approx(first.rows[1]["val_gap_pct"])


def test_trained_checkpoints_plug_into_the_solvers(pomo_run, gcn_run):
    c = np.random.default_rng(0).random((4, 12, 2))
    batch = SubgraphBatch(np.tile(np.arange(12, dtype=np.int32), (4, 1)), c, np.ones(4), 12)
    tours = one_stage_solver("pomo", checkpoint=str(pomo_run[1].checkpoint),
                          subgraph_size=12).solve_tours(batch, 0)
    assert all(is_permutation(t, 12) for t in tours)
    heat = two_stage_solver("gcn", checkpoint=str(gcn_run[1].checkpoint)).solve_heatmaps(batch, 0)
    assert heat.shape == (4, 12, 12) and np.allclose(heat, heat.transpose(0, 2, 1))


def test_init_must_match_the_size(pomo_run, tmp_path):
    from dttgf_core.errors import InvalidInputError

    bigger = PomoTrainConfig(**{**TINY_POMO.__dict__, "embed_dim": 64, "epochs": 1,
                                "init": str(pomo_run[1].checkpoint)})
    with pytest.raises(InvalidInputError, match="init"):
        train_pomo(bigger, tmp_path, log=lambda _: None, labeller=reference_tours)


def test_bad_config_names_the_field():
    from dttgf_core.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="batch_size"):
        PomoTrainConfig(batch_size=0)
    with pytest.raises(InvalidInputError, match=r"^n:"):
        GcnTrainConfig(n=2)
