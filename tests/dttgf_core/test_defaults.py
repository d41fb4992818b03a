"""The library, the CLI and the service share one set of plug-in defaults."""

from __future__ import annotations

import inspect
from collections.abc import Callable

import pytest

from dttgf_core import defaults
from dttgf_core.bench import run_bench
from dttgf_core.cli import build_parser
from dttgf_core.decoders import DECODERS
from dttgf_core.pipeline import solve
from dttgf_core.subsolvers import SUBSOLVERS


def test_defaults_name_registered_plugins() -> None:
    assert defaults.SOLVER in SUBSOLVERS and defaults.DECODER in DECODERS


@pytest.mark.parametrize("fn", [solve, run_bench])
def test_library_entry_points_use_the_shared_defaults(fn: Callable[..., object]) -> None:
    params = inspect.signature(fn).parameters
    assert params["solver"].default == defaults.SOLVER
    assert params["decoder"].default == defaults.DECODER


@pytest.mark.parametrize("command", [["solve", "x.csv"], ["bench", "--set", "tsp500"]])
def test_cli_uses_the_shared_defaults(command: list[str]) -> None:
    args = build_parser().parse_args(command)
    assert (args.solver, args.decoder) == (defaults.SOLVER, defaults.DECODER)


def test_service_uses_the_shared_defaults() -> None:
    from app.service.schemas import PlanRequest

    req = PlanRequest(sites=[{"x": 0.0, "y": 0.0}])
    assert (req.solver, req.decoder) == (defaults.SOLVER, defaults.DECODER)
