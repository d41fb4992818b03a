"""Peak memory and stage times of one end-to-end solve per size, each in a fresh process.

    python benchmarks/scale.py 1000 10000 100000

Each size runs in its own subprocess so that ru_maxrss is that solve's peak
resident memory (numba, numpy and scipy included), not the parent's.
"""

from __future__ import annotations

import json
import subprocess
import sys

CHILD = r"""
import dataclasses, json, resource, sys, time
import numpy as np
import dttgf_core
n = int(sys.argv[1])
# Compile / load the numba kernels on a tiny instance first, so the timings
# below are the pipeline's and not the JIT's.
dttgf_core.solve(np.random.default_rng(0).random((300, 2)), seed=0)
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
c = np.random.default_rng(n).random((n, 2))
t = time.perf_counter()
r = dttgf_core.solve(c, seed=0)
wall = time.perf_counter() - t
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
print(json.dumps({"n": n, "wall_s": wall, "peak_rss_mb": peak / 1024,
                  "rss_after_warmup_mb": base / 1024, "length": r.length,
                  "bhh_ratio": r.length / (0.7124 * (n * 1.0) ** 0.5),
                  "timings": r.timings, "stats": dataclasses.asdict(r.stats)}))
"""


def main(sizes: list[int]) -> None:
    for n in sizes:
        out = subprocess.run([sys.executable, "-c", CHILD, str(n)], capture_output=True,
                             text=True, check=True)
        row = json.loads(out.stdout.strip().splitlines()[-1])
        pre = sum(v for k, v in row["timings"].items() if k != "decode")
        print(f"n={n:>7}  peak_rss={row['peak_rss_mb']:8.1f} MB  "
              f"(after kernel load {row['rss_after_warmup_mb']:.1f} MB)  "
              f"wall={row['wall_s']:.2f}s  "
              f"before-decode={pre:.2f}s  length/BHH={row['bhh_ratio']:.4f}  "
              + " ".join(f"{k}={v:.2f}" for k, v in row["timings"].items()), flush=True)


if __name__ == "__main__":
    main([int(a) for a in sys.argv[1:]] or [1000, 10_000, 100_000])
