"""Rows of the paper's Table I with our configurations, on Fu et al.'s sets.

    python benchmarks/fu_table.py --sets tsp500,tsp1000,tsp10000 --count 16 \
        --config softdist:sample2opt --config softdist:sample2opt:wu \
        --config 'softdist:sample2opt::{"or_opt": false}'

A config is ``solver:decoder[:wu|nowu][:decoder-params JSON]``. Gaps are mean
per-instance gaps against lkh3_reference.tsv; one markdown row per set x config.
Fu et al.'s sets and lkh3_reference.tsv are read from ``--data DIR`` or
``$DTTGF_DATA_DIR`` (the commands above assume the variable is set).
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform

from dttgf_core.bench import DATA_HELP, resolve_data_dir, run_bench
from dttgf_core.errors import InvalidInputError


def parse_config(text: str) -> dict:
    parts = text.split(":", 3)
    solver, decoder = parts[0], parts[1]
    wu = None
    if len(parts) > 2 and parts[2]:
        wu = {"wu": True, "nowu": False}[parts[2]]
    params = json.loads(parts[3]) if len(parts) > 3 and parts[3] else None
    return {"solver": solver, "decoder": decoder, "warmup": wu, "decoder_params": params}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sets", default="tsp500,tsp1000,tsp10000")
    ap.add_argument("--data", metavar="DIR", help=DATA_HELP)
    ap.add_argument("--count", type=int, default=16)
    ap.add_argument("--time-limit", type=float, default=None)
    ap.add_argument("--config", action="append", required=True)
    args = ap.parse_args()
    try:
        data = resolve_data_dir(args.data)
    except InvalidInputError as exc:
        ap.error(str(exc))
    print(f"# {datetime.date.today()} {platform.node()} {platform.processor() or ''} "
          f"count={args.count} time_limit={args.time_limit}")
    print("| set | solver | decoder | warm-up | decoder params | mean length | gap vs LKH-3 "
          "| s/inst | stage s/inst |")
    print("|---|---|---|---|---|---|---|---|---|")
    for set_name in args.sets.split(","):
        for text in args.config:
            cfg = parse_config(text)
            row = run_bench(set_name, data_dir=data, count=args.count,
                            time_limit=args.time_limit, **cfg)
            stages = ", ".join(f"{k} {v:.3f}" for k, v in row.stage_seconds.items())
            print(f"| {set_name} | {row.solver} | {row.decoder} | {row.warmup} | "
                  f"{json.dumps(cfg['decoder_params']) if cfg['decoder_params'] else '-'} | "
                  f"{row.mean_length:.4f} | {100 * row.mean_gap:.2f}% | {row.mean_seconds:.2f} | "
                  f"{stages} |", flush=True)


if __name__ == "__main__":
    main()
