import re
from pathlib import Path

import pytest

from dttgf_core import solve
from dttgf_core.bench import DATA_ENV, load_reference, load_set, resolve_data_dir, run_bench
from dttgf_core.cli import main
from dttgf_core.errors import InvalidInputError


def _reference_rows(data: Path, set_name: str) -> dict[int, tuple[int, float]]:
    rows = {}
    for line in (data / "lkh3_reference.tsv").read_text().splitlines():
        fields = line.split("\t")
        if fields[0] == set_name:
            rows[int(fields[1])] = (int(fields[2]), float(fields[3]))
    return rows


def test_without_a_data_directory_the_error_says_what_to_pass(monkeypatch, capsys):
    monkeypatch.delenv(DATA_ENV, raising=False)
    with pytest.raises(InvalidInputError) as err:
        resolve_data_dir()
    assert err.value.field == "data"
    assert main(["bench", "--set", "tsp500", "-q"]) == 2
    msg = capsys.readouterr().err.strip()
    assert len(msg.splitlines()) == 1
    for needle in ("--data DIR", f"${DATA_ENV}", "tsp500_test_concorde.txt.gz",
                   "tsp10000_test_concorde.txt.gz", "lkh3_reference.tsv"):
        assert needle in msg


def test_a_missing_or_incomplete_directory_is_named(tmp_path, monkeypatch):
    monkeypatch.setenv(DATA_ENV, str(tmp_path / "nope"))
    with pytest.raises(InvalidInputError, match="is not a directory"):
        resolve_data_dir()
    # An explicit directory wins over the environment.
    assert resolve_data_dir(tmp_path) == tmp_path
    with pytest.raises(InvalidInputError, match=re.escape("tsp500_test_concorde.txt.gz not found")):
        load_set(tmp_path, "tsp500", 1)
    with pytest.raises(InvalidInputError, match=re.escape("lkh3_reference.tsv not found")):
        load_reference(tmp_path, "tsp500")


@pytest.mark.parametrize(("set_name", "n", "count"),
                         [("tsp500", 500, 128), ("tsp1000", 1000, 128), ("tsp10000", 10000, 16)])
def test_sets_and_references_load_in_step(fu_data_dir, set_name, n, count):
    insts = load_set(fu_data_dir, set_name, None)
    ref = load_reference(fu_data_dir, set_name)
    rows = _reference_rows(fu_data_dir, set_name)
    assert len(insts) == count and all(c.shape == (n, 2) for c in insts)
    assert sorted(ref) == sorted(rows) == list(range(count))
    assert all(rows[i] == (n, ref[i]) for i in ref)


def test_bench_gap_is_against_the_per_instance_reference(fu_data_dir, monkeypatch, capsys):
    row = run_bench("tsp500", data_dir=fu_data_dir, count=2, solver="softdist", decoder="greedy",
                    warmup=False, seed=3)
    ref = _reference_rows(fu_data_dir, "tsp500")
    coords = load_set(fu_data_dir, "tsp500", 2)
    lengths = [solve(c, solver="softdist", decoder="greedy", warmup=False, seed=3 + i).length
               for i, c in enumerate(coords)]
    assert row.count == 2
    assert row.mean_length == pytest.approx(sum(lengths) / 2)
    assert row.mean_gap == pytest.approx(sum(L / ref[i][1] - 1 for i, L in enumerate(lengths)) / 2)
    # The same directory through the environment, as the CLI reads it.
    monkeypatch.setenv(DATA_ENV, str(fu_data_dir))
    assert main(["bench", "--set", "tsp500", "--count", "1", "--decoder", "greedy",
                 "--no-warmup", "-q"]) == 0
    assert "n_inst=1" in capsys.readouterr().out
