"""The ``dttgf`` command line: ``solve`` and ``bench``."""

from __future__ import annotations

import argparse
import gc
import io
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dttgf_core import defaults
from dttgf_core.errors import DTTGFError, InvalidInputError

# When this command's own code started: the origin of ``startup_s``, what a call spends
# before planning. The console script imports this module first, so its first ``main``
# counts from here (imports included); a later ``main`` in the same process from its call.
_STARTED = time.perf_counter()
_CALLS = 0
_started = _STARTED

if TYPE_CHECKING:
    from dttgf_core.io import SiteTable
    from dttgf_core.routing import Plan, Route


class ProgressBar:
    """Callbacks that draw one tqdm bar on stderr: stages, then the best length."""

    def __init__(self, time_limit: float | None, enabled: bool = True) -> None:
        from tqdm import tqdm

        from dttgf_core.pipeline import STAGES

        self._stages = list(STAGES)
        self._bar = tqdm(total=len(self._stages), file=sys.stderr, disable=not enabled,
                         bar_format="{desc} |{bar}| {n_fmt}/{total_fmt} stages "
                                    "[{elapsed}]{postfix}")
        self._best: float | None = None

    def on_stage_start(self, stage: str) -> None:
        self._bar.set_description_str(f"dttgf {stage:<9}")

    def on_stage_end(self, stage: str, seconds: float) -> None:
        self._bar.update(self._stages.index(stage) + 1 - self._bar.n)

    def on_improvement(self, stage: str, length: float, elapsed: float) -> None:
        self._best = length
        self._bar.set_postfix_str(f"best={length:.6g}", refresh=True)

    def should_stop(self) -> bool:
        return False

    def close(self) -> None:
        self._bar.update(len(self._stages) - self._bar.n)
        self._bar.close()


def _bool_opt(p: argparse.ArgumentParser, name: str, help_: str,
              default: bool | None = None) -> None:
    p.add_argument(f"--{name}", dest=name, action=argparse.BooleanOptionalAction,
                   default=default, help=help_)


def _json_params(text: str | None, what: str) -> dict:
    if not text:
        return {}
    try:
        val = json.loads(text)
    except json.JSONDecodeError as exc:
        raise DTTGFError(f"--{what}: not JSON: {exc}") from None
    if not isinstance(val, dict):
        raise DTTGFError(f"--{what}: expected a JSON object")
    return val


def _load_kernels(args: argparse.Namespace, routing: bool = False, n: int = 0) -> float:
    """Load the chosen solver's and decoder's kernels (and with ``routing`` the fleet
    kernels; for ``n`` sites above `ls`'s ``partition_n``, its cell-by-cell search's)
    before ``--time-limit`` starts (:func:`dttgf_core.pipeline.load_kernels`).
    Returns seconds."""
    from dttgf_core.decoders.ls import LSParams
    from dttgf_core.pipeline import load_kernels

    dparams = _json_params(args.decoder_params, "decoder-params")
    above = n > int((dparams or {}).get("partition_n", LSParams().partition_n))
    return load_kernels(solver=args.solver, decoder=args.decoder, warmup=args.warmup,
                        solver_params=_json_params(args.solver_params, "solver-params"),
                        decoder_params=dparams, routing=routing, partition=above)


def _startup(kernels_s: float | None, quiet: bool) -> dict[str, float]:
    """What the call spent before planning: ``total`` from this command's start (imports,
    reading the sites, ``kernels``: their loading, done only under a time limit), none of
    it in ``--time-limit`` (docs/decisions.md §25)."""
    total = time.perf_counter() - _started
    if kernels_s is not None and not quiet:
        print(f"kernels loaded in {kernels_s:.2f}s, planning starts {total:.2f}s after the "
              "command (neither counted in --time-limit)", file=sys.stderr)
    return {"total": total, "kernels": kernels_s or 0.0}


def _site_ref(text: str) -> int | str:
    """A site named on the command line: an integer when it reads as one (an id, else a
    0-based row, as in ``--vehicles``), else an id."""
    t = text.strip()
    try:
        return int(t)
    except ValueError:
        return t


def _vehicles(text: str) -> tuple[Any, Any]:
    """``--vehicles``: a JSON list of vehicles, or an object with ``vehicles`` (and
    ``objective``); ``@FILE`` reads the JSON from FILE."""
    if text.startswith("@"):
        try:
            text = Path(text[1:]).read_text(encoding="utf-8")
        except OSError as exc:
            raise InvalidInputError("--vehicles", f"cannot read {text[1:]}: "
                                    f"{exc.strerror}") from None
    try:
        val = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InvalidInputError("--vehicles", f"not JSON: {exc}") from None
    if isinstance(val, dict):
        extra = set(val) - {"vehicles", "objective"}
        if extra:
            raise InvalidInputError("--vehicles", f"unknown keys {sorted(extra)}; expected "
                                    "'vehicles' and 'objective'")
        return val.get("vehicles"), val.get("objective")
    return val, None


def _route_doc(plan: Plan, sites: SiteTable) -> list[dict[str, Any]]:
    """Each route: its sites (ids, else rows) in flying order, and its ``end`` in the
    words of ``--vehicles``: "start" (closed), the end site, or null (open path)."""
    def end(r: Route) -> object:
        return "start" if r.closed else None if r.open_path else sites.label(int(r.sites[-1]))

    return [{"vehicle": plan.label(r), "sortie": r.sortie,
             "sites": [sites.label(int(i)) for i in r.sites], "closed": r.closed,
             "end": end(r), "length": r.length, "duration_s": r.duration}
            for r in plan.routes]


def _write_export(path: Path, plan: Plan, sites: SiteTable, alt_m: float) -> list[Path]:
    """Write ``--export``; a mission format for several routes becomes one file per route
    beside ``path``, named ``<stem>-<vehicle>-<sortie><suffix>`` (what a ground station
    opens directly, unlike a zip)."""
    import zipfile

    from dttgf_core.export import export, format_for_suffix

    out = export(format_for_suffix(path.suffix), plan, sites, default_alt_m=alt_m,
                 name=path.stem)
    if out.media_type != "application/zip":
        path.write_bytes(out.data)
        return [path]
    written = []
    with zipfile.ZipFile(io.BytesIO(out.data)) as zf:
        for member in zf.namelist():
            target = path.parent / member
            target.write_bytes(zf.read(member))
            written.append(target)
    return written


def _cmd_solve(args: argparse.Namespace) -> int:
    from dttgf_core.io import read_sites
    from dttgf_core.pipeline import solve
    from dttgf_core.routing.spec import fleet_from_spec, site_row

    sites = read_sites(args.input, args.format, args.instance)
    geo = sites.kind == "geo"
    if geo:
        from dttgf_core.checks import site_warnings
        from dttgf_core.geo import geodesic_plan, project, route_length

        # Planar units are the caller's, so the checks' 10 km bound means nothing there.
        for w in site_warnings(sites.coords, geographic=True, ids=sites.ids):
            print(f"dttgf: warning: {w.detail}", file=sys.stderr)

        # Solve on a local metric plane, so --vehicles distances are metres.
        coords = project(sites.lat, sites.lon)
    else:
        coords = sites.coords
    home = defaults.HOME if args.home is None else site_row(
        _site_ref(args.home), sites.ids, sites.n, "--home")
    fleet = None
    if args.vehicles is not None:
        vehicles, objective = _vehicles(args.vehicles)
        fleet = fleet_from_spec(vehicles, args.objective or objective or defaults.OBJECTIVE,
                                ids=sites.ids, n=sites.n)
    elif args.objective is not None:
        raise InvalidInputError("--objective", "needs --vehicles")
    if args.export is not None:
        from dttgf_core.export import format_for_suffix

        # A bad suffix fails before the solve, not after it.
        format_for_suffix(Path(args.export).suffix)
    kernels_s = _load_kernels(args, routing=fleet is not None, n=sites.n) \
        if args.time_limit is not None else None
    bar = ProgressBar(args.time_limit, enabled=not args.quiet)
    startup = _startup(kernels_s, args.quiet)
    try:
        res = solve(coords, solver=args.solver, decoder=args.decoder, warmup=args.warmup,
                    time_limit=args.time_limit, seed=args.seed, callbacks=bar,
                    solver_params=_json_params(args.solver_params, "solver-params"),
                    decoder_params=_json_params(args.decoder_params, "decoder-params"),
                    deterministic=args.deterministic, home=home, fleet=fleet,
                    hold_s=sites.holds())
    finally:
        bar.close()
    plan = res.plan
    length = res.length
    if geo:
        plan = geodesic_plan(plan, sites.lat, sites.lon)
        length = route_length(sites.lat, sites.lon, res.tour, closed=True)
    doc = {"n": sites.n, "tour": res.tour.tolist(), "length": length,
           "solver": res.solver, "decoder": res.decoder, "seed": res.seed,
           "deterministic": res.stats.deterministic, "timings": res.timings,
           "startup_s": startup,
           # Geographic sites: every length in geodesic metres; planar: input units.
           "kind": sites.kind, "unit": "m" if geo else "input",
           "routes": _route_doc(plan, sites),
           "totals": {"length": plan.total_length, "max_route": plan.max_route_length,
                      "max_vehicle": plan.max_vehicle_length, "n_routes": plan.n_routes}}
    if args.export is not None:
        for path in _write_export(Path(args.export), plan, sites, args.alt_m):
            print(f"wrote {path}", file=sys.stderr)
    text = json.dumps(doc)
    if args.out:
        Path(args.out).write_text(text + "\n", encoding="utf-8")
        print(f"wrote {args.out}: n={doc['n']} length={length:.6g} "
              f"routes={plan.n_routes} in {sum(res.timings.values()):.2f}s", file=sys.stderr)
    else:
        print(text)
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from dttgf_core.bench import run_bench

    if args.time_limit is not None:
        secs = _load_kernels(args)
        if not args.quiet:
            print(f"kernels loaded in {secs:.2f}s (not counted in --time-limit)",
                  file=sys.stderr)
    t = time.perf_counter()
    row = run_bench(args.set, data_dir=Path(args.data) if args.data else None,
                    count=args.count, solver=args.solver, decoder=args.decoder,
                    warmup=args.warmup, time_limit=args.time_limit, seed=args.seed,
                    solver_params=_json_params(args.solver_params, "solver-params"),
                    decoder_params=_json_params(args.decoder_params, "decoder-params"),
                    progress=not args.quiet, deterministic=args.deterministic)
    print(row.format())
    print(f"total {time.perf_counter() - t:.1f}s", file=sys.stderr)
    return 0


def _train_fields(model: str) -> list[tuple[str, type, object]]:
    """(name, type, default) of a training config; ``int | None`` reads as ``int``.

    The configs live in the torch-free ``dttgf_core.nn.config``, so building
    the parser (``dttgf --help``, argument errors) never imports torch.
    """
    import dataclasses
    import typing

    from dttgf_core.nn.config import TRAIN_CONFIGS

    cls = TRAIN_CONFIGS[model]
    hints = typing.get_type_hints(cls)
    out: list[tuple[str, type, object]] = []
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        types = [a for a in typing.get_args(hint) if a is not type(None)] or [hint]
        out.append((f.name, types[0], f.default))
    return out


def _cmd_train(args: argparse.Namespace) -> int:
    import os
    from dataclasses import replace

    # Before numba and torch load: spinning OpenMP pools (numba's default
    # layer, libgomp's active wait) made two training runs on two cores many
    # times slower than one (BENCHMARKS.md); passive waits and numba's
    # workqueue layer do not spin.
    os.environ.setdefault("NUMBA_THREADING_LAYER", "workqueue")
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    if args.threads is not None:
        for var in ("OMP_NUM_THREADS", "NUMBA_NUM_THREADS"):
            os.environ.setdefault(var, str(args.threads))

    from importlib.util import find_spec

    from dttgf_core.nn.config import LEARNED_EXTRA, TRAIN_CONFIGS, GcnTrainConfig

    given = {name: getattr(args, name) for name, _, _ in _train_fields(args.model)
             if getattr(args, name) is not None}
    # Config errors first: they need no torch and name the option.
    cfg = replace(TRAIN_CONFIGS[args.model](), **given)
    if find_spec("torch") is None:
        raise DTTGFError(f"dttgf train {args.model} needs PyTorch: {LEARNED_EXTRA}")

    from dttgf_core.nn import train
    from dttgf_core.subsolvers.learned import reference_tours

    out = Path(args.out or f"runs/{args.model}-n{cfg.n}-seed{cfg.seed}")

    def log(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    res = (train.train_gcn(cfg, out, log, labeller=reference_tours)
           if isinstance(cfg, GcnTrainConfig)
           else train.train_pomo(cfg, out, log, labeller=reference_tours))
    print(json.dumps({"checkpoint": str(res.checkpoint), "seconds": round(res.seconds, 1),
                      "last": res.rows[-1] if res.rows else None}))
    return 0


# Adds sub-commands to the ``dttgf`` parser (the service adds serve/worker this way).
Extend = Callable[["argparse._SubParsersAction[argparse.ArgumentParser]"], None]


def build_parser(extend: Extend | None = None) -> argparse.ArgumentParser:
    """The ``dttgf`` parser; ``extend(subparsers)`` may add commands (the service's)."""
    from dttgf_core.decoders import DECODERS
    from dttgf_core.export import DEFAULT_ALT_M
    from dttgf_core.nn.config import TRAIN_CONFIGS
    from dttgf_core.subsolvers import SUBSOLVERS

    ap = argparse.ArgumentParser(prog="dttgf", description="DTTGF large-scale TSP planner")
    sub = ap.add_subparsers(dest="command", required=True)
    # A time limit is a budget the decoder uses; say which decoders end earlier, and why.
    stops = "what stops each decoder:\n" + "\n".join(
        f"  {name}: {DECODERS.stops(name)}" for name in DECODERS.names())

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--solver", default=defaults.SOLVER,
                       help=f"sub-solver: {', '.join(SUBSOLVERS.names())} "
                            f"(default {defaults.SOLVER})")
        p.add_argument("--decoder", default=defaults.DECODER,
                       help=f"decoder: {', '.join(DECODERS.names())} (default {defaults.DECODER})")
        _bool_opt(p, "warmup", "pseudo-RL warm-up (default: on for one-stage solvers)",
                  defaults.WARMUP)
        p.add_argument("--time-limit", type=float, default=defaults.TIME_LIMIT, metavar="SEC",
                       help="wall-clock budget for planning, used in full by every decoder "
                            "but greedy (see below; default: none). It starts once the "
                            "sites are read and the compiled kernels loaded; the result's "
                            "startup_s says how long that took")
        p.add_argument("--deterministic", action="store_true", default=defaults.DETERMINISTIC,
                       help="make --time-limit a fixed work budget: the same call gives the "
                            "same tour on any machine load (it may take more or less time)")
        p.add_argument("--seed", type=int, default=defaults.SEED)
        p.add_argument("--solver-params", metavar="JSON", help='e.g. \'{"k": 8}\'')
        p.add_argument("--decoder-params", metavar="JSON", help='e.g. \'{"max_kicks": 5000}\'')
        p.add_argument("-q", "--quiet", action="store_true", help="no progress output")

    s = sub.add_parser("solve", help="plan a tour for one instance", epilog=stops,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    s.add_argument("input", help="a .tsp (TSPLIB EUC_2D), .csv (lat,lon[,id][,alt_m][,hold_s] "
                                 "or x,y[,id]...), .geojson (Point features) or Fu-format file")
    s.add_argument("--format", choices=["auto", "tsplib", "csv", "fu", "geojson"],
                   default="auto")
    s.add_argument("--instance", type=int, default=0, help="0-based line of a Fu file")
    s.add_argument("--out", metavar="FILE.json", help="write the result here (default stdout)")
    s.add_argument("--home", metavar="ID",
                   help="the site routes start at: an id, else a 0-based row (default row 0)")
    s.add_argument("--vehicles", metavar="JSON",
                   help='the fleet: a JSON list of vehicles or @FILE, e.g. \'[{"id": "uav", '
                        '"count": 2, "max_distance_m": 8000, "end": "start"}]\' (distances '
                        "in metres for lat/lon sites, input units for x/y)")
    s.add_argument("--objective", choices=["min_total", "min_max"],
                   help="with --vehicles: minimise the total length (default) or the "
                        "longest vehicle workload")
    s.add_argument("--export", metavar="FILE",
                   help="also write the routes as .geojson, .plan (QGroundControl), "
                        ".waypoints (QGC WPL 110) or .csv; a mission format with several "
                        "routes writes FILE-<vehicle>-<sortie>.<ext> per route")
    s.add_argument("--alt-m", type=float, default=DEFAULT_ALT_M, metavar="M",
                   help="mission altitude above home of sites without alt_m "
                        f"(default {DEFAULT_ALT_M:g})")
    common(s)
    s.set_defaults(func=_cmd_solve)

    b = sub.add_parser("bench", help="gaps on Fu et al.'s test sets vs LKH-3 references",
                       epilog=stops, formatter_class=argparse.RawDescriptionHelpFormatter)
    b.add_argument("--set", choices=["tsp500", "tsp1000", "tsp10000"], required=True)
    # The text of bench.DATA_HELP, kept here so `dttgf --help` imports no kernels.
    b.add_argument("--data", metavar="DIR",
                   help="directory holding Fu et al.'s test sets (tsp500/tsp1000/tsp10000"
                        "_test_concorde.txt.gz) and lkh3_reference.tsv (default "
                        "$DTTGF_DATA_DIR; one of the two is required)")
    b.add_argument("--count", type=int, default=16)
    common(b)
    b.set_defaults(func=_cmd_bench)

    t = sub.add_parser("train", help="train a learned sub-solver (pomo, gcn)")
    tsub = t.add_subparsers(dest="model", required=True)
    for model in TRAIN_CONFIGS:
        tp = tsub.add_parser(model, help=f"train {model}; writes {model}.pt, config.json, "
                                         "curve.csv and curve.png into --out")
        tp.add_argument("--out", metavar="DIR", help="default runs/<model>-n<n>-seed<seed>")
        for name, typ, default in _train_fields(model):
            tp.add_argument(f"--{name.replace('_', '-')}", dest=name, type=typ, default=None,
                            help=f"default {default}")
        tp.set_defaults(func=_cmd_train)
    if extend is not None:
        extend(sub)
    return ap


def main(argv: list[str] | None = None, extend: Extend | None = None) -> int:
    global _CALLS, _started
    _started = _STARTED if _CALLS == 0 else time.perf_counter()
    _CALLS += 1
    ap = build_parser(extend)
    args = ap.parse_args(argv)
    try:
        rc = int(args.func(args))
        if argv is None:
            # The console script, about to exit: the interpreter's last collections would
            # walk every object numba and scipy made (BENCHMARKS.md, "Issue 17: CLI first
            # call"); frozen objects are left to the process's end instead.
            gc.freeze()
        return rc
    except DTTGFError as exc:
        print(f"dttgf: error: {exc}", file=sys.stderr)
        return 2
    except (OSError, ValueError) as exc:
        print(f"dttgf: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("dttgf: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
