"""Where the wall time of one `dttgf solve --time-limit T` process goes (issue 17).

    python benchmarks/cli_first_call.py --runs 7 --time-limit 1
    python benchmarks/cli_first_call.py --runs 7 --tree /tmp/base --tree . --tree .:no-freeze

Each run starts a fresh ``python -m app.cli solve SITES --time-limit T -q --out OUT``
process (the console script's first and only call, numba's on-disk cache warm) on 500
uniform random sites (``default_rng(1)``, scaled by 1000) and times it from the spawn to
its exit. From the JSON result: the planning seconds (the sum of ``timings``, which the
time limit bounds), the decode stage's seconds and, where the tree reports it,
``startup_s`` (imports, reading the sites and loading the kernels, before planning).
Overhead is the wall time less the planning seconds: Python's start, imports, kernel
loading and the interpreter's exit. With several ``--tree`` the runs are interleaved
(one of each tree in turn), so a shared machine's load falls on all of them alike; each
tree first gets one unrecorded run, which compiles its kernels into its own cache if
needed. A tree given as ``DIR:no-freeze`` runs the same command through
``app.cli.main(sys.argv[1:])``, as a library caller would, which skips the console script's
``gc.freeze()`` before exit (the interpreter's final collections then run). Medians over
the runs are printed, then every run.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def run_once(tree: str, sites: Path, out: Path, time_limit: float) -> dict[str, float]:
    root, _, variant = tree.partition(":")
    env = {**os.environ, "PYTHONPATH": root}
    entry = (["-c", "import sys, app.cli; sys.exit(app.cli.main(sys.argv[1:]))"]
             if variant == "no-freeze" else ["-m", "app.cli"])
    cmd = [sys.executable, *entry, "solve", str(sites), "--time-limit",
           str(time_limit), "-q", "--out", str(out)]
    t = time.perf_counter()
    subprocess.run(cmd, cwd=root, env=env, check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t
    doc = json.loads(out.read_text())
    planning = sum(doc["timings"].values())
    row = {"wall": wall, "planning": planning, "decode": doc["timings"].get("decode", 0.0),
           "overhead": wall - planning, "length": doc["length"]}
    startup = doc.get("startup_s")
    if startup is not None:
        row["startup"] = float(startup["total"])
        row["kernels"] = float(startup["kernels"])
    return row


def _resolve(tree: str) -> str:
    root, sep, variant = tree.partition(":")
    if variant not in ("", "no-freeze"):
        raise SystemExit(f"unknown variant {variant!r} (DIR or DIR:no-freeze)")
    return str(Path(root).resolve()) + sep + variant


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tree", action="append",
                    help="a source tree to run, DIR or DIR:no-freeze (repeatable; default: "
                         "this repository)")
    ap.add_argument("--runs", type=int, default=7)
    ap.add_argument("--time-limit", type=float, default=1.0)
    ap.add_argument("--n", type=int, default=500)
    args = ap.parse_args()
    trees = [_resolve(t) for t in (args.tree or [str(Path(__file__).resolve().parents[1])])]
    with tempfile.TemporaryDirectory() as tmp:
        sites = Path(tmp) / "sites.csv"
        pts = np.random.default_rng(1).random((args.n, 2)) * 1000.0
        sites.write_text("x,y\n" + "".join(f"{x:.6f},{y:.6f}\n" for x, y in pts))
        out = Path(tmp) / "out.json"
        for tree in trees:
            run_once(tree, sites, out, args.time_limit)
        rows: dict[str, list[dict[str, float]]] = {t: [] for t in trees}
        for _ in range(args.runs):
            for tree in trees:
                rows[tree].append(run_once(tree, sites, out, args.time_limit))
    keys = ["wall", "planning", "decode", "overhead", "startup", "kernels"]
    print(f"n={args.n} --time-limit {args.time_limit:g}, {args.runs} runs, medians (s):")
    print("| tree | " + " | ".join(keys) + " |")
    print("|---|" + "---|" * len(keys))
    for tree, rs in rows.items():
        cells = [f"{statistics.median(r[k] for r in rs):.3f}" if all(k in r for r in rs)
                 else "-" for k in keys]
        print(f"| {tree} | " + " | ".join(cells) + " |")
    for tree, rs in rows.items():
        for r in rs:
            print(tree, json.dumps({k: round(v, 4) for k, v in r.items()}))


if __name__ == "__main__":
    main()
