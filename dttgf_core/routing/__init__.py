"""The routing stage: the giant tour split into the routes of a fleet.

Route-first, cluster-second (docs/decisions.md, "Fleets"): the DTTGF pipeline plans one
closed tour over every site; this stage splits it into feasible routes, improves them with
inter-route moves and per-route local search, and returns a :class:`Plan`. Without a
fleet the plan is the tour itself, as one closed route from home, so every caller reads
routes and no code path special-cases "no fleet".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dttgf_core.callbacks import SearchContext
from dttgf_core.routing.model import (
    OBJECTIVES,
    Fleet,
    Objective,
    Plan,
    Route,
    Vehicle,
    route_duration,
    route_length,
    single_vehicle,
)

__all__ = ["OBJECTIVES", "Fleet", "Objective", "Plan", "Route", "RoutingParams", "Vehicle",
           "check_feasible", "plan_routes", "routing_share", "share_by_route_size",
           "single_vehicle"]

# The share of a time limit that the routing stage gets when a fleet may need more than
# the giant tour itself (the rest goes to the giant tour), and for min_total with long
# routes (``RoutingParams.share_sites_hi`` customers each or more; docs/decisions.md §32).
ROUTING_SHARE = 0.3
# The share for one unlimited vehicle with an open or a fixed end: its path search runs the
# same local search as the giant tour's decoder, on the path problem itself, so the giant
# tour needs only to be a good start (BENCHMARKS.md, issue 15: open paths).
PATH_SHARE = 0.8


@dataclass(frozen=True)
class RoutingParams:
    """Parameters of the routing stage (docs/decisions.md, "Fleets").

    k: candidate neighbours per customer for the inter-route moves.
    inter_moves: run the inter-route search at all; relocate, swap, two_opt_star: its
    moves; intra: the same search also relocates and 2-opts inside a route when a
    candidate pair shares one (docs/decisions.md §27); oropt: the same search also moves
    segments of 2..oropt consecutive customers (0 or 1: none). swap_star: for min_total
    from ``swap_star_min_customers`` customers up, at each local optimum of those moves a
    sweep of SWAP* over the pairs of routes with overlapping polar sectors
    (docs/decisions.md §30; below, its time cost more children than it gained,
    BENCHMARKS.md, issue 15, 2026-12-23). max_evals: evaluated
    (customer, candidate) pairs per inter-route search
    (None: 50 x m x k, normally never reached before a local optimum). inter_share: the
    share of the stage's budget (deadline or ``work_s``) for the inter-route search; the
    routes' own optimisation gets the rest. move_rate: evaluated pairs per nominal second
    in deterministic mode (``SearchContext.work_s``). rounds: without a budget, inter and
    intra steps alternate up to this many times while the inter step still moves
    something. cuts: giant-tour cuts (after a depot, each direction) scored for the
    split. penalty_iters: Lagrangian rounds for route caps (doubling; then 8 bisection
    steps). minmax_iters: bisection steps on the min-max bound.
    perturb: before the per-route optimisation, iterate split + inter-route search on the
    current routes concatenated and perturbed (``perturb_moves`` random short reversals),
    keeping improvements; perturb_share: its share of the budget; perturb_rate: customer
    visits per nominal second in deterministic mode (an iteration visits every customer
    once); perturb_iters: an iteration cap (None: the budget decides; without a budget
    min(100, 10^6 / m)).
    genetic: for min_total, the perturbation is a genetic search in the style of HGS
    instead (docs/decisions.md §27): ``population`` individuals (the first ones the
    split's plan with ``1..4 x perturb_moves`` random reversals, and the share
    ``petal_seeds`` of them, when every type starts at one site, sweeps of petals around
    it, until one ends more than ``petal_within`` (a share) longer than the best:
    docs/decisions.md §36), ``offspring`` children
    by order crossover before each survivor selection, ``elite`` individuals ranked by
    cost alone, diversity averaged over the ``n_close`` nearest, ``genetic_k`` candidate
    neighbours in its local search; the budget share is ``perturb_share``.
    soft_range: from ``soft_min_customers`` customers up (BENCHMARKS.md, issue 15, "after
    the genetic search": below, the time the repairs take costs more children than the
    soft ranges gain) the genetic search splits and searches its children with soft
    ranges (a
    route up to ``soft_reach`` x its range, ``penalty_start`` per unit beyond at first,
    the penalty adapted every ``penalty_every`` children towards ``feasible_target``
    children feasible after their first search; an infeasible child is searched once more
    at ``repair_boost`` x the penalty); only feasible plans are kept. genetic_rate,
    genetic_child_s: in deterministic mode a child costs ``genetic_child_s + m /
    genetic_rate`` nominal seconds.
    ruin: for min_total with one vehicle type, no sortie cap and at most
    ``ruin_max_route`` customers a route in the split's plan, the perturbation is ruin
    and recreate instead of the genetic search (docs/decisions.md §40;
    :mod:`~dttgf_core.routing.ruin`): ``ruin_strings`` strings of up to ``ruin_len``
    customers removed near a random one, put back next to one of their ``ruin_k``
    nearest with SISR's blinks (``ruin_blink``), or, in a share ``ruin_route`` of the
    iterations, the whole smallest route near it; with ``ruin_scan`` a customer with no
    room next to its nearest looks in every route before opening one of the
    ``ruin_spare`` x the routes empty ones; simulated annealing from ``ruin_t0`` to
    ``ruin_t1`` times the mean edge; ``ruin_ls``: the share of iterations followed by the
    inter-route search; ``ruin_fleet``: the share of the ruin's budget first spent on
    SISR's fleet minimisation (:func:`~dttgf_core.routing.ruin.fleet_minimise`, §42),
    ``ruin_fleet_rate`` of its iterations a nominal second in deterministic mode, a share
    ``ruin_fleet_route`` of them removing a whole route, stopping after
    ``ruin_fleet_stall`` x the customers iterations without a route taken out, with
    ``ruin_fleet_scan`` as ``ruin_scan`` and, with ``ruin_fleet_ls``, the inter-route
    search over its plan before the ruin and recreate;
    ``ruin_rate`` iterations a nominal second in deterministic mode, ``ruin_iters`` (at
    most 20 a customer) without any budget.
    share: the share of the time limit for the routing stage (None: by the rule below;
    docs/decisions.md §32). For min_total the routes needed are estimated before the tour
    (:func:`~dttgf_core.routing.fleet.estimate_routes`); with ``share_sites_hi`` or more
    customers per route the stage gets :data:`ROUTING_SHARE`, with ``share_sites_lo`` or
    fewer ``many_routes_share``, in between an interpolation in the logarithm of the
    customers per route. min_max gets :data:`ROUTING_SHARE`.
    """

    k: int = 8
    inter_moves: bool = True
    relocate: bool = True
    swap: bool = True
    two_opt_star: bool = True
    intra: bool = True
    oropt: int = 3
    swap_star: bool = True
    swap_star_min_customers: int = 500
    max_evals: int | None = None
    inter_share: float = 0.5
    move_rate: float = 2_000_000.0
    rounds: int = 3
    cuts: int = 4
    penalty_iters: int = 40
    minmax_iters: int = 40
    perturb: bool = True
    perturb_share: float = 0.8
    perturb_rate: float = 50_000.0
    perturb_iters: int | None = None
    perturb_moves: int = 2
    genetic: bool = True
    genetic_k: int = 12
    population: int = 25
    petal_seeds: float = 0.5
    petal_within: float = 0.02
    offspring: int = 40
    elite: int = 4
    n_close: int = 5
    soft_range: bool = True
    soft_min_customers: int = 500
    soft_reach: float = 1.5
    penalty_start: float = 1.0
    penalty_every: int = 50
    feasible_target: float = 0.4
    repair_boost: float = 10.0
    ruin: bool = True
    ruin_max_route: float = 100.0
    ruin_spare: float = 0.1
    ruin_k: int = 40
    ruin_t0: float = 1.0
    ruin_t1: float = 0.003
    ruin_rate: float = 3500.0
    ruin_iters: int = 20000
    ruin_strings: int = 3
    ruin_len: int = 10
    ruin_blink: float = 0.01
    ruin_route: float = 0.05
    ruin_scan: bool = True
    ruin_ls: float = 1.0
    ruin_fleet: float = 0.3
    ruin_fleet_rate: float = 40_000.0
    ruin_fleet_route: float = 0.03
    ruin_fleet_scan: bool = False
    ruin_fleet_stall: float = 40.0
    ruin_fleet_ls: bool = True
    genetic_rate: float = 30_000.0
    genetic_child_s: float = 0.01
    share: float | None = None
    many_routes_share: float = 0.8
    share_sites_hi: float = 150.0
    share_sites_lo: float = 50.0

    def __post_init__(self) -> None:
        for name in ("inter_moves", "relocate", "swap", "two_opt_star", "intra", "perturb",
                     "genetic", "soft_range", "swap_star", "ruin", "ruin_scan",
                     "ruin_fleet_scan", "ruin_fleet_ls"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be true or false, got {getattr(self, name)!r}")
        for name, lo in (("k", 1), ("rounds", 1), ("cuts", 1), ("penalty_iters", 1),
                         ("minmax_iters", 1), ("perturb_moves", 1), ("population", 1),
                         ("offspring", 1), ("elite", 0), ("n_close", 1), ("genetic_k", 1),
                         ("soft_min_customers", 0), ("swap_star_min_customers", 0),
                         ("penalty_every", 1), ("ruin_k", 1), ("ruin_iters", 1),
                         ("ruin_strings", 1), ("ruin_len", 1)):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, int) or val < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {val!r}")
        if isinstance(self.oropt, bool) or not isinstance(self.oropt, int) \
                or not 0 <= self.oropt <= 8:
            raise ValueError(f"oropt must be an integer in [0, 8], got {self.oropt!r}")
        if self.max_evals is not None and (isinstance(self.max_evals, bool)
                                           or not isinstance(self.max_evals, int)
                                           or self.max_evals < 0):
            raise ValueError(f"max_evals must be None or an integer >= 0, got {self.max_evals!r}")
        if self.perturb_iters is not None and (isinstance(self.perturb_iters, bool)
                                               or not isinstance(self.perturb_iters, int)
                                               or self.perturb_iters < 0):
            raise ValueError(f"perturb_iters must be None or an integer >= 0, "
                             f"got {self.perturb_iters!r}")
        if not 0.0 <= self.perturb_share < 1.0:
            raise ValueError(f"perturb_share must be in [0, 1), got {self.perturb_share!r}")
        if not self.perturb_rate > 0:
            raise ValueError(f"perturb_rate must be > 0, got {self.perturb_rate!r}")
        if not 0.0 <= self.inter_share <= 1.0:
            raise ValueError(f"inter_share must be in [0, 1], got {self.inter_share!r}")
        for name in ("repair_boost", "genetic_rate", "ruin_rate", "ruin_max_route",
                     "ruin_fleet_rate", "ruin_fleet_stall"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if not self.genetic_child_s >= 0:
            raise ValueError(f"genetic_child_s must be >= 0, got {self.genetic_child_s!r}")
        if isinstance(self.petal_seeds, bool) or not isinstance(self.petal_seeds, (int, float)) \
                or not 0.0 <= self.petal_seeds <= 1.0:
            raise ValueError(f"petal_seeds must be in [0, 1], got {self.petal_seeds!r}")
        if isinstance(self.petal_within, bool) or not isinstance(self.petal_within, (int, float)) \
                or not self.petal_within >= 0.0:
            raise ValueError(f"petal_within must be >= 0, got {self.petal_within!r}")
        if not (self.ruin_spare >= 0.0 and self.ruin_t0 >= 0.0 and self.ruin_t1 >= 0.0):
            raise ValueError("ruin_spare, ruin_t0 and ruin_t1 must be >= 0")
        if (self.ruin_t0 > 0.0) != (self.ruin_t1 > 0.0):
            raise ValueError("ruin_t0 and ruin_t1 must both be > 0 or both 0")
        if not 0.0 <= self.ruin_blink < 1.0:
            raise ValueError(f"ruin_blink must be in [0, 1), got {self.ruin_blink!r}")
        for name in ("ruin_route", "ruin_ls", "ruin_fleet", "ruin_fleet_route"):
            val = getattr(self, name)
            if isinstance(val, bool) or not isinstance(val, (int, float)) \
                    or not 0.0 <= val <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {val!r}")
        if not self.soft_reach >= 1.0:
            raise ValueError(f"soft_reach must be >= 1, got {self.soft_reach!r}")
        if not self.penalty_start > 0:
            raise ValueError(f"penalty_start must be > 0, got {self.penalty_start!r}")
        if not 0.0 < self.feasible_target < 1.0:
            raise ValueError(f"feasible_target must be in (0, 1), got {self.feasible_target!r}")
        if not self.move_rate > 0:
            raise ValueError(f"move_rate must be > 0, got {self.move_rate!r}")
        for name in ("share", "many_routes_share"):
            val = getattr(self, name)
            if val is None and name == "share":
                continue
            if isinstance(val, bool) or not isinstance(val, (int, float)) \
                    or not 0.0 < val < 1.0:
                raise ValueError(f"{name} must be in (0, 1), got {val!r}")
        if not 0.0 < self.share_sites_lo < self.share_sites_hi:
            raise ValueError(f"share_sites_lo and share_sites_hi must be 0 < lo < hi, got "
                             f"{self.share_sites_lo!r} and {self.share_sites_hi!r}")


def is_single_tour(fleet: Fleet) -> bool:
    """One vehicle that flies one closed route with no limit: the giant tour is the plan."""
    if fleet.n_vehicles != 1:
        return False
    v = fleet.vehicles[0]
    return v.end == "start" and not v.limited


def is_single_path(fleet: Fleet) -> bool:
    """One vehicle, no limit, an open or a fixed end: the plan is one path over all sites."""
    if fleet.n_vehicles != 1:
        return False
    v = fleet.vehicles[0]
    return v.end != "start" and v.end != v.start and not v.limited


def routing_share(fleet: Fleet, coords: np.ndarray | None = None,
                  params: RoutingParams | None = None) -> float:
    """The share of the time limit the routing stage gets for ``fleet`` (resolved) on
    ``coords`` (float64 (n, 2); None: :data:`ROUTING_SHARE` for a fleet).

    min_total by the customers per route that :func:`.fleet.estimate_routes` expects:
    the giant tour's quality is what a split keeps of it, all but the legs to and from
    the start, so it matters for long routes and little for short ones, where the
    genetic search's recombination of routes pays (docs/decisions.md §32)."""
    if is_single_tour(fleet):
        return 0.0
    if is_single_path(fleet):
        return PATH_SHARE
    prm = params if params is not None else RoutingParams()
    if prm.share is not None:
        return float(prm.share)
    if coords is None or fleet.objective != "min_total":
        return ROUTING_SHARE
    from dttgf_core.routing.fleet import estimate_routes

    # Routes of more than 2 x share_sites_hi customers all give ROUTING_SHARE: the cap
    # keeps the estimate's split linear in m when the routes are long.
    est = estimate_routes(np.ascontiguousarray(coords, dtype=np.float64), fleet,
                          max_route=int(2 * prm.share_sites_hi) + 1)
    if est is None or est[1] < 2:
        return ROUTING_SHARE
    return share_by_route_size(est[0] / est[1], prm)


def share_by_route_size(per_route: float, params: RoutingParams) -> float:
    """The min_total share for ``per_route`` customers per route (> 0):
    :data:`ROUTING_SHARE` from ``share_sites_hi`` up, ``many_routes_share`` (never less
    than :data:`ROUTING_SHARE`) from ``share_sites_lo`` down, log-linear in between."""
    hi, lo = params.share_sites_hi, params.share_sites_lo
    if per_route >= hi:
        return ROUTING_SHARE
    top = max(params.many_routes_share, ROUTING_SHARE)
    if per_route <= lo:
        return top
    return ROUTING_SHARE + (top - ROUTING_SHARE) * math.log(hi / per_route) / math.log(hi / lo)


def check_feasible(coords: np.ndarray, fleet: Fleet, *, home: int | None = None) -> None:
    """Raise InvalidInputError when ``fleet`` cannot serve every site of ``coords``
    (see :func:`dttgf_core.routing.fleet.check_feasible`); cheap, for submit time."""
    from dttgf_core.routing.fleet import check_feasible as _check

    _check(coords, fleet, home=home)


def plan_routes(coords: np.ndarray, tour: np.ndarray, fleet: Fleet | None, home: int,
                ctx: SearchContext, params: RoutingParams, *,
                hold_s: np.ndarray | None = None) -> Plan:
    """Split the giant ``tour`` into the routes of ``fleet``.

    Args:
        coords: float64 (n, 2), input units.
        tour: int32 (n,), the closed giant tour over every row.
        fleet: a fleet resolved by :meth:`Fleet.resolved` (None: one closed route from
            ``home``).
        ctx: the deadline or work budget (``work_s``) of this stage, and the cancel poll.
        hold_s: float64 (n,) loiter seconds per site for durations (None: 0).
    """
    n = coords.shape[0]
    fleet = fleet if fleet is not None else single_vehicle().resolved(n, home)
    if is_single_tour(fleet):
        v = fleet.vehicles[0]
        start = int(v.start if v.start is not None else home)
        at = int(np.flatnonzero(tour == start)[0])
        sites = np.roll(tour, -at).astype(np.int32)
        length = route_length(coords, sites, closed=True)
        duration = route_duration(length, v.speed, hold_s, sites[1:])
        route = Route(vehicle=0, vehicle_type=0, sortie=0, sites=sites, closed=True,
                      length=length, duration=duration)
        return Plan(routes=(route,), fleet=fleet, labels=tuple(fleet.vehicle_labels()))
    from dttgf_core.routing.fleet import plan_fleet

    return plan_fleet(coords, tour, fleet, ctx, params, hold_s=hold_s)

