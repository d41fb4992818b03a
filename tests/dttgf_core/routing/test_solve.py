"""solve(..., fleet=...) end to end: the routing stage behind the whole pipeline."""

from __future__ import annotations

import numpy as np
import pytest

from dttgf_core import solve
from dttgf_core.errors import InvalidInputError
from dttgf_core.routing import Fleet, Vehicle
from tests.dttgf_core.routing.checks import assert_valid_plan


@pytest.fixture(scope="module")
def coords() -> np.ndarray:
    return np.random.default_rng(11).random((300, 2)) * 10_000


@pytest.mark.parametrize("objective", ["min_total", "min_max"])
@pytest.mark.parametrize("end", ["start", None, 42])
def test_solve_with_a_fleet(coords, objective, end):
    fleet = Fleet((Vehicle(id="drone", count=3, max_distance=30_000.0, max_sites=60,
                           end=end, speed=12.0),), objective=objective)
    res = solve(coords, solver="heuristic", decoder="greedy", seed=1, home=5, fleet=fleet,
                routing_params={"k": 6}, hold_s=np.full(300, 4.0))
    plan = res.plan
    resolved = fleet.resolved(300, 5)
    assert_valid_plan(coords, resolved, plan)
    assert plan.n_routes >= 300 // 60
    assert "route" in res.timings
    assert {plan.label(r) for r in plan.routes} <= {"drone-1", "drone-2", "drone-3"}
    assert all(r.duration is not None and r.duration > r.length / 12.0 for r in plan.routes)


def test_solve_with_mixed_types_and_a_tight_range(coords):
    coords = coords.copy()
    coords[:2] = [[5000.0, 5000.0], [5200.0, 4800.0]]
    fleet = Fleet((Vehicle(count=2, start=0, max_distance=16_000.0),
                   Vehicle(count=1, start=1, end=None, max_distance=9000.0, sorties=6)))
    res = solve(coords, solver="heuristic", decoder="greedy", seed=0, fleet=fleet,
                time_limit=1.0, deterministic=True)
    assert_valid_plan(coords, fleet.resolved(300, 0), res.plan)


def test_solve_reports_bad_routing_params(coords):
    with pytest.raises(InvalidInputError) as info:
        solve(coords[:20], fleet=Fleet((Vehicle(count=2),)), routing_params={"k": 0})
    assert info.value.field == "routing_params.k"
