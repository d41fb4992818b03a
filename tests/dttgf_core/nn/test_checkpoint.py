import pytest
import torch

from dttgf_core.errors import ModelError
from dttgf_core.nn import gcn, pomo
from dttgf_core.nn.checkpoint import build_module, load_checkpoint, save_checkpoint
from dttgf_core.pipeline import solve
from dttgf_core.subsolvers.learned import bundled_path

SMALL = {"embed_dim": 16, "heads": 2, "layers": 1, "ff_dim": 32}


def _save_small(path, version=pomo.VERSION, model="pomo"):
    net = pomo.POMO(**SMALL)
    save_checkpoint(path, model, version, SMALL, net.state_dict(), {"seed": 0})
    return net


def test_round_trip_rebuilds_the_same_network(tmp_path):
    net = _save_small(tmp_path / "p.pt")
    ck = load_checkpoint(tmp_path / "p.pt", "pomo", pomo.VERSION)
    again = build_module(ck, pomo.POMO)
    x = torch.rand(3, 7, 2)
    assert torch.equal(net.eval().encode(x), again.encode(x))
    assert ck.meta == {"seed": 0} and ck.hparams == SMALL


def test_missing_file_names_it(tmp_path):
    with pytest.raises(ModelError, match=r"nope\.pt: file not found"):
        load_checkpoint(tmp_path / "nope.pt", "pomo", pomo.VERSION)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "empty"])
def test_corrupt_file_names_it(tmp_path, damage):
    path = tmp_path / "bad.pt"
    _save_small(path)
    data = path.read_bytes()
    path.write_bytes({"garbage": b"not a checkpoint at all" * 10,
                      "truncated": data[: len(data) // 2], "empty": b""}[damage])
    with pytest.raises(ModelError, match=r"bad\.pt: unreadable or corrupt"):
        load_checkpoint(path, "pomo", pomo.VERSION)


def test_wrong_model_version_is_refused(tmp_path):
    _save_small(tmp_path / "old.pt", version="0")
    with pytest.raises(ModelError, match=r"old\.pt: pomo version '0'.*needs version"):
        load_checkpoint(tmp_path / "old.pt", "pomo", pomo.VERSION)


def test_wrong_model_kind_is_refused(tmp_path):
    _save_small(tmp_path / "p.pt")
    with pytest.raises(ModelError, match="holds a 'pomo' model, expected 'gcn'"):
        load_checkpoint(tmp_path / "p.pt", "gcn", gcn.VERSION)


def test_plain_torch_file_is_not_a_checkpoint(tmp_path):
    torch.save({"weights": torch.zeros(3)}, tmp_path / "x.pt")
    with pytest.raises(ModelError, match="not a dttgf checkpoint"):
        load_checkpoint(tmp_path / "x.pt", "pomo", pomo.VERSION)


def test_weights_that_do_not_fit_are_refused(tmp_path):
    net = pomo.POMO(**SMALL)
    bigger = {**SMALL, "embed_dim": 32}
    save_checkpoint(tmp_path / "p.pt", "pomo", pomo.VERSION, bigger, net.state_dict(), {})
    with pytest.raises(ModelError, match="do not fit"):
        build_module(load_checkpoint(tmp_path / "p.pt", "pomo", pomo.VERSION), pomo.POMO)


@pytest.mark.parametrize(("name", "module"), [("pomo", pomo), ("gcn", gcn)])
def test_bundled_checkpoints_load_and_are_small(name, module):
    path = bundled_path(f"{name}/{name}.pt")
    assert path.stat().st_size <= 5 * 2**20
    ck = load_checkpoint(path, name, module.VERSION)
    assert ck.meta["n"] >= 20
    assert (path.parent / "config.json").is_file() and (path.parent / "curve.png").is_file()


@pytest.mark.parametrize("solver", ["pomo", "gcn"])
def test_solving_with_a_corrupt_checkpoint_names_the_file(tmp_path, solver):
    path = tmp_path / "broken.pt"
    path.write_bytes(b"\x00" * 100)
    pts = torch.rand(60, 2, generator=torch.Generator().manual_seed(0)).double().numpy()
    with pytest.raises(ModelError, match=r"broken\.pt"):
        solve(pts, solver=solver, decoder="greedy",
              solver_params={"checkpoint": str(path), "subgraph_size": 20})
