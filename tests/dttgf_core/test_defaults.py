"""The library, the CLI and the service share one set of defaults (dttgf_core/defaults.py).

Each front end's effective default of each field is read the way a user meets it (the
function signature, the parsed command line, the validated request), and compared with the
shared module: one parametrized case per (front end, field), so a drift names both.
"""

from __future__ import annotations

import inspect
from collections.abc import Callable
from typing import Any

import pytest

from dttgf_core import defaults
from dttgf_core.bench import run_bench
from dttgf_core.cli import build_parser
from dttgf_core.decoders import DECODERS
from dttgf_core.pipeline import solve
from dttgf_core.routing import Fleet, Vehicle
from dttgf_core.routing.spec import fleet_from_spec
from dttgf_core.subsolvers import SUBSOLVERS

# Field -> the shared default it must equal.
SHARED: dict[str, Any] = {
    "solver": defaults.SOLVER, "decoder": defaults.DECODER, "warmup": defaults.WARMUP,
    "seed": defaults.SEED, "deterministic": defaults.DETERMINISTIC,
    "time_limit": defaults.TIME_LIMIT, "home": defaults.HOME,
    "objective": defaults.OBJECTIVE,
}


def _signature(fn: Callable[..., object]) -> dict[str, Any]:
    params = inspect.signature(fn).parameters
    return {f: params[f].default for f in SHARED if f in params}


def _cli(command: list[str]) -> dict[str, Any]:
    args = vars(build_parser().parse_args(command))
    return {f: args[f.replace("-", "_")] for f in SHARED if f in args and f not in
            ("home", "objective")}


def _rest() -> dict[str, Any]:
    from app.service.schemas import PlanRequest

    req = PlanRequest(sites=[{"x": 0.0, "y": 0.0}, {"x": 1.0, "y": 0.0}])
    return _request_fields(req)


def _grpc() -> dict[str, Any]:
    from app.grpc.gen.dttgf.v1 import route_planner_pb2 as pb
    from app.grpc.server import to_plan_request

    # An empty message but for the sites: every field as a client that sets none sends it.
    msg = pb.PlanRequest(sites=[pb.Site(x=0.0, y=0.0), pb.Site(x=1.0, y=0.0)])
    return _request_fields(to_plan_request(msg))


def _request_fields(req: Any) -> dict[str, Any]:
    return {"solver": req.solver, "decoder": req.decoder, "warmup": req.warmup,
            "seed": req.seed, "deterministic": req.deterministic,
            "time_limit": req.time_limit_s, "home": req.home_index(),
            "objective": req.objective}


FRONT_ENDS: dict[str, Callable[[], dict[str, Any]]] = {
    "solve()": lambda: _signature(solve),
    "run_bench()": lambda: _signature(run_bench),
    "dttgf solve": lambda: _cli(["solve", "x.csv"]),
    "dttgf bench": lambda: _cli(["bench", "--set", "tsp500"]),
    "REST PlanRequest": _rest,
    "gRPC PlanRequest": _grpc,
    "Fleet": lambda: {"objective": Fleet((Vehicle(start=0),)).objective},
    "fleet_from_spec()": lambda: _signature(fleet_from_spec),
}

# What each front end is expected to expose (so a field that disappears fails too).
EXPECTED = {
    "solve()": set(SHARED) - {"objective"},
    "run_bench()": {"solver", "decoder", "warmup", "seed", "deterministic", "time_limit"},
    "dttgf solve": {"solver", "decoder", "warmup", "seed", "deterministic", "time_limit"},
    "dttgf bench": {"solver", "decoder", "warmup", "seed", "deterministic", "time_limit"},
    "REST PlanRequest": set(SHARED),
    "gRPC PlanRequest": set(SHARED),
    "Fleet": {"objective"},
    "fleet_from_spec()": {"objective"},
}


@pytest.mark.parametrize("front_end", FRONT_ENDS)
def test_every_front_end_exposes_its_defaults(front_end: str) -> None:
    assert set(FRONT_ENDS[front_end]()) == EXPECTED[front_end]


@pytest.mark.parametrize(("front_end", "field"),
                         [(fe, f) for fe in FRONT_ENDS for f in sorted(EXPECTED[fe])])
def test_the_front_ends_share_one_default(front_end: str, field: str) -> None:
    got = FRONT_ENDS[front_end]()[field]
    # `is` for None and bools, so that 0 and False (or None and 0) do not pass for each other.
    assert got == SHARED[field] and type(got) is type(SHARED[field])


def test_defaults_name_registered_plugins() -> None:
    assert defaults.SOLVER in SUBSOLVERS and defaults.DECODER in DECODERS


def test_the_service_default_time_limit_is_the_shared_one() -> None:
    # A request without one gets the host's setting, whose default is defined beside the
    # others (the library's "no limit" cannot bound a queued job).
    from app.core.config import Settings

    assert Settings.model_fields["default_time_limit_s"].default == \
        defaults.SERVICE_TIME_LIMIT_S


def test_the_cli_home_defaults_to_the_shared_one(tmp_path: Any) -> None:
    # Left unset on the command line (None), it is resolved in _cmd_solve: read that from
    # a run, on sites whose ids make the start visible.
    import json

    from dttgf_core.cli import main

    src = tmp_path / "s.csv"
    src.write_text("x,y,id\n" + "".join(f"{i % 3},{i // 3},s{i}\n" for i in range(9)))
    out = tmp_path / "o.json"
    assert main(["solve", str(src), "-q", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["routes"][0]["sites"][0] == f"s{defaults.HOME}"
