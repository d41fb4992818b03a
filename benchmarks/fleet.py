"""Fleet benchmarks (issue 15): dttgf's routes against PyVRP, OR-Tools and LKH-3.

One command runs one table, prints it as markdown and appends one JSON line per solver
run to ``benchmarks/results/fleet_<table>.jsonl``. Run from the repository root with the
``bench`` extra (``pip install -e .[test,bench]``); OR-Tools lives in its own venv (see
:mod:`benchmarks.fleet_ortools`), named by ``--ortools-python`` (default: this
interpreter, which works where ortools happens to import):

    python -m benchmarks.fleet min-total --ortools-python ~/.venvs/ortools/bin/python
    python -m benchmarks.fleet min-max   --ortools-python ~/.venvs/ortools/bin/python
    python -m benchmarks.fleet open-path --lkh-no-total-limit
    python -m benchmarks.fleet big

Rough wall time with the defaults (one instance per set): min-total 2 sets x 4 sizes
(200, 1000, 5000, 20000) x up to 4 limits (targets 2, 10, 30, 100 routes; duplicates at
the reachability floor dropped) x 3 solvers at T = 10 / 30 / 60 / 120 s: about 2.5 h, most
of it at 20,000 (OR-Tools' Python callback is killed at 3 T + 60 s); split it with
``--sizes``. min-max 2 sets x n = 1000 x k = 2, 5, 10, 20 x 3 solvers at 30 s: about
15 min. open-path 2 sets x n = 1000 (10 s), 10,000 (60 s; LKH-3's matrix text ~20 s, its
preprocessing about a minute, ~3 GB): about 10 min. big: one run of 600 s plus loading.

Common: ``--dists uniform,clustered`` (:mod:`benchmarks.fleet_instances`), ``--instances``
(seeds ``--seed`` ..), ``--time`` (one budget for every size; default per size, see
``DEFAULT_TIME``), ``--solvers`` (a subset of the table's), ``--clock whole|search``;
min-total ``--sizes``, ``--routes`` (target route counts), ``--pyvrp-max-gb``; min-max
``--sizes``, ``--ks``; open-path ``--sizes``; big ``--n``, ``--routes``.

Each solver runs in its own subprocess, one after the other on the same instance, with
the same wall time ``T``: dttgf's ``time_limit`` (its whole ``solve`` call; kernels are
loaded on a small instance before the clock starts), an anchor's own time limit less the
time it spent building its model (``--clock whole``; ``search`` gives the search all of
``T``). A run is killed after ``--kill-factor * T + 60`` s ("timeout"). An answer that
came after ``--late-factor * T`` is checked and shown but marked late: the table says at
which n each anchor stops answering in time. Every answer goes through the same
checker (:func:`benchmarks.fleet_instances.check_routes`): each site once, every route
within the limit in float, lengths recomputed from the sites.

- **min-total** (range limit, one depot at the site nearest the centre): dttgf (one
  vehicle, sorties as needed) vs PyVRP (``max_distance`` on a vehicle type with as many
  vehicles as the greedy split needs x 1.5 + 2; dense integer matrices, since PyVRP takes
  no coordinates-only data: skipped above ``--pyvrp-max-gb``) vs OR-Tools (distance
  dimension, capacity = the limit, as many vehicles, callback over the coordinates).
  Limits: per target route count, see :func:`benchmarks.fleet_instances.limit_for_routes`.
- **min-max** (k vehicles, one closed route each, no range): dttgf vs LKH-3's min-max
  mTSP (elkai's raw ``solve_problem`` takes ``SALESMEN`` and ``MTSP_OBJECTIVE = MINMAX``)
  vs OR-Tools (global span cost on the distance dimension). The longest route of each.
- **open-path** (one vehicle from s to e, s nearest (0.1, 0.1), e nearest (0.9, 0.9)):
  dttgf vs LKH-3 on the same path problem: a dummy node at 0 from s and e and far from
  everything else, as an explicit (n+1)^2 integer matrix (elkai 2.0.1 reads only
  FULL_MATRIX and crashes on a FIXED_EDGES_SECTION). elkai's raw interface takes
  LKH-3's parameters, so LKH-3 gets the time directly (``RUNS = 1``, ``TIME_LIMIT`` and
  ``TOTAL_TIME_LIMIT``, rather than a number of runs); both walls shown. When reading the
  matrix and the ascent take longer than T, the total limit leaves LKH-3 no tour ("none");
  ``--lkh-no-total-limit`` lets it finish and shows how long it took. The
  matrix's text (0.8 GB at n = 10,000) is elkai's interface, not LKH-3's work, so this
  table's default clock is ``search``: LKH-3's time limits are all of T, and the text's
  seconds are a column of their own.
- **big**: dttgf only, n = 100,000 uniform, a limit for about 500 sorties, T = 600 s (the
  service allows jobs up to ``max_time_limit_s``, 3600 s by default): the routing stage's
  own seconds (``timings["route"]``, the split's cost), the whole call, routes, peak RSS
  of the solving process (``ru_maxrss``).

Leaving vehicles out changes nothing: the single-tour rows are re-checked by the
existing commands (``python benchmarks/anchors.py --set tsp1000 --budget 2 --count 16``
and ``python benchmarks/fu_table.py --count 16 --config softdist:sample2opt``), whose
figures in BENCHMARKS.md must not move.
"""

from __future__ import annotations

import argparse
import atexit
import datetime
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.fleet_instances import (
    DISTS,
    Check,
    central_site,
    check_routes,
    greedy_split_count,
    hilbert_order,
    limit_for_routes,
    make_instance,
    nearest_site,
)

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
# Seconds per run by size when --time is not given.
DEFAULT_TIME = {200: 10.0, 1000: 30.0, 5000: 60.0, 10000: 60.0, 20000: 120.0, 100000: 600.0}
# Integer distances for the anchors: coordinates (unit square) x SCALE.
SCALE = 1e6
LABEL = {"dttgf": "dttgf", "pyvrp": "PyVRP", "ortools": "OR-Tools", "lkh-mtsp": "LKH-3",
         "lkh-path": "LKH-3"}


def budget_for(n: int, given: float | None) -> float:
    if given is not None:
        return given
    keys = sorted(DEFAULT_TIME)
    return DEFAULT_TIME[min(keys, key=lambda k: abs(math.log(k / n)))]


def machine() -> dict[str, Any]:
    cpu = ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"host": platform.node(), "cpu": cpu, "cpus": os.cpu_count(),
            "loadavg": list(os.getloadavg())}


def commit() -> str:
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                              capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=ROOT, capture_output=True, text=True).stdout.strip()
        return head + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


class Runner:
    """Runs one solver request in a subprocess and checks its answer."""

    def __init__(self, args: argparse.Namespace, table: str) -> None:
        self.args = args
        self.table = table
        self.tmp = Path(tempfile.mkdtemp(prefix="fleet-bench-"))
        atexit.register(shutil.rmtree, self.tmp, ignore_errors=True)
        self.out = Path(args.results) / f"fleet_{table}.jsonl"
        self.records: list[dict[str, Any]] = []
        self.meta: dict[str, Any] = {"date": str(datetime.date.today()), "commit": commit(),
                     "machine": machine(), "argv": sys.argv[1:]}

    def prime(self, mode: str) -> None:
        """Run dttgf once, untimed and unrecorded, so that numba compiles (or loads) every
        kernel of ``mode`` into its on-disk cache before the first timed run: a cold
        cache cost the first smoke run's routing stage 8 s, more than the warm-up on a
        small instance inside each run reaches."""
        c = make_instance("uniform", 400, 12345)
        depot = central_site(c)
        limit = 1.3 * 2 * float(np.hypot(*(c - c[depot]).T).max())
        req = {"coords": str(self.coords_file(c, "prime")), "mode": mode, "depot": depot,
               "vehicles": 3, "start": 0, "end": 1, "time_s": 1.0, "solver": "dttgf",
               "max_distance": limit}
        for r in ({"max_distance": limit * 4}, {}):
            rfile = self.tmp / "req-prime.json"
            rfile.write_text(json.dumps(dict(req, **r)))
            subprocess.run([sys.executable, "-m", "benchmarks.fleet_runners", str(rfile)],
                           capture_output=True, cwd=ROOT, env=self.env(), timeout=900)

    def env(self) -> dict[str, str]:
        return dict(os.environ, PYTHONPATH=os.pathsep.join(
            [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))

    def coords_file(self, coords: np.ndarray, name: str) -> Path:
        p = self.tmp / f"{name}.npy"
        if not p.exists():
            np.save(p, coords)
        return p

    def run(self, solver: str, req: dict[str, Any], coords: np.ndarray,
            check: dict[str, Any], row: dict[str, Any]) -> dict[str, Any]:
        req = dict(req, solver=solver, scale=SCALE, clock=self.args.clock,
                   seed=row.get("seed", 0), lkh_total_limit=not self.args.lkh_no_total_limit)
        rfile = self.tmp / f"req-{solver}.json"
        rfile.write_text(json.dumps(req))
        if solver == "ortools":
            cmd = [self.args.ortools_python, str(ROOT / "benchmarks" / "fleet_ortools.py"),
                   str(rfile)]
        else:
            cmd = [sys.executable, "-m", "benchmarks.fleet_runners", str(rfile)]
        env = self.env()
        T = float(req["time_s"])
        kill = self.args.kill_factor * T + 60.0
        rec: dict[str, Any] = dict(row, solver=solver, time_s=T)
        t = time.perf_counter()
        try:
            p = subprocess.run(cmd, capture_output=True, text=True, timeout=kill, cwd=ROOT,
                               env=env)
        except subprocess.TimeoutExpired:
            rec.update(status="timeout", proc_s=time.perf_counter() - t,
                       note=f"killed after {kill:.0f} s")
            return self.emit(rec)
        except OSError as exc:  # e.g. a wrong --ortools-python
            rec.update(status="error", proc_s=0.0, note=f"{cmd[0]}: {exc}")
            return self.emit(rec)
        rec["proc_s"] = time.perf_counter() - t
        try:
            out = json.loads(p.stdout.strip().splitlines()[-1])
        except (IndexError, json.JSONDecodeError):
            rec.update(status="error", note=(p.stderr or p.stdout)[-800:])
            return self.emit(rec)
        routes = out.pop("routes", None)
        rec.update({k: v for k, v in out.items() if k != "error"})
        if routes is None:
            rec.update(status="error" if "error" in out else "none",
                       note=out.get("error", out.get("note", "no solution returned")))
            return self.emit(rec)
        c = check_routes(coords, routes, **check)
        rec.update(total=c.total, longest=c.longest, routes=c.n_routes,
                   check_errors=c.errors)
        if solver == "dttgf" and "vehicles_of_routes" in out:
            rec["longest_vehicle"] = vehicle_max(c, out.pop("vehicles_of_routes"))
            rec.pop("vehicles_of_routes", None)
        if not c.ok:
            rec["status"] = "infeasible"
        elif float(out.get("wall_s", rec["proc_s"])) > self.args.late_factor * T:
            rec["status"] = "late"
        else:
            rec["status"] = "ok"
        return self.emit(rec)

    def emit(self, rec: dict[str, Any]) -> dict[str, Any]:
        rec = dict(self.meta, table=self.table, **rec)
        self.records.append(rec)
        self.out.parent.mkdir(parents=True, exist_ok=True)
        with self.out.open("a") as f:
            f.write(json.dumps(rec) + "\n")
        print(f"  {rec.get('dist', '')} n={rec.get('n')} {rec['solver']:<9} "
              f"{rec['status']:<10} total={rec.get('total', float('nan')):.4f} "
              f"longest={rec.get('longest', float('nan')):.4f} routes={rec.get('routes')} "
              f"wall={rec.get('wall_s', rec.get('proc_s', 0.0)):.1f}s "
              f"{rec.get('note', '')[:200]}", flush=True)
        return rec


    def summary(self) -> str:
        """Per solver: the sizes at which every run answered in time (status ok), and
        the others with their statuses."""
        out = []
        for sv in dict.fromkeys(r["solver"] for r in self.records):
            by_n: dict[int, set[str]] = {}
            for r in self.records:
                if r["solver"] == sv:
                    by_n.setdefault(int(r["n"]), set()).add(r["status"])
            good = [n for n, st in sorted(by_n.items()) if st == {"ok"}]
            bad = [f"{n} ({', '.join(sorted(st - {'ok'}))})"
                   for n, st in sorted(by_n.items()) if st != {"ok"}]
            out.append(f"- {LABEL.get(sv, sv)}: answered in time at n = "
                       f"{', '.join(map(str, good)) or 'none'}"
                       + (f"; not always at n = {'; '.join(bad)}" if bad else ""))
        return "\n".join(out)


def vehicle_max(c: Check, vehicles: list[int]) -> float:
    """The longest vehicle workload, summing the (nonempty) routes of each vehicle."""
    load: dict[int, float] = {}
    for v, length in zip(vehicles[:len(c.lengths)], c.lengths, strict=False):
        load[v] = load.get(v, 0.0) + length
    return max(load.values(), default=0.0)


def cell(rec: dict[str, Any] | None, key: str = "total") -> str:
    if rec is None:
        return "-"
    st = rec["status"]
    if st in ("ok", "late", "infeasible") and key in rec:
        s = f"{rec[key]:.4f} ({rec['routes']} r, {rec.get('wall_s', rec['proc_s']):.1f} s)"
        return s if st == "ok" else f"{s} **{st}**"
    return f"{st}" + (f" ({rec['note'][:60]})" if rec.get("note") else "")


def ratio(a: dict[str, Any] | None, b: dict[str, Any] | None, key: str = "total") -> str:
    if not a or not b or a["status"] not in ("ok", "late") or b["status"] not in ("ok", "late"):
        return "-"
    late = " (late)" if "late" in (a["status"], b["status"]) else ""
    return f"{100.0 * (a[key] / b[key] - 1.0):+.2f}%{late}"


def instances(args: argparse.Namespace, sizes: list[int]) -> list[tuple[str, int, int,
                                                                        np.ndarray]]:
    out = []
    for dist in args.dists:
        for n in sizes:
            for s in range(args.seed, args.seed + args.instances):
                out.append((dist, n, s, make_instance(dist, n, s)))
    return out


def table_min_total(args: argparse.Namespace) -> None:
    R = Runner(args, "min_total")
    solvers = args.solvers or ["dttgf", "pyvrp", "ortools"]
    if "dttgf" in solvers:
        R.prime("min_total")
    lines = []
    for dist, n, seed, coords in instances(args, args.sizes):
        depot = central_site(coords)
        T = budget_for(n, args.time)
        f = R.coords_file(coords, f"{dist}-{n}-{seed}")
        seen: set[float] = set()
        order = hilbert_order(coords)
        for target in args.routes:
            lim = limit_for_routes(coords, depot, target)
            if lim.limit in seen:
                continue
            seen.add(lim.limit)
            greedy = greedy_split_count(coords, order, depot, lim.limit)
            vehicles = min(n - 1, math.ceil(1.5 * greedy) + 2)
            row = {"dist": dist, "n": n, "seed": seed, "depot": depot, "target": target,
                   "limit": lim.limit, "factor": lim.factor, "at_floor": lim.at_floor,
                   "greedy_routes": greedy, "vehicles": vehicles}
            req = {"coords": str(f), "mode": "min_total", "depot": depot,
                   "max_distance": lim.limit, "vehicles": vehicles, "time_s": T}
            recs: dict[str, dict[str, Any]] = {}
            for s in solvers:
                if s == "pyvrp" and 3 * 8 * n * n / 2**30 > args.pyvrp_max_gb:
                    recs[s] = R.emit(dict(row, solver=s, time_s=T, status="skipped",
                                          note=f"needs ~{3 * 8 * n * n / 2**30:.1f} GB of "
                                               "dense matrices"))
                    continue
                recs[s] = R.run(s, req, coords, {"start": depot, "max_distance": lim.limit},
                                row)
            lines.append(
                f"| {dist} | {n} | {target} | {lim.limit:.4f} ({lim.factor:.2f}) | {T:g} | "
                + " | ".join(cell(recs.get(s)) for s in ("dttgf", "pyvrp", "ortools"))
                + f" | {ratio(recs.get('dttgf'), recs.get('pyvrp'))} | "
                f"{ratio(recs.get('dttgf'), recs.get('ortools'))} |")
    print(f"\n{R.meta['date']} commit {R.meta['commit']} {R.meta['machine']['cpu']} "
          f"({R.meta['machine']['cpus']} CPUs), clock={args.clock}")
    print("| set | n | target routes | limit (x 2 dmax) | T s | dttgf total | PyVRP total | "
          "OR-Tools total | dttgf vs PyVRP | dttgf vs OR-Tools |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    print("\n".join(lines))
    print(R.summary())


def table_min_max(args: argparse.Namespace) -> None:
    R = Runner(args, "min_max")
    solvers = args.solvers or ["dttgf", "lkh-mtsp", "ortools"]
    if "dttgf" in solvers:
        R.prime("min_max")
    lines = []
    for dist, n, seed, coords in instances(args, args.sizes):
        depot = central_site(coords)
        T = budget_for(n, args.time)
        f = R.coords_file(coords, f"{dist}-{n}-{seed}")
        for k in args.ks:
            row = {"dist": dist, "n": n, "seed": seed, "depot": depot, "k": k}
            req = {"coords": str(f), "mode": "min_max", "depot": depot, "vehicles": k,
                   "time_s": T}
            recs = {s: R.run(s, req, coords, {"start": depot, "max_routes": k}, row)
                    for s in solvers}
            lines.append(
                f"| {dist} | {n} | {k} | {T:g} | "
                + " | ".join(cell(recs.get(s), "longest")
                             for s in ("dttgf", "lkh-mtsp", "ortools"))
                + f" | {ratio(recs.get('dttgf'), recs.get('lkh-mtsp'), 'longest')} | "
                f"{ratio(recs.get('dttgf'), recs.get('ortools'), 'longest')} | "
                + " / ".join(f"{recs[s]['total']:.3f}" if "total" in recs.get(s, {}) else "-"
                             for s in ("dttgf", "lkh-mtsp", "ortools")) + " |")
    print(f"\n{R.meta['date']} commit {R.meta['commit']} {R.meta['machine']['cpu']} "
          f"({R.meta['machine']['cpus']} CPUs), clock={args.clock}")
    print("| set | n | k | T s | dttgf longest | LKH-3 longest | OR-Tools longest | "
          "dttgf vs LKH-3 | dttgf vs OR-Tools | totals (dttgf / LKH-3 / OR-Tools) |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    print("\n".join(lines))
    print(R.summary())


def table_open_path(args: argparse.Namespace) -> None:
    R = Runner(args, "open_path")
    solvers = args.solvers or ["dttgf", "lkh-path"]
    if "dttgf" in solvers:
        R.prime("path")
    lines = []
    for dist, n, seed, coords in instances(args, args.sizes):
        s, e = nearest_site(coords, (0.1, 0.1)), nearest_site(coords, (0.9, 0.9))
        T = budget_for(n, args.time)
        f = R.coords_file(coords, f"{dist}-{n}-{seed}")
        row = {"dist": dist, "n": n, "seed": seed, "start": s, "end": e}
        req = {"coords": str(f), "mode": "path", "start": s, "end": e, "time_s": T}
        check = {"start": s, "end": e, "max_routes": 1}
        recs: dict[str, dict[str, Any]] = {}
        for sv in solvers:
            gb = 9 * (n + 1) ** 2 / 2**30
            if sv == "lkh-path" and gb > args.lkh_max_gb:
                recs[sv] = R.emit(dict(row, solver=sv, time_s=T, status="skipped",
                                       note=f"matrix text ~{gb:.1f} GB"))
                continue
            recs[sv] = R.run(sv, req, coords, check, row)
        ours, lkh = recs.get("dttgf"), recs.get("lkh-path")
        lines.append(f"| {dist} | {n} | {T:g} | {cell(ours)} | {cell(lkh)} | "
                     f"{lkh.get('setup_s', float('nan')) if lkh else float('nan'):.2f} | "
                     f"{ratio(ours, lkh)} |")
    print(f"\n{R.meta['date']} commit {R.meta['commit']} {R.meta['machine']['cpu']} "
          f"({R.meta['machine']['cpus']} CPUs), clock={args.clock}")
    print("| set | n | T s | dttgf length | LKH-3 length (dummy node) | LKH-3 matrix text s | "
          "dttgf vs LKH-3 |")
    print("|---|---|---|---|---|---|---|")
    print("\n".join(lines))
    print(R.summary())


def table_big(args: argparse.Namespace) -> None:
    R = Runner(args, "big")
    R.prime("min_total")
    lines = []
    for dist in args.dists:
        coords = make_instance(dist, args.n, args.seed)
        depot = central_site(coords)
        T = budget_for(args.n, args.time)
        lim = limit_for_routes(coords, depot, args.routes[0])
        f = R.coords_file(coords, f"{dist}-{args.n}-{args.seed}")
        row = {"dist": dist, "n": args.n, "seed": args.seed, "depot": depot,
               "target": args.routes[0], "limit": lim.limit, "factor": lim.factor,
               "greedy_routes": lim.greedy_routes, "max_sites": args.max_sites}
        req = {"coords": str(f), "mode": "min_total", "depot": depot,
               "max_distance": lim.limit, "time_s": T, "max_sites": args.max_sites}
        rec = R.run("dttgf", req, coords, {"start": depot, "max_distance": lim.limit,
                                           "max_sites": args.max_sites}, row)
        tm = rec.get("timings", {})
        lines.append(f"| {dist} | {args.n} | {lim.limit:.4f} ({lim.factor:.2f}) | "
                     f"{args.max_sites or '-'} | {T:g} | "
                     f"{rec['status']} | {rec.get('routes', '-')} | "
                     f"{rec.get('total', float('nan')):.3f} | "
                     f"{tm.get('route', float('nan')):.3f} | "
                     f"{rec.get('wall_s', float('nan')):.1f} | "
                     f"{rec.get('peak_rss_mb', float('nan')):.0f} |")
    print(f"\n{R.meta['date']} commit {R.meta['commit']} {R.meta['machine']['cpu']} "
          f"({R.meta['machine']['cpus']} CPUs)")
    print("| set | n | limit (x 2 dmax) | max_sites | T s | status | routes | total | "
          "route stage s | whole call s | peak RSS MB |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    print("\n".join(lines))
    print(R.summary())


def ints(s: str) -> list[int]:
    return [int(x) for x in s.split(",") if x]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="table", required=True)
    common = argparse.ArgumentParser(add_help=False)
    # Defaults that differ by table are None here and resolved below: set_defaults on a
    # sub-parser would change the shared parent's action for every table.
    common.add_argument("--dists", type=lambda s: s.split(","), default=None,
                        help="default: uniform,clustered (big: uniform)")
    common.add_argument("--seed", type=int, default=0)
    common.add_argument("--instances", type=int, default=1)
    common.add_argument("--time", type=float, default=None,
                        help="seconds per run (default: by size, DEFAULT_TIME)")
    common.add_argument("--solvers", type=lambda s: s.split(","), default=None)
    common.add_argument("--clock", choices=("whole", "search"), default=None,
                        help="whole: an anchor's search gets T less its model building; "
                             "search: all of T (open-path's default)")
    common.add_argument("--kill-factor", type=float, default=3.0)
    common.add_argument("--late-factor", type=float, default=1.5)
    common.add_argument("--ortools-python", default=sys.executable)
    common.add_argument("--lkh-no-total-limit", action="store_true",
                        help="LKH-3 gets TIME_LIMIT only (its search), not TOTAL_TIME_LIMIT "
                             "too, so it answers however long its preprocessing takes")
    common.add_argument("--results", default=str(RESULTS))
    p = sub.add_parser("min-total", parents=[common])
    p.add_argument("--sizes", type=ints, default=[200, 1000, 5000, 20000])
    p.add_argument("--routes", type=ints, default=[2, 10, 30, 100])
    p.add_argument("--pyvrp-max-gb", type=float, default=16.0)
    p.set_defaults(func=table_min_total)
    p = sub.add_parser("min-max", parents=[common])
    p.add_argument("--sizes", type=ints, default=[1000])
    p.add_argument("--ks", type=ints, default=[2, 5, 10, 20])
    p.set_defaults(func=table_min_max)
    p = sub.add_parser("open-path", parents=[common])
    p.add_argument("--sizes", type=ints, default=[1000, 10000])
    p.add_argument("--lkh-max-gb", type=float, default=4.0,
                   help="skip LKH-3 when its matrix text would be larger")
    p.set_defaults(func=table_open_path)
    p = sub.add_parser("big", parents=[common])
    p.add_argument("--n", type=int, default=100_000)
    p.add_argument("--routes", type=ints, default=[500])
    p.add_argument("--max-sites", type=int, default=None,
                   help="waypoints per route at most (a mission-item cap), on top of the "
                        "range limit: at the range's floor 100,000 sites need ~350 routes, "
                        "and a cap of 200 forces 500 or more")
    p.set_defaults(func=table_big)
    args = ap.parse_args(argv)
    if args.dists is None:
        args.dists = ["uniform"] if args.table == "big" else list(DISTS)
    if args.clock is None:
        args.clock = "search" if args.table == "open-path" else "whole"
    args.func(args)


if __name__ == "__main__":
    main()
