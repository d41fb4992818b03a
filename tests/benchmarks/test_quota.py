"""The quota benchmark at a tiny size, so that the script keeps working: a real ``dttgf
serve``, keys added with ``dttgf keys`` through serve's data directory, both phases. It
checks the plumbing and the isolation (the flooder gets 429s, the normal key only 202s),
not the latency figures: those are in BENCHMARKS.md ("Issue 19: quotas")."""

from __future__ import annotations

import json
from pathlib import Path

from tests.benchmarks.test_soak_flood import _run, _temp_dirs


def test_quota_tiny(tmp_path: Path) -> None:
    out = tmp_path / "quota.json"
    before = _temp_dirs("dttgf-quota-")
    p = _run(["benchmarks.quota", "--seconds", "2", "--flood-threads", "2",
              "--flood-rate", "5/second", "--flood-jobs", "2", "--out", str(out)], timeout=400)
    assert p.returncode == 0, p.stdout[-4000:] + p.stderr[-4000:]
    rep = json.loads(out.read_text())
    for phase in ("alone", "flood"):
        normal = rep[phase]["normal"]
        assert normal["n"] > 0 and set(normal["codes"]) == {"202"}, normal
    codes = rep["flood"]["flooder"]["codes"]
    assert codes.get("429", 0) > 0 and set(codes) <= {"202", "429"}, codes
    assert "submit p99 under the flood" in p.stdout
    assert _temp_dirs("dttgf-quota-") == before, "the benchmark left its temp directory"
