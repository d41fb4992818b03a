"""The served ASGI module (app/main.py): the API process's collector settings
(docs/decisions.md §29)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_served_app_freezes_what_it_built_and_collects_less_often() -> None:
    code = ("import gc; t0 = gc.get_threshold(); import app.main as m; import json; "
            "print(json.dumps([t0, gc.get_threshold(), gc.get_freeze_count(), "
            "m.GC_YOUNG_THRESHOLD, gc.isenabled()]))")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                         text=True, check=True, env={**os.environ, "PYTHONPATH": str(ROOT)})
    before, after, frozen, young, enabled = json.loads(out.stdout.strip().splitlines()[-1])
    assert before[0] < young == after[0]
    assert enabled and frozen > 10_000
