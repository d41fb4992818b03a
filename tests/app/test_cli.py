"""The ``dttgf`` console script on full and core-only installs."""

import subprocess
import sys

import pytest

from app import cli


def test_service_commands_without_the_service_extra_name_it(monkeypatch, capsys):
    # A None entry makes find_spec report the package as not installed.
    monkeypatch.setitem(sys.modules, "rq", None)
    assert cli.missing_service_modules() == ["rq"]
    for argv in (["serve"], ["serve", "--help"], ["worker", "--burst"]):
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert f"dttgf {argv[0]} needs the service packages (rq not installed)" in err
        assert "pip install 'dttgf[service]'" in err


def test_library_commands_work_without_the_service_extra(monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "fastapi", None)
    with pytest.raises(SystemExit) as exc:
        cli.main(["train", "gcn", "--help"])
    assert exc.value.code == 0 and "--label-iterations" in capsys.readouterr().out
    assert cli.main(["train", "pomo", "--epochs", "0"]) == 2
    assert "epochs: must be > 0" in capsys.readouterr().err


def test_train_without_torch_names_the_learned_extra(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "torch", None)
    assert cli.main(["train", "gcn", "--epochs", "1"]) == 2
    assert "dttgf train gcn needs PyTorch: pip install 'dttgf[learned]'" in capsys.readouterr().err


def test_worker_options_reach_the_worker():
    # `--help` belongs to `dttgf worker`, not to the top-level parser.
    res = subprocess.run([sys.executable, "-m", "app.cli", "worker", "--help"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "--burst" in res.stdout and "dttgf worker" in res.stdout


def test_serve_options_default_to_the_settings():
    from app.core.config import get_settings

    ap = cli.core_cli.build_parser(cli._extend)
    s = get_settings()
    assert cli.serve_options(ap.parse_args(["serve"])) == (s.api_host, s.api_port,
                                                           s.grpc_port)
    given = ap.parse_args(["serve", "--host", "127.0.0.9", "--port", "1", "--grpc-port", "2"])
    assert cli.serve_options(given) == ("127.0.0.9", 1, 2)


def test_the_solve_command_does_not_read_the_service_settings():
    # Building the parser for `dttgf solve` stays off pydantic-settings, whose import
    # every CLI call would pay.
    code = ("import sys, app.cli\n"
            "from dttgf_core import cli\n"
            "cli.build_parser(app.cli._extend).parse_args(['solve', 'x.csv'])\n"
            "assert 'pydantic_settings' not in sys.modules\n")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)
