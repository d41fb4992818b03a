"""The soak and flood benchmarks at a tiny size, so that the scripts keep working.

Each runs a real ``dttgf serve`` (redis-server on PATH) as the benchmark does. These
check the scripts' plumbing (the faults happen, every job is accounted for, the report
is written, nothing is left behind), not the service's figures: the full-size runs and
their findings are in BENCHMARKS.md ("Issue 18: soak and flood").
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from benchmarks.soak import analyse_aof, resp_commands, verify

ROOT = Path(__file__).resolve().parents[2]


def _run(args: list[str], timeout: float) -> subprocess.CompletedProcess[str]:
    if shutil.which("redis-server") is None:
        pytest.fail("the soak and flood benchmarks need redis-server on PATH")
    env = {k: v for k, v in os.environ.items() if not k.startswith("DTTGF_")}
    env["PYTHONPATH"] = str(ROOT)
    return subprocess.run([sys.executable, "-m", *args], cwd=ROOT, env=env, text=True,
                          capture_output=True, timeout=timeout)


def _temp_dirs(prefix: str) -> set[str]:
    return {p.name for p in Path(os.environ.get("TMPDIR", "/tmp")).glob(prefix + "*")}


@pytest.mark.parametrize(("mode", "jobs"), [("external", 10), ("embedded", 6)])
def test_soak_tiny(tmp_path: Path, mode: str, jobs: int) -> None:
    """external: serve on the soak's own Redis, restarted with SHUTDOWN; embedded:
    serve's own Redis, so the whole serve is restarted."""
    out = tmp_path / "soak.json"
    before = _temp_dirs("dttgf-soak-")
    p = _run(["benchmarks.soak", "--mode", mode, "--jobs", str(jobs), "--kill-every", "3",
              "--redis-down-s", "2", "--settle-s", "2", "--min-tl", "0.1", "--max-tl", "0.3",
              "--max-sites", "120", "--p-cancel", "0.2", "--invalid", "3", "--backlog", "4",
              # Bounded: a job still not terminal at the deadline is counted as lost.
              "--deadline", "150", "--out", str(out)], timeout=400)
    assert p.returncode == 0, p.stdout[-4000:] + p.stderr[-4000:]
    rep = json.loads(out.read_text())
    assert rep["accepted"] == jobs
    # Nothing lost: a worker killed between RQ's dequeue and the job's start lost one job
    # in about 1 run in 8 of this size until reapers queued such jobs again (§24).
    assert rep["lost"] == 0, rep["details"]["lost"]
    assert sum(rep["classes"].values()) == jobs, rep["classes"]
    f = rep["faults"]
    assert f["worker_kills"] >= 1 and f["api_kills"] == 1 and f["redis_restarts"] == 1, f
    assert rep["invalid"]["sent"] == 3 and rep["invalid"]["answered_4xx"] == 3, rep["invalid"]
    assert rep["aof"]["commands"] > 0 and not rep["aof"]["notes"], rep["aof"]
    assert len(rep["jobs"]) == jobs and all(j["starts"] is not None for j in rep["jobs"])
    assert "| **lost**" in p.stdout and "ran twice to completion" in p.stdout
    assert _temp_dirs("dttgf-soak-") == before, "the soak left its temp directory"


def test_flood_tiny(tmp_path: Path) -> None:
    out = tmp_path / "flood.json"
    before = _temp_dirs("dttgf-flood-")
    p = _run(["benchmarks.flood", "--a-sites", "101000", "--a-bytes", "0", "--b-mb", "2.5",
              "--c-jobs", "3", "--c-sites", "2000", "--d-calls", "3", "--e-streams", "3",
              "--probe-s", "0.25", "--out", str(out)], timeout=400)
    assert p.returncode == 0, p.stdout[-4000:] + p.stderr[-4000:]
    rep = json.loads(out.read_text())
    cases = {c["case"]: c for c in rep["cases"]}
    assert list(cases) == ["a", "a-over", "b", "c", "d", "e"]
    assert cases["a"]["codes"] == {"413": 1} and cases["a-over"]["codes"] == {"413": 1}
    assert cases["b"]["codes"] == {"RESOURCE_EXHAUSTED": 1}
    assert cases["c"]["not_terminal_after_cancel"] == 0
    for c in cases.values():
        assert "error" not in c, c
        assert c["memory"]["api"]["peak_mib"] > 0 and c["probes"]["/healthz"]["n"] > 0
    assert _temp_dirs("dttgf-flood-") == before, "the flood left its temp directory"


def test_aof_parser_and_result_check(tmp_path: Path) -> None:
    """The twice-to-completion count reads the AOF: two result writes of one job are
    two completions; a truncated tail is ignored."""
    def cmd(*args: bytes) -> bytes:
        return b"*%d\r\n" % len(args) + b"".join(b"$%d\r\n%s\r\n" % (len(a), a) for a in args)

    job = b"dttgf:job:" + b"a" * 32
    aof = (cmd(b"HSET", job, b"status", b"queued", b"attempts", b"0")
           + cmd(b"RPUSH", b"rq:queue:dttgf", b"a" * 32)
           + cmd(b"HSET", job, b"status", b"running", b"attempts", b"1", b"worker", b"h-1-abcdef")
           + cmd(b"HSET", job, b"progress", b"{}")
           + cmd(b"HSET", job, b"result", b"{}", b"status", b"succeeded")
           + cmd(b"HSET", job, b"result", b"{}", b"status", b"succeeded"))
    d = tmp_path / "appendonlydir"
    d.mkdir()
    (d / "appendonly.aof.manifest").write_text(
        "file appendonly.aof.1.base.rdb seq 1 type b\nfile appendonly.aof.1.incr.aof seq 1 "
        "type i\n")
    (d / "appendonly.aof.1.incr.aof").write_bytes(aof + b"*3\r\n$4\r\nHSET")
    assert len(list(resp_commands(aof))) == 6
    a = analyse_aof(d)
    j = a["jobs"]["a" * 32]
    assert (j["starts"], j["result_writes"], j["enqueues"]) == (1, 2, 1)
    assert a["jobs_with_two_results"] == 1

    body = {"sites": [{"id": f"s{i}", "x": float(i), "y": 0.0} for i in range(4)],
            "home": "s0"}
    route: dict[str, Any] = {"sites": ["s0", "s1", "s2", "s3"], "closed": True,
                             "open_path": False, "length_m": 6.0}
    res = {"tour": ["s0", "s1", "s2", "s3"], "tour_indices": [0, 1, 2, 3], "length_m": 6.0,
           "routes": [route]}
    assert verify(body, res) == "ok"
    route["sites"] = ["s0", "s1", "s1", "s3"]
    assert "waypoint" in verify(body, res)
