"""plan_fleet and check_feasible: valid plans for random fleets, reproducible in
deterministic mode, clear errors for fleets that cannot serve every site."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from dttgf_core.callbacks import SearchContext
from dttgf_core.errors import InvalidInputError
from dttgf_core.routing import Fleet, RoutingParams, Vehicle, check_feasible, plan_routes
from dttgf_core.routing.fleet import plan_fleet, plan_key
from tests import naive
from tests.dttgf_core.routing.checks import assert_valid_plan, depots

SETTINGS = settings(max_examples=50, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


@st.composite
def fleets(draw, max_n: int = 40):
    n = draw(st.integers(1, max_n))
    dup = draw(st.booleans())
    pts = draw(st.lists(st.tuples(st.integers(0, 6 if dup else 1000),
                                  st.integers(0, 6 if dup else 1000)),
                        min_size=n, max_size=n))
    coords = np.array(pts, dtype=np.float64)
    n_types = draw(st.integers(1, 2))
    vs = []
    for _ in range(n_types):
        start = draw(st.integers(0, n - 1))
        end = draw(st.sampled_from(["start", None, "fixed"]))
        if end == "fixed":
            end = draw(st.integers(0, n - 1))
        d = np.hypot(*(coords - coords[start]).T)
        e = coords[start] if end in ("start", None) else coords[end]
        need = d + (np.hypot(*(coords - e).T) if end is not None else 0.0)
        ranged = draw(st.booleans())
        maxd = float(need.max()) * draw(st.floats(1.05, 4.0)) + 1.0 if ranged else None
        vs.append(Vehicle(count=draw(st.integers(1, 3)), start=start, end=end,
                          max_distance=maxd,
                          max_sites=draw(st.one_of(st.none(), st.integers(1, 8))),
                          speed=draw(st.one_of(st.none(), st.just(10.0))),
                          sorties=draw(st.sampled_from(["auto", 1, 2, 5]))))
    objective = draw(st.sampled_from(["min_total", "min_max"]))
    tour = np.array(draw(st.permutations(range(n))), dtype=np.int32)
    return coords, Fleet(tuple(vs), objective=objective), tour


def _plan(coords, fleet, tour, **kw):
    ctx = kw.pop("ctx", SearchContext())
    return plan_routes(coords, tour, fleet.resolved(coords.shape[0], 0), 0, ctx,
                       RoutingParams(**kw))


@SETTINGS
@given(fleets())
def test_random_fleets_give_valid_plans(inst):
    coords, fleet, tour = inst
    try:
        plan = _plan(coords, fleet, tour)
    except InvalidInputError as exc:
        # Only the route and waypoint caps can make these fleets infeasible.
        assert exc.field == "vehicles"
        assume(False)
        return
    assert_valid_plan(coords, fleet, plan)
    hold = np.arange(coords.shape[0], dtype=np.float64)
    timed = plan_routes(coords, tour, fleet, 0, SearchContext(), RoutingParams(),
                        hold_s=hold)
    for r in timed.routes:
        v = fleet.vehicles[r.vehicle_type]
        if v.speed is None:
            assert r.duration is None
        else:
            assert r.duration is not None
            assert math.isclose(r.duration, r.length / v.speed + hold[r.waypoints].sum())


@SETTINGS
@given(fleets(max_n=30))
def test_moves_never_worsen_the_split(inst):
    coords, fleet, tour = inst
    try:
        base = _plan(coords, fleet, tour, inter_moves=False)
        full = _plan(coords, fleet, tour)
    except InvalidInputError:
        assume(False)
        return
    kb, kf = plan_key(base), plan_key(full)
    assert kf[0] <= kb[0] * (1 + 1e-9) + 1e-9


@pytest.mark.parametrize("objective", ["min_total", "min_max"])
@pytest.mark.parametrize("end", ["start", None, 7])
def test_deterministic_mode_is_reproducible(objective, end):
    rng = np.random.default_rng(3)
    coords = rng.random((400, 2)) * 5000
    tour = rng.permutation(400).astype(np.int32)
    fleet = Fleet((Vehicle(count=3, max_distance=16000.0, end=end),), objective=objective)
    plans = [_plan(coords, fleet, tour, ctx=SearchContext(seed=1, work_s=0.02))
             for _ in range(2)]
    assert_valid_plan(coords, fleet.resolved(400, 0), plans[0])
    assert [r.sites.tolist() for r in plans[0].routes] == \
        [r.sites.tolist() for r in plans[1].routes]
    assert [r.vehicle for r in plans[0].routes] == [r.vehicle for r in plans[1].routes]


def test_min_max_balances_better_than_min_total():
    rng = np.random.default_rng(5)
    coords = rng.random((300, 2)) * 1000
    tour = rng.permutation(300).astype(np.int32)
    # No range: min_total may leave vehicles idle and fly one tour, min_max must share the
    # sites out. (With a range of 4000, min_total's genetic search now finds four routes
    # as balanced as min_max's, so that fleet no longer tells the two apart.)
    plans = {obj: _plan(coords, Fleet((Vehicle(count=4),), objective=obj), tour)
             for obj in ("min_total", "min_max")}
    # Only the objective each one minimises is compared: both searches are heuristics,
    # so min_total's total need not be below min_max's once routes are optimised.
    assert plans["min_max"].max_vehicle_length < plans["min_total"].max_vehicle_length


def _row(exc: InvalidInputError) -> int:
    m = re.fullmatch(r"sites\[(\d+)\]", exc.field)
    assert m, exc.field
    return int(m.group(1))


@pytest.mark.parametrize("end", ["start", None, 1])
def test_a_site_out_of_reach_is_named(end):
    coords = np.array([[0.0, 0.0], [100.0, 0.0], [10.0, 0.0], [0.0, 3000.0], [20.0, 5.0]])
    fleet = Fleet((Vehicle(start=0, end=end, max_distance=2000.0),))
    with pytest.raises(InvalidInputError) as info:
        check_feasible(coords, fleet, home=0)
    assert _row(info.value) == 3
    assert "2000.0" in info.value.message and "3000.0" in info.value.message
    # The same error from planning itself.
    with pytest.raises(InvalidInputError) as info2:
        plan_routes(coords, np.arange(5, dtype=np.int32), fleet.resolved(5, 0), 0,
                    SearchContext(), RoutingParams())
    assert info2.value.field == "sites[3]"


def test_reach_counts_any_vehicle_type():
    coords = np.array([[0.0, 0.0], [0.0, 3000.0], [0.0, 2900.0], [10.0, 0.0]])
    # Site 2 is out of the first type's reach but the second type starts beside it.
    fleet = Fleet((Vehicle(start=0, max_distance=2000.0), Vehicle(start=1, max_distance=500.0)))
    check_feasible(coords, fleet)
    plan = plan_routes(coords, np.arange(4, dtype=np.int32), fleet, 0, SearchContext(),
                       RoutingParams())
    assert_valid_plan(coords, fleet, plan)
    assert {int(r.sites[0]) for r in plan.routes} == {0, 1}


def test_capacity_and_end_leg_errors():
    coords = np.random.default_rng(0).random((12, 2)) * 100
    with pytest.raises(InvalidInputError) as info:
        check_feasible(coords, Fleet((Vehicle(count=2, max_sites=2, sorties=2),)), home=0)
    assert info.value.field == "vehicles" and "11" in info.value.message
    coords[5] = [5000.0, 0.0]
    with pytest.raises(InvalidInputError) as info:
        check_feasible(coords, Fleet((Vehicle(start=0, end=5, max_distance=1000.0),)))
    assert info.value.field == "vehicles[0]"
    with pytest.raises(InvalidInputError) as info:
        check_feasible(coords, Fleet((Vehicle(start=0, end=12),)))
    assert info.value.field == "vehicles[0].end"


def test_too_few_sorties_for_the_range_is_an_error():
    rng = np.random.default_rng(1)
    coords = rng.random((60, 2)) * 1000
    coords[0] = [500.0, 500.0]
    fleet = Fleet((Vehicle(count=1, sorties=2, max_distance=1500.0),))
    check_feasible(coords, fleet, home=0)  # every site is in reach on its own
    with pytest.raises(InvalidInputError) as info:
        _plan(coords, fleet, rng.permutation(60).astype(np.int32))
    assert info.value.field == "vehicles"
    assert re.search(r"at least \d+ routes", info.value.message)


@pytest.mark.parametrize("n", [1, 2, 3])
@pytest.mark.parametrize("end", ["start", None, "last"])
def test_tiny_and_all_depot_instances(n, end):
    coords = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])[:n]
    e = n - 1 if end == "last" else end
    fleet = Fleet((Vehicle(count=2, start=0, end=e, max_distance=10.0),))
    plan = _plan(coords, fleet, np.arange(n, dtype=np.int32))
    assert_valid_plan(coords, fleet, plan)
    # Every site a depot: nothing to fly.
    allp = Fleet(tuple(Vehicle(start=i, max_distance=10.0) for i in range(n)))
    assert _plan(coords, allp, np.arange(n, dtype=np.int32)).routes == ()


def test_duplicate_points_everywhere():
    coords = np.zeros((50, 2))
    coords[25:] = 1.0
    fleet = Fleet((Vehicle(count=2, max_sites=7, end=None),), objective="min_max")
    plan = _plan(coords, fleet, np.arange(50, dtype=np.int32))
    assert_valid_plan(coords, fleet.resolved(50, 0), plan)


@pytest.mark.parametrize("end", [None, 17])
def test_single_vehicle_path_over_every_site(end):
    rng = np.random.default_rng(2)
    coords = rng.random((200, 2))
    tour = rng.permutation(200).astype(np.int32)
    fleet = Fleet((Vehicle(start=3, end=end),))
    plan = _plan(coords, fleet, tour)
    assert_valid_plan(coords, fleet.resolved(200, 0), plan)
    (route,) = plan.routes
    assert len(route.sites) == 200
    # The path beats the giant tour cut right after the start.
    at = int(np.flatnonzero(tour == 3)[0])
    rolled = np.roll(tour, -at)
    cut = [int(x) for x in rolled if x not in depots(fleet.resolved(200, 0))]
    naive_len = naive.route_cost([tuple(coords[i]) for i in cut],
                                 {"start": tuple(coords[3]), "end": None if end is None
                                  else tuple(coords[end]), "maxd": None, "maxs": None})
    assert route.length < naive_len


def test_routing_params_validate():
    with pytest.raises(ValueError):
        RoutingParams(k=0)
    with pytest.raises(ValueError):
        RoutingParams(inter_share=1.5)
    with pytest.raises(ValueError):
        RoutingParams(relocate=1)  # type: ignore[arg-type]
    for bad in (-0.1, 1.5, True):
        with pytest.raises(ValueError, match="petal_seeds"):
            RoutingParams(petal_seeds=bad)
    for bad in (-0.01, True):
        with pytest.raises(ValueError, match="petal_within"):
            RoutingParams(petal_within=bad)
    for bad in (-0.1, 1.5, True):
        with pytest.raises(ValueError, match="ruin_route"):
            RoutingParams(ruin_route=bad)
        with pytest.raises(ValueError, match="ruin_ls"):
            RoutingParams(ruin_ls=bad)
    with pytest.raises(ValueError, match="ruin_scan"):
        RoutingParams(ruin_scan=1)  # type: ignore[arg-type]
    for bad in (-0.1, 1.5, True):
        with pytest.raises(ValueError, match="ruin_fleet must"):
            RoutingParams(ruin_fleet=bad)
        with pytest.raises(ValueError, match="ruin_fleet_route"):
            RoutingParams(ruin_fleet_route=bad)
    with pytest.raises(ValueError, match="ruin_fleet_rate"):
        RoutingParams(ruin_fleet_rate=0.0)
    with pytest.raises(ValueError, match="ruin_fleet_stall"):
        RoutingParams(ruin_fleet_stall=0.0)


def test_plan_fleet_rejects_a_tour_that_is_not_a_permutation():
    coords = np.zeros((4, 2))
    with pytest.raises(ValueError):
        plan_fleet(coords, np.array([0, 1, 1, 2], np.int32),
                   Fleet((Vehicle(count=2),)).resolved(4, 0), SearchContext())


@pytest.mark.parametrize(("soft", "petals", "within"), [
    (False, 0.5, 0.02), (True, 0.5, 0.02), (False, 0.0, 0.02), (False, 1.0, 0.02),
    (False, 1.0, 0.0), (False, 1.0, 10.0)])
def test_genetic_search_gives_valid_reproducible_plans(soft, petals, within):
    # A tight range (many routes) so the genetic search and, with soft ranges, its repair
    # run; soft_min_customers 0 turns soft ranges on at this size.
    rng = np.random.default_rng(5)
    coords = rng.random((300, 2)) * 1000
    reach = 2.0 * float(np.hypot(*(coords - coords[0]).T).max())
    fleet = Fleet((Vehicle(max_distance=1.2 * reach),), objective="min_total")
    tour = rng.permutation(300).astype(np.int32)
    kw = dict(soft_range=soft, soft_min_customers=0, petal_seeds=petals, petal_within=within,
              ruin=False)
    plans = [_plan(coords, fleet, tour, ctx=SearchContext(seed=2, work_s=0.3), **kw)
             for _ in range(2)]
    assert_valid_plan(coords, fleet.resolved(300, 0), plans[0])
    assert len(plans[0].routes) > 3
    assert [r.sites.tolist() for r in plans[0].routes] == \
        [r.sites.tolist() for r in plans[1].routes]
    base = _plan(coords, fleet, tour, ctx=SearchContext(seed=2, work_s=0.3),
                 inter_moves=False)
    assert plan_key(plans[0])[0] <= plan_key(base)[0] * (1 + 1e-9)


@pytest.mark.parametrize(("max_route", "ruined"), [(100.0, True), (1.0, False)])
def test_ruin_and_recreate_replaces_the_genetic_search_on_short_routes(monkeypatch,
                                                                      max_route, ruined):
    # The split of a random giant tour under a tight range has short routes: ruin and
    # recreate with the default limit of 100 customers a route; the genetic search with a
    # limit of one customer a route, which no plan of 300 customers meets.
    import dttgf_core.routing.ruin as ruin

    real = ruin.ruin_recreate
    calls: list[int] = []

    def counted(*args, **kw):
        res = real(*args, **kw)
        calls.append(res.iterations)
        return res

    monkeypatch.setattr(ruin, "ruin_recreate", counted)
    rng = np.random.default_rng(5)
    coords = rng.random((300, 2)) * 1000
    reach = 2.0 * float(np.hypot(*(coords - coords[0]).T).max())
    fleet = Fleet((Vehicle(max_distance=1.2 * reach),), objective="min_total")
    tour = rng.permutation(300).astype(np.int32)
    plans = [_plan(coords, fleet, tour, ctx=SearchContext(seed=2, work_s=0.3),
                   ruin_max_route=max_route, ruin_fleet=0.0) for _ in range(2)]
    assert_valid_plan(coords, fleet.resolved(300, 0), plans[0])
    assert [r.sites.tolist() for r in plans[0].routes] == \
        [r.sites.tolist() for r in plans[1].routes]
    # Deterministic mode: ruin_rate iterations a nominal second of the perturbation.
    prm = RoutingParams()
    assert calls == ([int(0.3 * prm.perturb_share * prm.ruin_rate)] * 2 if ruined else [])
    base = _plan(coords, fleet, tour, ctx=SearchContext(seed=2, work_s=0.3),
                 inter_moves=False)
    assert plan_key(plans[0])[0] < plan_key(base)[0]


@pytest.mark.parametrize("stall", [0.5, 1e9])
def test_fleet_minimisation_takes_its_share_before_ruin_and_recreate(monkeypatch, stall):
    # A random giant tour split under a tight range: many more routes than needed, so
    # the fleet minimisation takes some out. Deterministic mode: it gets ruin_fleet of the
    # perturbation's iterations (ruin_fleet_rate a nominal second), and what a stall
    # leaves of them goes to the ruin and recreate.
    import dttgf_core.routing.ruin as ruin

    seen: dict[str, list[int]] = {"fm": [], "rr": [], "removed": []}
    real_fm, real_rr = ruin.fleet_minimise, ruin.ruin_recreate

    def fm(*args, **kw):
        res = real_fm(*args, **kw)
        seen["fm"].append(res.iterations)
        seen["removed"].append(res.removed)
        return res

    def rr(*args, **kw):
        res = real_rr(*args, **kw)
        seen["rr"].append(res.iterations)
        return res

    monkeypatch.setattr(ruin, "fleet_minimise", fm)
    monkeypatch.setattr(ruin, "ruin_recreate", rr)
    rng = np.random.default_rng(5)
    coords = rng.random((300, 2)) * 1000
    reach = 2.0 * float(np.hypot(*(coords - coords[0]).T).max())
    fleet = Fleet((Vehicle(max_distance=1.2 * reach),), objective="min_total")
    tour = rng.permutation(300).astype(np.int32)
    kw = dict(ruin_fleet=0.25, ruin_fleet_stall=stall)
    plans = [_plan(coords, fleet, tour, ctx=SearchContext(seed=2, work_s=0.3), **kw)
             for _ in range(2)]
    assert_valid_plan(coords, fleet.resolved(300, 0), plans[0])
    assert [r.sites.tolist() for r in plans[0].routes] == \
        [r.sites.tolist() for r in plans[1].routes]
    prm = RoutingParams()
    budget = int(0.3 * prm.perturb_share * 0.25 * prm.ruin_fleet_rate)
    fm_it = seen["fm"][0]
    assert seen["fm"] == [fm_it] * 2 and seen["removed"][0] > 0
    if stall > 1e6:
        assert fm_it == budget
    else:
        assert fm_it < budget
    left = (budget - fm_it) / prm.ruin_fleet_rate
    assert seen["rr"] == [int((0.3 * prm.perturb_share * 0.75 + left) * prm.ruin_rate)] * 2


@pytest.mark.parametrize(("within", "calls"), [(0.0, 1), (10.0, 12)])
def test_petal_seeding_stops_at_the_first_petal_out_of_reach(monkeypatch, within, calls):
    # A range that allows long routes and a good (Hilbert) giant tour: a petal plan of
    # 2..4 sectors read by distance from the start is far longer than the tour's plan, so
    # with petal_within 0 the first petal ends the seeding; with a wide tolerance all
    # 12 of the 24 seeds after the first plan are petals.
    import dttgf_core.routing.population as population
    from dttgf_core.routing.fleet import hilbert_order

    real = population.petal_order
    made: list[int] = []

    def counted(*args):
        made.append(1)
        return real(*args)

    monkeypatch.setattr(population, "petal_order", counted)
    rng = np.random.default_rng(3)
    coords = rng.random((200, 2)) * 1000
    reach = 2.0 * float(np.hypot(*(coords - coords[0]).T).max())
    fleet = Fleet((Vehicle(max_distance=3.0 * reach),), objective="min_total")
    tour = hilbert_order(coords).astype(np.int32)
    plan = _plan(coords, fleet, tour, ctx=SearchContext(seed=2, work_s=2.0),
                 petal_within=within, perturb_iters=40, ruin=False)
    assert_valid_plan(coords, fleet.resolved(200, 0), plan)
    assert len(made) == calls


def test_soft_children_still_over_range_after_the_repair_are_split_hard(monkeypatch):
    # At the range's floor most soft children stay over range after their repair; each one
    # must still give a feasible individual (the hard split of its chromosome), so that
    # every child joins the population (docs/decisions.md §36).
    import dttgf_core.routing.population as population

    real = population.Population.add
    added: list[float] = []

    def counted(self, ind):
        added.append(float(ind.cost.max()))
        return real(self, ind)

    monkeypatch.setattr(population.Population, "add", counted)
    rng = np.random.default_rng(11)
    coords = rng.random((300, 2)) * 1000
    reach = 2.0 * float(np.hypot(*(coords - coords[0]).T).max())
    limit = 1.02 * reach
    fleet = Fleet((Vehicle(max_distance=limit),), objective="min_total")
    tour = rng.permutation(300).astype(np.int32)
    plan = _plan(coords, fleet, tour, ctx=SearchContext(seed=4, work_s=5.0),
                 soft_range=True, soft_min_customers=0, perturb_iters=30, petal_seeds=0.0,
                 ruin=False)
    assert_valid_plan(coords, fleet.resolved(300, 0), plan)
    assert len(added) == 31
    assert max(added) <= limit * (1 + 1e-9)
