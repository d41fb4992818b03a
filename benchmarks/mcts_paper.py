"""`mcts` at the paper's budget, resumable: one JSON line per solved instance.

    python benchmarks/mcts_paper.py --set tsp10000 --count 16 --procs 2 \
        --config 'softdist:mcts::{"T": 0.1, "patience": null, "H": 100000, "threads": 1}' \
        --out benchmarks/results/mcts_paper.jsonl

The paper (and Fu et al.) give each instance one thread for T·n seconds, and
run instances side by side; ``--procs`` worker processes do the same here, one
instance each at a time, with numba and torch held to one thread. A T = 0.1
run of TSP-10000 is 16 x 1000 s, more than a session, so every finished
instance is appended to ``--out`` at once and a rerun with the same
``--config`` skips the instances already there. ``--summary`` only prints the
table of what the file holds. Gaps are per instance against lkh3_reference.tsv.
Fu et al.'s sets and lkh3_reference.tsv are read from ``--data DIR`` or
``$DTTGF_DATA_DIR`` (the commands above assume the variable is set).
"""

from __future__ import annotations

import argparse
import datetime
import json
import multiprocessing as mp
import os
import platform
import subprocess
import time
from pathlib import Path

# Run as a script, so its folder is on sys.path.
from fu_table import parse_config

from dttgf_core.bench import DATA_HELP, resolve_data_dir
from dttgf_core.errors import InvalidInputError


def _worker_env() -> None:
    # Two searches on two cores must not spin on each other's thread pools.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    os.environ.setdefault("NUMBA_THREADING_LAYER", "workqueue")
    os.environ["NUMBA_NUM_THREADS"] = "1"
    os.environ["OMP_NUM_THREADS"] = "1"


def _commit() -> str:
    """HEAD of the checkout the library is imported from, with "+" for local changes."""
    root = Path(__file__).resolve().parents[1]
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root,
                              capture_output=True, text=True, check=True).stdout.strip()
        # The results file itself changes during a run; it is not code.
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--",
                                ".", ":!benchmarks/results"],
                               cwd=root, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head + ("+" if dirty.strip() else "")


def _solve_one(job: tuple[str, int, str, str]) -> dict:
    _worker_env()
    import torch

    from dttgf_core.bench import load_reference, load_set
    from dttgf_core.pipeline import solve

    torch.set_num_threads(1)
    set_name, idx, config, data_dir = job
    cfg = parse_config(config)
    data = Path(data_dir)
    coords = load_set(data, set_name, idx + 1)[idx]
    ref = load_reference(data, set_name)[idx]
    t = time.perf_counter()
    res = solve(
        coords,
        solver=cfg["solver"],
        decoder=cfg["decoder"],
        warmup=cfg["warmup"],
        seed=idx,
        decoder_params=cfg["decoder_params"],
    )
    return {
        "set": set_name,
        "index": idx,
        "config": config,
        "commit": _commit(),
        "length": res.length,
        "reference": ref,
        "gap": res.length / ref - 1.0,
        "seconds": time.perf_counter() - t,
        "timings": res.timings,
        "date": str(datetime.date.today()),
        "host": platform.node(),
        "cpus": os.cpu_count(),
    }


def _load(path: Path) -> list[dict]:
    if not path.is_file():
        return []
    with open(path, encoding="utf-8") as fh:
        return [json.loads(line) for line in fh if line.strip()]


def summary(rows: list[dict]) -> str:
    by: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        by.setdefault((r["set"], r["config"]), []).append(r)
    out = [
        "| set | config | instances | mean gap vs LKH-3 | s/inst | dates |",
        "|---|---|---|---|---|---|",
    ]
    for (set_name, config), rs in sorted(by.items()):
        rs.sort(key=lambda r: r["index"])
        gap = sum(r["gap"] for r in rs) / len(rs)
        secs = sum(r["seconds"] for r in rs) / len(rs)
        idx = ",".join(str(r["index"]) for r in rs)
        dates = ",".join(sorted({r["date"] for r in rs}))
        out.append(
            f"| {set_name} | `{config}` | {len(rs)} ({idx}) | {100 * gap:.3f}% "
            f"| {secs:.1f} | {dates} |"
        )
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--set", default="tsp10000")
    ap.add_argument("--data", metavar="DIR", help=DATA_HELP)
    ap.add_argument("--start", type=int, default=0)
    ap.add_argument("--count", type=int, default=16)
    ap.add_argument("--procs", type=int, default=2)
    ap.add_argument("--config", action="append", default=[])
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--summary", action="store_true")
    args = ap.parse_args()
    if not args.summary:
        try:
            data = resolve_data_dir(args.data)
        except InvalidInputError as exc:
            ap.error(str(exc))
        done = {(r["set"], r["index"], r["config"]) for r in _load(args.out)}
        jobs = [
            (args.set, i, c, str(data))
            # Instance-major, so configs compared on the same instances finish together.
            for i in range(args.start, args.start + args.count)
            for c in args.config
            if (args.set, i, c) not in done
        ]
        print(
            f"# {datetime.date.today()} {platform.node()} {len(jobs)} instances to solve, "
            f"{len(done)} already in {args.out}",
            flush=True,
        )
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with mp.get_context("spawn").Pool(args.procs, maxtasksperchild=1) as pool:
            for row in pool.imap_unordered(_solve_one, jobs):
                with open(args.out, "a", encoding="utf-8") as fh:
                    fh.write(json.dumps(row) + "\n")
                print(
                    f"  {row['set']}[{row['index']}] gap={100 * row['gap']:.3f}% "
                    f"{row['seconds']:.0f}s {row['config']}",
                    flush=True,
                )
    print(summary(_load(args.out)))


if __name__ == "__main__":
    main()
