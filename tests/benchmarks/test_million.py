"""benchmarks/million.py end to end on a small n: the CLI run, /usr/bin/time's figures, the
tour check."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.skipif(not Path("/usr/bin/time").exists(), reason="needs GNU time")
def test_million_runs_the_cli_and_reports_its_tour():
    run = subprocess.run([sys.executable, "-m", "benchmarks.million", "--n", "1500",
                          "--time-limit", "1"], capture_output=True, text=True, cwd=ROOT,
                         timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    rows = [json.loads(line) for line in run.stdout.splitlines() if line.startswith("{")]
    assert [r["which"] for r in rows] == ["dttgf"]
    row = rows[0]
    # The whole process takes at least its planning time limit.
    assert row["wall_s"] >= 1.0 and row["peak_rss_mb"] > 0
    # A tour over every site (the script checks that) of about the estimated length.
    assert 0.9 < row["bhh"] < 1.3
