"""A million uniform sites through `dttgf solve`, everything included, beside LKH-3.

    python -m benchmarks.million --time-limit 560 --lkh-limit 600

Writes n uniform points on the unit square (seed 2026) to a CSV, then runs
``dttgf solve pts.csv --time-limit T --out tour.json`` under ``/usr/bin/time -v`` (wall
time and peak RSS of the whole process: reading, kernel loading, planning, writing) and
reports the tour's length against the Beardwood-Halton-Hammersley estimate
0.7124 * sqrt(n * A), A = 1. With ``--lkh-limit`` LKH-3 (elkai, Delaunay candidates, the
settings of ``benchmarks/anchors.py``) gets that ``TIME_LIMIT`` in a subprocess of its own,
killed at ``--lkh-kill`` seconds of wall time; a kill is reported as "no tour". The two
run one after the other, never at once.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

LKH_CHILD = r"""
import json, resource, sys, time
import numpy as np
sys.path.insert(0, "benchmarks")
from anchors import run_elkai
c = np.loadtxt(sys.argv[1], delimiter=",", skiprows=1)
t = time.perf_counter()
tour = run_elkai(c, float(sys.argv[2]), 0)
print(json.dumps({"tour": tour.tolist(), "wall_s": time.perf_counter() - t,
                  "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def bhh(c: np.ndarray, tour: np.ndarray) -> tuple[float, float]:
    t = np.asarray(tour, dtype=np.int64)
    assert np.array_equal(np.sort(t), np.arange(c.shape[0])), "not a tour over every site"
    d = c[t] - c[np.roll(t, -1)]
    length = float(np.hypot(d[:, 0], d[:, 1]).sum())
    return length, length / (0.7124 * np.sqrt(c.shape[0]))


def time_v(out: str) -> tuple[float, float]:
    wall = re.search(r"Elapsed \(wall clock\) time.*: (?:(\d+):)?(\d+):([\d.]+)", out)
    rss = re.search(r"Maximum resident set size \(kbytes\): (\d+)", out)
    assert wall and rss, out[-2000:]
    h, m, s = wall.groups()
    return (int(h or 0) * 3600 + int(m) * 60 + float(s), int(rss.group(1)) / 1024)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=1_000_000)
    ap.add_argument("--time-limit", type=float, default=560.0)
    ap.add_argument("--decoder-params", default=None)
    ap.add_argument("--lkh-limit", type=float, default=None)
    ap.add_argument("--lkh-kill", type=float, default=900.0)
    ap.add_argument("--skip-ours", action="store_true")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="dttgf-million-"))
    c = np.random.default_rng(2026).random((args.n, 2))
    csv = work / "pts.csv"
    np.savetxt(csv, c, delimiter=",", header="x,y", comments="", fmt="%.12f")
    print(f"# n={args.n} csv={csv} commit={os.popen('git rev-parse --short HEAD').read().strip()}"
          f" date={time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}", flush=True)
    failed = False
    if not args.skip_ours:
        out = work / "tour.json"
        # The console script of this interpreter's environment, as a user's shell finds it
        # once the venv is active; PATH when the interpreter has none beside it.
        exe = Path(sys.executable).parent / "dttgf"
        cmd = ["/usr/bin/time", "-v", str(exe) if exe.exists() else "dttgf", "solve", str(csv),
               "--time-limit", str(args.time_limit), "--out", str(out), "-q"]
        if args.decoder_params:
            cmd += ["--decoder-params", args.decoder_params]
        load0 = os.getloadavg()[0]
        run = subprocess.run(cmd, capture_output=True, text=True)
        if run.returncode != 0:
            print(f"dttgf: failed rc={run.returncode}: {run.stderr[-2000:]}")
            failed = True
        else:
            wall, rss = time_v(run.stderr)
            res = json.loads(out.read_text())
            length, ratio = bhh(c, res["tour"])
            print(json.dumps({"which": "dttgf", "time_limit": args.time_limit,
                              "decoder_params": args.decoder_params, "wall_s": round(wall, 1),
                              "peak_rss_mb": round(rss), "length": round(length, 3),
                              "bhh": round(ratio, 5), "timings": res.get("timings"),
                              "startup_s": res.get("startup_s"),
                              "load": [round(load0, 2), round(os.getloadavg()[0], 2)]}),
                  flush=True)
    if args.lkh_limit is not None:
        t = time.perf_counter()
        try:
            run = subprocess.run([sys.executable, "-c", LKH_CHILD, str(csv), str(args.lkh_limit)],
                                 capture_output=True, text=True, timeout=args.lkh_kill)
            wall = time.perf_counter() - t
            if run.returncode != 0:
                print(json.dumps({"which": "LKH-3", "status": f"failed rc={run.returncode}",
                                  "wall_s": round(wall, 1), "stderr": run.stderr[-500:]}))
            else:
                row = json.loads(run.stdout.strip().splitlines()[-1])
                length, ratio = bhh(c, row["tour"])
                print(json.dumps({"which": "LKH-3", "time_limit": args.lkh_limit,
                                  "wall_s": round(wall, 1),
                                  "peak_rss_mb": round(row["peak_rss_mb"]),
                                  "length": round(length, 3), "bhh": round(ratio, 5)}))
        except subprocess.TimeoutExpired:
            print(json.dumps({"which": "LKH-3", "time_limit": args.lkh_limit,
                              "status": f"no tour: killed after {args.lkh_kill:.0f} s"}))
    if failed:
        sys.exit(1)


if __name__ == "__main__":
    main()
