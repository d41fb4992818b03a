import json

import numpy as np
import pytest

from dttgf_core.cli import main
from dttgf_core.errors import InvalidInputError
from dttgf_core.io import read_instance

PTS = np.array([[0.5, 1.0], [2.0, 3.5], [4.0, 0.25], [1.0, 1.0], [3.0, 3.0]])


def write_all(tmp_path):
    tsp = tmp_path / "a.tsp"
    tsp.write_text("NAME : a\nTYPE : TSP\nDIMENSION : 5\nEDGE_WEIGHT_TYPE : EUC_2D\n"
                   "NODE_COORD_SECTION\n" + "".join(f"{i + 1} {x} {y}\n" for i, (x, y) in
                                                    enumerate(PTS)) + "EOF\n")
    csv = tmp_path / "a.csv"
    csv.write_text("id,y,x\n" + "".join(f"s{i},{y},{x}\n" for i, (x, y) in enumerate(PTS)))
    fu = tmp_path / "a.txt"
    line = " ".join(f"{x} {y}" for x, y in PTS) + " output 1 2 3 4 5 1 \n"
    fu.write_text(line + " ".join(f"{x + 1} {y}" for x, y in PTS) + " output 1 2 3 4 5 1 ")
    return tsp, csv, fu


def test_readers_agree(tmp_path):
    tsp, csv, fu = write_all(tmp_path)
    for path in (tsp, csv, fu):
        assert np.allclose(read_instance(path), PTS)
    assert np.allclose(read_instance(fu, "fu", 1), PTS + np.array([1.0, 0.0]))
    with pytest.raises(InvalidInputError, match="out of range"):
        read_instance(fu, "fu", 2)


def test_cli_solve_writes_json(tmp_path, capsys):
    _, csv, _ = write_all(tmp_path)
    out = tmp_path / "r.json"
    assert main(["solve", str(csv), "--out", str(out), "--seed", "3", "-q"]) == 0
    doc = json.loads(out.read_text())
    assert doc["n"] == 5 and sorted(doc["tour"]) == list(range(5))
    assert set(doc) == {"n", "tour", "length", "solver", "decoder", "seed", "deterministic",
                        "timings"}
    assert doc["deterministic"]  # no time limit: no clock decided the tour
    assert doc["seed"] == 3


@pytest.mark.parametrize(
    ("content", "args", "needle"),
    [("x,y\n1,nan\n2,3\n", [], "not finite"),
     ("x,y\n1,2\n", ["--solver", "bogus"], "valid names are"),
     ("x,y\n1,2\n", ["--decoder-params", "{bad"], "not JSON")],
)
def test_cli_bad_input_is_one_line_and_nonzero(tmp_path, capsys, content, args, needle):
    p = tmp_path / "bad.csv"
    p.write_text(content)
    assert main(["solve", str(p), "-q", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert needle in err and "Traceback" not in err and len(err.splitlines()) == 1


def test_cli_missing_file(capsys):
    assert main(["solve", "/nonexistent/x.csv", "-q"]) == 2
    assert "no such file" in capsys.readouterr().err


def test_cli_loads_the_kernels_before_a_time_limit_starts(tmp_path, capsys):
    _, csv, _ = write_all(tmp_path)
    out = tmp_path / "r.json"
    assert main(["solve", str(csv), "--out", str(out), "--time-limit", "0.2"]) == 0
    assert "kernels loaded in" in capsys.readouterr().err
    assert not json.loads(out.read_text())["deterministic"]
    # Without a time limit there is nothing to protect: no extra run.
    assert main(["solve", str(csv), "--out", str(out)]) == 0
    assert "kernels loaded in" not in capsys.readouterr().err
