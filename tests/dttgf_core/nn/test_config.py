"""The torch-free half of ``dttgf_core.nn`` and the one direction of its imports."""

import ast
import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

import dttgf_core
from dttgf_core.cli import _train_fields, build_parser
from dttgf_core.nn import config

NN = Path(dttgf_core.__file__).parent / "nn"


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
    return out


def test_config_module_and_the_cli_parser_do_not_import_torch():
    code = ("import sys\n"
            "from dttgf_core.nn import config\n"
            "from dttgf_core.cli import build_parser\n"
            "from app.cli import _extend\n"
            "ap = build_parser(_extend)\n"
            "ap.parse_args(['train', 'gcn', '--k', '8'])\n"
            "bad = [m for m in ('torch', 'numba', 'scipy') if m in sys.modules]\n"
            "assert not bad, bad\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_config_imports_only_the_standard_library_and_errors():
    mods = _imports(NN / "config.py")
    assert mods <= {"__future__", "dataclasses", "dttgf_core.errors"}, mods


@pytest.mark.parametrize("path", sorted(NN.glob("*.py")), ids=lambda p: p.name)
def test_nn_never_imports_the_subsolvers(path):
    # The sub-solvers build on the networks; training gets its labeller passed in.
    assert not {m for m in _imports(path) if m.startswith("dttgf_core.subsolvers")}


@pytest.mark.parametrize("model", sorted(config.TRAIN_CONFIGS))
def test_train_options_are_the_config_fields(model):
    cls = config.TRAIN_CONFIGS[model]
    fields = _train_fields(model)
    assert [name for name, _, _ in fields] == [f.name for f in dataclasses.fields(cls)]
    defaults = cls()
    for name, typ, default in fields:
        assert default == getattr(defaults, name)
        # Optional fields parse as their inner type.
        assert typ in (int, float, str), (name, typ)
    assert dict((n, t) for n, t, _ in fields)["time_limit_min"] is float
    assert dict((n, t) for n, t, _ in fields)["threads"] is int


def test_cli_train_options_reach_the_config():
    args = build_parser().parse_args(["train", "pomo", "--lr", "0.001", "--threads", "2",
                                      "--init", "w.pt"])
    assert (args.lr, args.threads, args.init, args.n) == (0.001, 2, "w.pt", None)


def test_checkpoint_and_networks_use_the_config_versions():
    from dttgf_core.nn import checkpoint, gcn, pomo

    assert checkpoint.FORMAT_VERSION == config.CHECKPOINT_FORMAT_VERSION
    assert pomo.VERSION == config.POMO_VERSION and gcn.VERSION == config.GCN_VERSION
