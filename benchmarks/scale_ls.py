"""`ls` on a uniform n = 100,000 instance for a fixed budget, against LKH-3 at the same budget.

    python benchmarks/scale_ls.py --n 100000 --budget 600

Each solver runs in its own subprocess so that its peak RSS is its own. Reports the
length against the Beardwood-Halton-Hammersley estimate 0.7124 * sqrt(n * A), A = 1.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

CHILD = r"""
import json, resource, sys, time
import numpy as np
n, budget, which = int(sys.argv[1]), float(sys.argv[2]), sys.argv[3]
c = np.random.default_rng(2026).random((n, 2))
t = time.perf_counter()
if which == "ls":
    import dttgf_core
    dttgf_core.solve(c[:300], decoder="ls", time_limit=1.0)
    t = time.perf_counter()
    r = dttgf_core.solve(c, decoder="ls", time_limit=budget, seed=0)
    tour, timings = r.tour, r.timings
else:
    sys.path.insert(0, "benchmarks")
    from anchors import run_elkai
    tour, timings = run_elkai(c, budget, 0), {}
wall = time.perf_counter() - t
from dttgf_core.instance import tour_length
L = tour_length(c, np.asarray(tour))
print(json.dumps({"which": which, "length": L, "bhh": L / (0.7124 * n ** 0.5), "wall_s": wall,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "timings": timings}))
"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--budget", type=float, default=600.0)
    ap.add_argument("--skip-elkai", action="store_true")
    args = ap.parse_args()
    for which in ("ls",) if args.skip_elkai else ("ls", "elkai"):
        out = subprocess.run([sys.executable, "-c", CHILD, str(args.n), str(args.budget), which],
                             capture_output=True, text=True)
        if out.returncode != 0:
            print(f"{which}: failed: {out.stderr[-1000:]}")
            continue
        row = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"{which:>5}: length={row['length']:.3f}  length/BHH={row['bhh']:.4f}  "
              f"wall={row['wall_s']:.0f}s  peak_rss={row['peak_rss_mb']:.0f} MB  "
              f"{json.dumps({k: round(v, 2) for k, v in row['timings'].items()})}", flush=True)


if __name__ == "__main__":
    main()
