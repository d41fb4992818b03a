"""Fleet planning: the giant tour into the routes of a fleet.

Semantics (docs/decisions.md, "Fleets"):

- *Depots* are the sites that are some vehicle's start or (fixed) end; every other site,
  a *customer*, is a waypoint of exactly one route. A vehicle whose end is its own start
  flies closed routes.
- ``Route.sites`` is ``[start, waypoints..., end]`` with the end only when it is a site
  other than the start; a closed route's length includes the flight back, an open path
  (``end`` None) ends at its last waypoint. ``max_sites`` counts waypoints only. A route
  without waypoints is not flown and not reported; with no customers at all the plan has
  no routes.
- Each physical vehicle (types expanded by ``count``, in type order) flies its sorties
  one after the other, at most ``sortie_cap`` of them, each within its type's limits.
  ``min_total`` minimises the sum of route lengths (vehicles may stay idle); ``min_max``
  the longest vehicle workload (the sum of its sorties), then the total.
- Durations: ``length / speed`` plus the waypoints' ``hold_s`` when the type has a speed.

Algorithm: the customers in giant-tour order, cut where the tour leaves a depot (each
depot's cut and both directions are scored by an uncapped split; the best that meets the
caps is kept); the exact split (:mod:`.split`); inter-route moves (:mod:`.moves`); for
min_total ruin and recreate when the split's routes are short and the fleet has one type
without sortie caps (:mod:`.ruin`, docs/decisions.md §40), otherwise a genetic search over
giant tours (order crossover, split, the same moves; soft ranges; §27); for min_max the
perturbation of §14; then
:func:`~dttgf_core.routing.paths.optimise_route` on every route a move changed (all
routes the first time), in up to ``RoutingParams.rounds`` rounds of inter then intra steps.
The result is never worse than the split's. A single vehicle without limits that flies
one open or fixed-end route is the path problem itself: the giant tour cut at its best
place for the path, then ``optimise_route`` over every site.

Budget: the routing stage's ``ctx`` holds a deadline, a deterministic ``work_s``, or
neither. The split is not budgeted (it is exact and O(m x route size)). Round r of R gets
1/(R - r) of what is left; in it the inter-route search gets ``inter_share`` (in
deterministic mode as ``work x inter_share x move_rate`` evaluated pairs) and the changed
routes share the rest in proportion to their sizes. When a round's inter-route search
finds nothing, everything left goes to optimising every route once more. Without a budget
the rounds stop there, and each step at its own work counts.
"""

from __future__ import annotations

import dataclasses
import time
from typing import TYPE_CHECKING

import numpy as np

from dttgf_core.callbacks import SearchContext
from dttgf_core.errors import InvalidInputError
from dttgf_core.graph import knn_lists
from dttgf_core.routing.model import (
    Fleet,
    Plan,
    Route,
    path_length,
    route_duration,
    route_length,
)
from dttgf_core.routing.moves import RouteSet, inter_route_search
from dttgf_core.routing.split import (
    CLOSED,
    FIXED,
    OPEN,
    RANGE_TOL,
    Segments,
    TypeArrays,
    split_min_max,
    split_min_total,
)

if TYPE_CHECKING:
    from dttgf_core.routing import RoutingParams

__all__ = ["check_feasible", "estimate_routes", "plan_fleet"]


def _row(x: object) -> int:
    """A resolved start or fixed end: a site row."""
    if isinstance(x, bool) or not isinstance(x, int | np.integer):
        raise ValueError(f"expected a site row, got {x!r} (is the fleet resolved?)")
    return int(x)


def _end_kind(start: int, end: object) -> int:
    if end == "start" or (isinstance(end, int) and end == start):
        return CLOSED
    return OPEN if end is None else FIXED


def _resolved(coords: np.ndarray, fleet: Fleet, home: int | None) -> Fleet:
    n = coords.shape[0]
    if home is not None:
        return fleet.resolved(n, home)
    if any(v.start is None for v in fleet.vehicles):
        raise ValueError("the fleet must be resolved (Fleet.resolved) or a home given")
    return fleet.resolved(n, 0)


def type_arrays(coords: np.ndarray, fleet: Fleet, n_customers: int) -> TypeArrays:
    """The resolved fleet's types as :class:`~dttgf_core.routing.split.TypeArrays`."""
    T = len(fleet.vehicles)
    sx, sy, ex, ey = (np.zeros(T) for _ in range(4))
    kind = np.zeros(T, np.int32)
    maxd = np.full(T, np.inf)
    maxs = np.full(T, n_customers + 1, np.int64)
    cap = np.full(T, -1, np.int64)
    per = np.full(T, -1, np.int64)
    for t, v in enumerate(fleet.vehicles):
        s = _row(v.start)
        kind[t] = _end_kind(s, v.end)
        sx[t], sy[t] = coords[s]
        e = _row(v.end) if kind[t] == FIXED else s
        ex[t], ey[t] = coords[e]
        if v.max_distance is not None:
            maxd[t] = float(v.max_distance)
        if v.max_sites is not None:
            maxs[t] = min(int(v.max_sites), n_customers + 1)
        if v.sortie_cap is not None:
            per[t] = int(v.sortie_cap)
            cap[t] = int(v.sortie_cap) * v.count
    return TypeArrays(sx=sx, sy=sy, ex=ex, ey=ey, kind=kind, maxd=maxd, maxs=maxs, cap=cap,
                      per_vehicle=per)


def depot_rows(fleet: Fleet) -> np.ndarray:
    """int64: the sorted rows that are some vehicle's start or fixed end (resolved fleet)."""
    rows: set[int] = set()
    for v in fleet.vehicles:
        rows.add(_row(v.start))
        if isinstance(v.end, int) and not isinstance(v.end, bool):
            rows.add(int(v.end))
    return np.array(sorted(rows), dtype=np.int64)


def check_feasible(coords: np.ndarray, fleet: Fleet, *, home: int | None = None) -> None:
    """Raise :class:`InvalidInputError` when no plan can serve every site with ``fleet``.

    Checks, in order: a type whose start-to-end leg alone exceeds its range
    (``vehicles[k]``); a site that no type can reach and come back from within its range
    (``sites[ROW]``: a closed route needs 2 d(start, site) <= max_distance, a fixed end
    d(start, site) + d(site, end), an open path d(start, site)); more sites than the fleet
    can take when every type caps its sorties and waypoints (``vehicles``). Cheap (O(n x
    types)), so the service runs it when a job is submitted.

    coords: float64 (n, 2); fleet: resolved, or give ``home`` to resolve it here.
    """
    coords = np.asarray(coords, dtype=np.float64)
    fleet = _resolved(coords, fleet, home)
    n = coords.shape[0]
    for k, v in enumerate(fleet.vehicles):
        s = _row(v.start)
        if _end_kind(s, v.end) == FIXED and v.max_distance is not None:
            leg = float(np.hypot(*(coords[s] - coords[_row(v.end)])))
            if leg > v.max_distance * (1.0 + RANGE_TOL):
                raise InvalidInputError(
                    f"vehicles[{k}]", f"its start (site {s}) and end (site {v.end}) are "
                    f"{leg:.1f} apart, more than its max_distance {v.max_distance:.1f}")
    cust = np.ones(n, bool)
    cust[depot_rows(fleet)] = False
    rows = np.flatnonzero(cust)
    if rows.size == 0:
        return
    p = coords[rows]
    ok = np.zeros(rows.size, bool)
    ratio = np.full(rows.size, np.inf)
    best_t = np.zeros(rows.size, np.int64)
    for t, v in enumerate(fleet.vehicles):
        s = _row(v.start)
        kind = _end_kind(s, v.end)
        if v.max_distance is None:
            ok[:] = True
            ratio[:] = 0.0
            break
        d = np.hypot(*(p - coords[s]).T)
        if kind == CLOSED:
            need = d + d
        elif kind == FIXED:
            need = d + np.hypot(*(p - coords[_row(v.end)]).T)
        else:
            need = d
        ok |= need <= v.max_distance * (1.0 + RANGE_TOL)
        with np.errstate(over="ignore"):  # a tiny range: the ratio is inf, as it should be
            r = need / v.max_distance
        better = r < ratio
        ratio[better] = r[better]
        best_t[better] = t
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        row = int(rows[i])
        t = int(best_t[i])
        v = fleet.vehicles[t]
        s = _row(v.start)
        kind = _end_kind(s, v.end)
        d = float(np.hypot(*(coords[row] - coords[s])))
        maxd = float(v.max_distance or 0.0)
        starts = sorted({_row(u.start) for u in fleet.vehicles})
        near = float(np.hypot(*(coords[starts] - coords[row]).T).min())
        head = f"site {row} is {near:.1f} from the nearest start"
        if kind == CLOSED:
            msg = (f"{head}; a route of vehicles[{t}] (max_distance {maxd:.1f}) reaches "
                   f"at most {maxd / 2:.1f} from its start and back")
        elif kind == FIXED:
            via = d + float(np.hypot(*(coords[row] - coords[_row(v.end)])))
            msg = (f"{head}; a route of vehicles[{t}] (max_distance {maxd:.1f}) through it "
                   f"from its start to its end is at least {via:.1f}")
        else:
            msg = (f"{head}; an open route of vehicles[{t}] (max_distance {maxd:.1f}) reaches "
                   f"at most {maxd:.1f} from its start, and the site is {d:.1f} from it")
        raise InvalidInputError(f"sites[{row}]", msg)
    caps = [(v.count, v.sortie_cap, v.max_sites) for v in fleet.vehicles]
    finite = [(k, c, s) for k, c, s in caps if c is not None and s is not None]
    if len(finite) == len(caps):
        total = sum(k * c * s for k, c, s in finite)
        if total < rows.size:
            parts = " + ".join(f"{k} x {c} x {s}" for k, c, s in finite)
            raise InvalidInputError(
                "vehicles", f"the fleet visits at most {total} sites (count x sorties x "
                f"max_sites: {parts}) but {rows.size} sites need a visit")


# -- plan assembly ---------------------------------------------------------------------------


def _route_sites(fleet: Fleet, t: int, customers: np.ndarray) -> tuple[np.ndarray, int]:
    v = fleet.vehicles[t]
    s = _row(v.start)
    kind = _end_kind(s, v.end)
    parts = [np.array([s]), customers]
    if kind == FIXED:
        parts.append(np.array([_row(v.end)]))
    return np.concatenate(parts).astype(np.int32), kind


def _make_plan(coords: np.ndarray, fleet: Fleet, items: list[tuple[int, int, np.ndarray]],
               hold_s: np.ndarray | None) -> Plan:
    """items: (vehicle, type, full site array) in each vehicle's flying order."""
    items = [it for it in items if it[2].shape[0] > 0]
    items.sort(key=lambda it: it[0])  # stable: sortie order kept
    routes: list[Route] = []
    sortie: dict[int, int] = {}
    for veh, t, sites in items:
        v = fleet.vehicles[t]
        kind = _end_kind(_row(v.start), v.end)
        n_wp = sites.shape[0] - (1 if kind != FIXED else 2)
        if n_wp <= 0:
            continue
        length = route_length(coords, sites, closed=kind == CLOSED)
        duration = route_duration(length, v.speed, hold_s,
                                  sites[1:] if kind != FIXED else sites[1:-1])
        k = sortie.get(veh, 0)
        sortie[veh] = k + 1
        routes.append(Route(vehicle=veh, vehicle_type=t, sortie=k, sites=sites,
                            closed=kind == CLOSED, length=length, duration=duration,
                            open_path=kind == OPEN))
    return Plan(routes=tuple(routes), fleet=fleet, labels=tuple(fleet.vehicle_labels()))


def plan_key(plan: Plan) -> tuple[float, float]:
    """(objective, total): what ``plan.fleet.objective`` minimises, lexicographically."""
    if plan.fleet.objective == "min_max":
        return plan.max_vehicle_length, plan.total_length
    return plan.total_length, plan.total_length


# -- sequences -------------------------------------------------------------------------------


def _cuts(tour: np.ndarray, is_depot: np.ndarray, limit: int) -> list[tuple[int, bool]]:
    """Candidate (offset, forward) cuts of the cyclic customer sequence: where the tour
    leaves a depot, forward and backward (the position after the depot going backward)."""
    dep_pos = np.flatnonzero(is_depot[tour])
    cpos = np.cumsum(~is_depot[tour]) - 1  # customer index at or before each tour position
    m = int(cpos[-1]) + 1
    out: list[tuple[int, bool]] = []
    for p in dep_pos[:max(1, limit)]:
        fwd = int(cpos[p] + 1) % m  # first customer after the depot
        bwd = int(cpos[p]) % m  # last customer before it: first going backward
        for c in ((fwd, True), (bwd, False)):
            if c not in out:
                out.append(c)
    return out[:max(limit, 1)]


def _sequence(cyc: np.ndarray, cut: tuple[int, bool]) -> np.ndarray:
    off, fwd = cut
    return np.roll(cyc, -off) if fwd else np.roll(cyc[::-1], -(cyc.shape[0] - 1 - off))


def _uncapped(types: TypeArrays) -> TypeArrays:
    return dataclasses.replace(types, cap=np.full_like(types.cap, -1))


def hilbert_order(xy: np.ndarray, order: int = 16) -> np.ndarray:
    """int64 (n,): the rows of ``xy`` (float64 (n, 2)) sorted by their index on a Hilbert
    curve of ``order`` levels over their bounding square. O(n log n), for estimates."""
    side = (1 << order) - 1
    lo = xy.min(axis=0)
    span = float(max((xy.max(axis=0) - lo).max(), 1e-300))
    q = np.round((xy - lo) / span * side).astype(np.int64)
    x, y = q[:, 0].copy(), q[:, 1].copy()
    d = np.zeros(xy.shape[0], dtype=np.int64)
    s = 1 << (order - 1)
    while s > 0:
        rx = (x & s) > 0
        ry = (y & s) > 0
        d += s * s * ((3 * rx) ^ ry)
        flip = ~ry
        both = flip & rx
        x = np.where(both, side - x, x)
        y = np.where(both, side - y, y)
        x, y = np.where(flip, y, x), np.where(flip, x, y)
        s >>= 1
    return np.argsort(d, kind="stable")


def estimate_routes(coords: np.ndarray, fleet: Fleet, max_route: int | None = None
                    ) -> tuple[int, int] | None:
    """(customers, routes) of the exact min_total split, without route-count caps, of the
    customers in Hilbert-curve order: before any tour, how many routes the fleet will
    need (docs/decisions.md §32). None when that split finds no feasible plan (the
    routing stage then raises the error itself). ``max_route`` caps the customers of one
    route as well, which bounds the split's cost when the routes are long (the estimate
    is then at least m / max_route routes).

    coords: float64 (n, 2); fleet resolved. O(n log n + m x min(route size, max_route)),
    no n x n.
    """
    n = coords.shape[0]
    is_depot = np.zeros(n, bool)
    is_depot[depot_rows(fleet)] = True
    cust = np.flatnonzero(~is_depot)
    m = int(cust.shape[0])
    if m == 0:
        return None
    xy = np.ascontiguousarray(coords[cust], dtype=np.float64)
    types = _uncapped(type_arrays(coords, fleet, m))
    if max_route is not None:
        types = dataclasses.replace(types, maxs=np.minimum(types.maxs, max(int(max_route), 1)))
    try:
        seg = split_min_total(np.ascontiguousarray(xy[hilbert_order(xy)]), types)
    except InvalidInputError:
        return None
    return m, int(seg.n_routes)


# -- the entry point -------------------------------------------------------------------------


def _sub_ctx(ctx: SearchContext, deadline: float | None, work_s: float | None) -> SearchContext:
    return SearchContext(seed=ctx.seed, deadline=deadline, callbacks=ctx.callbacks,
                         stage=ctx.stage, length_scale=ctx.length_scale, t0=ctx.t0,
                         work_s=work_s)


def _assign_vehicles(seg: Segments, types: TypeArrays, fleet: Fleet) -> np.ndarray:
    """min_total: each route, in sequence order, to the least loaded vehicle of its type
    with a sortie left (ties: the first)."""
    first = np.concatenate([[0], np.cumsum([v.count for v in fleet.vehicles])]).astype(int)
    load = np.zeros(fleet.n_vehicles)
    used = np.zeros(fleet.n_vehicles, np.int64)
    out = np.empty(seg.n_routes, np.int32)
    for r in range(seg.n_routes):
        t = int(seg.rtype[r])
        per = int(types.per_vehicle[t])
        cand = np.arange(first[t], first[t + 1])
        if per >= 0:
            cand = cand[used[cand] < per]
        veh = int(cand[np.argmin(load[cand])])
        out[r] = veh
        load[veh] += seg.cost[r]
        used[veh] += 1
    return out


def _single_path(coords: np.ndarray, tour: np.ndarray, fleet: Fleet, cust: np.ndarray,
                 ctx: SearchContext, hold_s: np.ndarray | None) -> Plan:
    """One vehicle, no limits, one open or fixed-end route: the best cut of the giant tour
    for the path, then the path optimised over every site."""
    v = fleet.vehicles[0]
    s = _row(v.start)
    kind = _end_kind(s, v.end)
    cyc = tour[cust[tour]].astype(np.int64)
    m = cyc.shape[0]
    p = coords[cyc]
    legs = np.hypot(*(p - np.roll(p, -1, axis=0)).T)  # legs[i]: cyc[i] -> cyc[i+1]
    ds = np.hypot(*(p - coords[s]).T)
    de = np.hypot(*(p - coords[_row(v.end)]).T) if kind == FIXED else np.zeros(m)
    # Forward from customer i to i-1: start->c_i + cycle - leg(i-1, i) + c_{i-1}->end;
    # backward from i to i+1: start->c_i + cycle - leg(i, i+1) + c_{i+1}->end.
    prev = np.roll(np.arange(m), 1)
    nxt = np.roll(np.arange(m), -1)
    fwd = ds - legs[prev] + de[prev] if m > 1 else ds + de
    bwd = ds - legs + de[nxt] if m > 1 else ds + de
    i_f, i_b = int(np.argmin(fwd)), int(np.argmin(bwd))
    seq = np.roll(cyc, -i_f) if fwd[i_f] <= bwd[i_b] else np.roll(cyc[::-1], -(m - 1 - i_b))
    from dttgf_core.routing.paths import optimise_route

    sites, _ = _route_sites(fleet, 0, seq)
    out = optimise_route(coords, sites, closed=False, fixed_end=kind == FIXED, ctx=ctx)
    return _make_plan(coords, fleet, [(0, 0, out.astype(np.int32))], hold_s)


def plan_fleet(coords: np.ndarray, tour: np.ndarray, fleet: Fleet, ctx: SearchContext,
               params: RoutingParams | None = None, *, hold_s: np.ndarray | None = None
               ) -> Plan:
    """The routes of ``fleet`` from the giant ``tour`` (see the module docstring).

    Args:
        coords: float64 (n, 2), input units.
        tour: int32 (n,), a closed tour over every row.
        fleet: resolved (every ``start`` a row; :meth:`Fleet.resolved`).
        ctx: the stage's deadline or ``work_s``, and the cancel poll.
        params: :class:`~dttgf_core.routing.RoutingParams` (None: defaults).
        hold_s: float64 (n,) loiter seconds per site, for durations.
    Raises InvalidInputError when the fleet cannot serve every site.
    """
    from dttgf_core.routing import RoutingParams

    prm = params if isinstance(params, RoutingParams) else RoutingParams()
    coords = np.ascontiguousarray(coords, dtype=np.float64)
    tour = np.asarray(tour, dtype=np.int64)
    n = coords.shape[0]
    if tour.shape != (n,) or not np.array_equal(np.sort(tour), np.arange(n)):
        raise ValueError(f"tour must be a permutation of the {n} rows")
    fleet = _resolved(coords, fleet, None)
    check_feasible(coords, fleet)
    is_depot = np.zeros(n, bool)
    is_depot[depot_rows(fleet)] = True
    cust = ~is_depot
    m = int(cust.sum())
    if m == 0:
        return _make_plan(coords, fleet, [], hold_s)
    v0 = fleet.vehicles[0]
    if (fleet.n_vehicles == 1 and not v0.limited and v0.sortie_cap == 1):
        kind0 = _end_kind(_row(v0.start), v0.end)
        if kind0 != CLOSED:
            return _single_path(coords, tour, fleet, cust, ctx, hold_s)
    types = type_arrays(coords, fleet, m)
    cyc = tour[cust[tour]].astype(np.int64)
    cuts = _cuts(tour, is_depot, prm.cuts)
    scored = []
    free_types = _uncapped(types)
    for c in cuts:
        seq = _sequence(cyc, c)
        scored.append((split_min_total(coords[seq], free_types).cost.sum(), c))
    scored.sort(key=lambda q: q[0])
    vtype = fleet.vehicle_type_of()
    seg: Segments | None = None
    first_err: InvalidInputError | None = None
    seq = cyc
    for _, c in scored:
        seq = _sequence(cyc, c)
        try:
            if fleet.objective == "min_max":
                seg = split_min_max(coords[seq], types, vtype, iters=prm.minmax_iters)
            else:
                seg = split_min_total(coords[seq], types, penalty_iters=prm.penalty_iters)
                seg = dataclasses.replace(seg, vehicle=_assign_vehicles(seg, types, fleet))
            break
        except InvalidInputError as exc:
            first_err = first_err or exc
    if seg is None:
        assert first_err is not None
        raise first_err
    xy = np.ascontiguousarray(coords[seq])
    inv = np.full(n, -1, np.int64)  # site row -> sequence position
    inv[seq] = np.arange(m)
    routes = [np.arange(seg.a[r], seg.b[r], dtype=np.int64) for r in range(seg.n_routes)]
    rt = seg.rtype
    split_plan = _make_plan(coords, fleet, [
        (int(seg.vehicle[r]), int(rt[r]), _route_sites(fleet, int(rt[r]), seq[loc])[0])
        for r, loc in enumerate(routes)], hold_s)
    ext = np.ptp(coords, axis=0).max() if n > 1 else 0.0
    eps = 1e-10 * max(float(ext), 1e-12)
    if prm.perturb and prm.inter_moves and seg.n_routes > 1:
        search = _genetic_search if prm.genetic and fleet.objective == "min_total" \
            else _perturb_search
        if prm.ruin and fleet.objective == "min_total" and len(fleet.vehicles) == 1 \
                and not bool((types.cap >= 0).any()) \
                and m <= prm.ruin_max_route * seg.n_routes:
            search = _ruin_search
        seg, routes, ctx_left = search(xy, seg, routes, types, fleet, vtype, ctx,
                                                prm, eps)
        rt = seg.rtype
    else:
        ctx_left = ctx.work_s
    rs = _route_set(routes, seg, types, fleet)
    rounds = prm.rounds if prm.inter_moves else 1
    route_sites: list[np.ndarray] = [_route_sites(fleet, int(rt[r]), seq[routes[r]])[0]
                                     for r in range(len(routes))]
    changed = np.ones(len(routes), bool)
    work_total = ctx_left
    last = False
    for rnd in range(rounds):
        if ctx.should_stop():
            break
        # This round's share of what is left: 1/3, then 1/2, then all (rounds = 3).
        frac = 1.0 / (rounds - rnd)
        round_end = None if ctx.deadline is None else \
            time.monotonic() + frac * max(0.0, ctx.time_left())
        round_work = None if work_total is None else work_total * frac
        if prm.inter_moves:
            max_evals = prm.max_evals if prm.max_evals is not None else 50 * m * prm.k
            deadline = None
            if round_work is not None:
                max_evals = min(max_evals, int(round_work * prm.inter_share * prm.move_rate))
            if round_end is not None:
                deadline = time.monotonic() + prm.inter_share * max(
                    0.0, round_end - time.monotonic())
            res = inter_route_search(xy, rs, objective=fleet.objective, k=prm.k,
                                     switches=(prm.relocate, prm.swap, prm.two_opt_star),
                                     max_evals=max_evals, deadline=deadline, ctx=ctx, eps=eps,
                                     intra=prm.intra, oropt=prm.oropt,
                                     swap_star=prm.swap_star and fleet.objective == "min_total"
                                     and m >= prm.swap_star_min_customers)
            rs.routes = res.routes
            changed |= res.touched
            for rr in np.flatnonzero(res.touched).tolist():
                route_sites[rr] = _route_sites(fleet, int(rt[rr]), seq[rs.routes[rr]])[0]
            if rnd > 0 and res.moves == 0:
                # The routes stand: without a budget stop; with one, spend all that is
                # left on the routes themselves.
                if round_end is None and round_work is None:
                    break
                last = True
                changed[:] = True
                round_end = ctx.deadline
                round_work = work_total
        intra_work = None if round_work is None else round_work * (
            1.0 if last else 1.0 - prm.inter_share)
        if work_total is not None and round_work is not None:
            work_total -= round_work
        _optimise_routes(coords, ctx, rs, route_sites, changed, types.kind[rt], inv,
                         round_end, intra_work)
        changed[:] = False
        if last:
            break
    items = [(int(seg.vehicle[r]), int(rt[r]), route_sites[r]) for r in range(len(routes))
             if rs.routes[r].shape[0] > 0]
    plan = _make_plan(coords, fleet, items, hold_s)
    return split_plan if _worse(plan_key(plan), plan_key(split_plan), eps) else plan


def _route_set(routes: list[np.ndarray], seg: Segments, types: TypeArrays,
               fleet: Fleet) -> RouteSet:
    rt = seg.rtype
    return RouteSet(routes=routes, start_xy=np.stack([types.sx[rt], types.sy[rt]], axis=1),
                    end_xy=np.stack([types.ex[rt], types.ey[rt]], axis=1),
                    kind=types.kind[rt], maxd=types.maxd[rt], maxs=types.maxs[rt],
                    vehicle=seg.vehicle, n_vehicles=fleet.n_vehicles)


def _perturb_search(xy: np.ndarray, seg: Segments, routes: list[np.ndarray],
                    types: TypeArrays, fleet: Fleet, vtype: np.ndarray, ctx: SearchContext,
                    prm: RoutingParams, eps: float
                    ) -> tuple[Segments, list[np.ndarray], float | None]:
    """Iterated split + inter-route search (Prins 2004's giant tour from a solution): the
    current routes, ordered by type and by the angle of their centroid around their
    start, concatenated, lightly perturbed (``perturb_moves`` random reversals of 2-12
    positions), split again and improved by the inter-route search; kept when better.
    Unperturbed, the split can rebuild the current routes, so a round never loses them.

    Runs ``perturb_share`` of the budget (deterministic: ``perturb_rate`` customer
    visits per nominal second, one visit per customer per iteration), or
    ``perturb_iters`` iterations without one. Returns the best (segments, routes) and the
    deterministic work left for the later steps (None when not in that mode).
    """
    m = xy.shape[0]
    rng = np.random.default_rng(ctx.seed)
    iters = prm.perturb_iters
    deadline = None
    work_left = ctx.work_s
    if ctx.deadline is not None:
        deadline = time.monotonic() + prm.perturb_share * max(0.0, ctx.time_left())
    elif ctx.work_s is not None:
        budget = int(ctx.work_s * prm.perturb_share * prm.perturb_rate / max(m, 1))
        iters = budget if iters is None else min(iters, budget)
        work_left = ctx.work_s * (1.0 - prm.perturb_share)
    elif iters is None:
        iters = max(1, min(100, 1_000_000 // max(m, 1)))

    neigh = knn_lists(xy, prm.k)

    def improve(sg: Segments, rr: list[np.ndarray], until: float | None
                ) -> tuple[tuple[float, float], list[np.ndarray]]:
        res = inter_route_search(xy, _route_set(rr, sg, types, fleet),
                                 objective=fleet.objective, k=prm.k,
                                 switches=(prm.relocate, prm.swap, prm.two_opt_star),
                                 max_evals=50 * m * prm.k, deadline=until, ctx=ctx, eps=eps,
                                 intra=prm.intra, oropt=prm.oropt, neigh=neigh)
        lens = _local_lengths(xy, res.routes, sg, types)
        w = np.bincount(sg.vehicle, weights=lens, minlength=fleet.n_vehicles)
        tot = float(lens.sum())
        return (float(w.max()) if fleet.objective == "min_max" else tot, tot), res.routes

    cur_key, cur = improve(seg, routes, deadline)
    cur_seg = seg
    it = 0
    while not ctx.should_stop():
        if iters is not None and it >= iters:
            break
        if deadline is not None and time.monotonic() >= deadline:
            break
        it += 1
        order = _chromosome(xy, cur, cur_seg.rtype, types)
        for _ in range(prm.perturb_moves):
            i = int(rng.integers(0, max(m - 1, 1)))
            ln = int(rng.integers(2, 13))
            order[i:i + ln] = order[i:i + ln][::-1].copy()
        try:
            if fleet.objective == "min_max":
                sg = split_min_max(xy[order], types, vtype, iters=prm.minmax_iters)
            else:
                sg = split_min_total(xy[order], types, penalty_iters=prm.penalty_iters)
                sg = dataclasses.replace(sg, vehicle=_assign_vehicles(sg, types, fleet))
        except InvalidInputError:
            continue
        rr = [order[sg.a[r]:sg.b[r]] for r in range(sg.n_routes)]
        key, rr = improve(sg, rr, deadline)
        if _worse(cur_key, key, eps):
            cur_key, cur, cur_seg = key, rr, sg
    keep = [r for r in range(len(cur)) if cur[r].shape[0] > 0]
    out = Segments(a=cur_seg.a[keep], b=cur_seg.b[keep], rtype=cur_seg.rtype[keep],
                   vehicle=cur_seg.vehicle[keep], cost=cur_seg.cost[keep])
    return out, [cur[r] for r in keep], work_left


def _chromosome(xy: np.ndarray, routes: list[np.ndarray], rtype: np.ndarray,
                types: TypeArrays) -> np.ndarray:
    """int64 (m,): the giant tour of a plan, its non-empty routes concatenated in order of
    type, then of the angle of their centroid around their start (Prins 2004; HGS)."""
    live = [r for r in range(len(routes)) if routes[r].shape[0] > 0]
    ang = []
    for r in live:
        t = int(rtype[r])
        c = xy[routes[r]].mean(axis=0)
        ang.append((t, float(np.arctan2(c[1] - types.sy[t], c[0] - types.sx[t]))))
    return np.concatenate([routes[live[i]] for i in sorted(range(len(live)),
                                                           key=lambda i: ang[i])])


def _reverse_some(order: np.ndarray, rng: np.random.Generator, moves: int,
                  longest: int) -> np.ndarray:
    """``order`` with ``moves`` random reversals of 2..``longest`` positions (in place)."""
    m = order.shape[0]
    for _ in range(moves):
        i = int(rng.integers(0, max(m - 1, 1)))
        ln = int(rng.integers(2, max(longest, 2) + 1))
        order[i:i + ln] = order[i:i + ln][::-1].copy()
    return order


def _segments_of(routes: list[np.ndarray], rtype: np.ndarray, vehicle: np.ndarray,
                 cost: np.ndarray) -> Segments:
    """The segments of ``routes`` laid end to end in one sequence, in their order."""
    sizes = np.array([q.shape[0] for q in routes], dtype=np.int64)
    b = np.cumsum(sizes)
    return Segments(a=b - sizes, b=b, rtype=rtype, vehicle=vehicle, cost=cost)


def _ruin_search(xy: np.ndarray, seg: Segments, routes: list[np.ndarray],
                 types: TypeArrays, fleet: Fleet, vtype: np.ndarray, ctx: SearchContext,
                 prm: RoutingParams, eps: float
                 ) -> tuple[Segments, list[np.ndarray], float | None]:
    """min_total with one vehicle type and no sortie cap: ruin and recreate
    (:func:`~dttgf_core.routing.ruin.ruin_recreate`, docs/decisions.md §40) from the
    split's plan after one inter-route search, with ``ruin_spare`` x its routes (at least
    2) empty routes to open. The temperature falls from ``ruin_t0`` to ``ruin_t1`` times
    the plan's mean edge. Budget: ``perturb_share`` of the stage's, as
    :func:`_genetic_search`; in deterministic mode ``ruin_rate`` iterations a nominal
    second. Returns the best plan as (segments, routes) and the deterministic work left.
    """
    from dttgf_core.routing.ruin import fleet_minimise, ruin_recreate

    m = xy.shape[0]
    k = prm.genetic_k
    t0 = int(seg.rtype[0])

    def one_type(R: int) -> Segments:
        # Every route of vehicle type t0 (the only one here); a, b, cost unused.
        return Segments(a=np.zeros(R, np.int64), b=np.zeros(R, np.int64),
                        rtype=np.full(R, t0, np.int32), vehicle=np.zeros(R, np.int32),
                        cost=np.zeros(R))

    def searched(rs: RouteSet) -> list[np.ndarray]:
        # One inter-route search to convergence; the nonempty routes it leaves.
        res = inter_route_search(xy, rs, objective=fleet.objective, k=k,
                                 switches=(prm.relocate, prm.swap, prm.two_opt_star),
                                 max_evals=50 * m * k, deadline=None, ctx=ctx, eps=eps,
                                 intra=prm.intra, oropt=prm.oropt)
        return [q for q in res.routes if q.shape[0] > 0]

    rr = searched(_route_set(routes, seg, types, fleet))
    # The perturbation's end, fixed before the fleet minimisation takes its share.
    pert_end = None if ctx.deadline is None else \
        time.monotonic() + prm.perturb_share * max(0.0, ctx.time_left())
    fm_deadline = fm_iters = None
    fm_left_s = 0.0
    if prm.ruin_fleet > 0.0 and len(rr) > 1:
        if pert_end is not None:
            fm_deadline = time.monotonic() + prm.ruin_fleet * max(
                0.0, pert_end - time.monotonic())
        elif ctx.work_s is not None:
            fm_iters = int(ctx.work_s * prm.perturb_share * prm.ruin_fleet
                           * prm.ruin_fleet_rate)
        else:
            fm_iters = max(1, min(prm.ruin_iters, 20 * m))
        fm = fleet_minimise(xy, _route_set(rr, one_type(len(rr)), types, fleet),
                            iters=fm_iters, deadline=fm_deadline, ctx=ctx, wide_k=prm.ruin_k,
                            strings=prm.ruin_strings, length=prm.ruin_len,
                            blink=prm.ruin_blink, route_share=prm.ruin_fleet_route,
                            scan=prm.ruin_fleet_scan, stall=int(prm.ruin_fleet_stall * m),
                            seed=ctx.seed)
        rr = [q for q in fm.routes if q.shape[0] > 0]
        if fm.removed > 0 and prm.ruin_fleet_ls:
            # The fleet minimisation packs routes by cheapest insertion alone: one local
            # search over every route gives the ruin and recreate the slack to move in.
            rr = searched(_route_set(rr, one_type(len(rr)), types, fleet))
        if fm_iters is not None and ctx.deadline is None and ctx.work_s is not None:
            # What a stall left of its share goes to the ruin and recreate (by the
            # clock that happens by itself: both end at pert_end).
            fm_left_s = max(0, fm_iters - fm.iterations) / prm.ruin_fleet_rate
    rr += [np.zeros(0, np.int64)] * max(2, int(np.ceil(prm.ruin_spare * len(rr))))
    one = one_type(len(rr))
    # The split's route count, as the first search keeps every route it was given.
    edge = float(_local_lengths(xy, rr, one, types).sum()) / max(1, m + len(routes))
    work_left = ctx.work_s
    deadline = iters = None
    if pert_end is not None:
        deadline = pert_end
    elif ctx.work_s is not None:
        share = prm.ruin_fleet if fm_iters is not None else 0.0
        iters = int((ctx.work_s * prm.perturb_share * (1.0 - share) + fm_left_s)
                    * prm.ruin_rate)
        work_left = ctx.work_s * (1.0 - prm.perturb_share)
    else:
        iters = max(1, min(prm.ruin_iters, 20 * m))
    res = ruin_recreate(xy, _route_set(rr, one, types, fleet), iters=iters,
                        deadline=deadline, ctx=ctx, eps=eps, k=k, wide_k=prm.ruin_k,
                        hot=prm.ruin_t0 * edge, cold=prm.ruin_t1 * edge,
                        strings=prm.ruin_strings, length=prm.ruin_len,
                        blink=prm.ruin_blink, route_share=prm.ruin_route,
                        scan=prm.ruin_scan, ls_share=prm.ruin_ls,
                        switches=(prm.relocate, prm.swap, prm.two_opt_star),
                        intra=prm.intra, oropt=prm.oropt, seed=ctx.seed)
    best = [q for q in res.routes if q.shape[0] > 0]
    B = len(best)
    out = _segments_of(best, np.full(B, t0, np.int32), np.zeros(B, np.int32), np.zeros(B))
    out = dataclasses.replace(out, cost=_local_lengths(xy, best, out, types))
    out = dataclasses.replace(out, vehicle=_assign_vehicles(out, types, fleet))
    return out, best, work_left


def _genetic_search(xy: np.ndarray, seg: Segments, routes: list[np.ndarray],
                    types: TypeArrays, fleet: Fleet, vtype: np.ndarray, ctx: SearchContext,
                    prm: RoutingParams, eps: float
                    ) -> tuple[Segments, list[np.ndarray], float | None]:
    """min_total: a route-first genetic search in the style of HGS (docs/decisions.md
    §27; :mod:`.population`). The first individual is the split's plan after the local
    search; until the population holds ``population`` individuals, each new one is the
    best's chromosome with a few random reversals or, for the share ``petal_seeds`` of
    them when every type starts at one site, a sweep of petals around it
    (:func:`~dttgf_core.routing.population.petal_order`, §36), then each is the order
    crossover of
    two parents chosen by binary tournament. Every child is split exactly and improved
    by the inter-route search with intra-route moves; when the population reaches
    ``population + offspring`` the survivors are selected (clones, then the worst biased
    fitness; the best always stays).

    With ``soft_range``, at least ``soft_min_customers`` customers and no route caps, a
    child is split and searched with soft ranges at the current penalty ``lam`` (HGS's
    penalised search): it may cross infeasible plans, with fewer and fuller routes, on
    its way. A child that ends infeasible is searched once more at ``repair_boost`` x the
    penalty and dropped if still infeasible, so the population holds feasible plans
    only. Every ``penalty_every`` children the penalty moves towards the share
    ``feasible_target`` of children feasible after their first search (x 1.2 when fewer,
    x 0.85 when more).

    Budget: ``perturb_share`` of the stage's, as :func:`_perturb_search`; in
    deterministic mode a child costs ``genetic_child_s + m / genetic_rate`` nominal
    seconds. Returns the best individual as (segments, routes) and the deterministic
    work left.
    """
    from dttgf_core.routing.population import (
        Individual,
        Population,
        order_crossover,
        petal_order,
    )
    from dttgf_core.routing.split import split_soft

    m = xy.shape[0]
    rng = np.random.default_rng(ctx.seed)
    iters = prm.perturb_iters
    deadline = None
    work_left = ctx.work_s
    if ctx.deadline is not None:
        deadline = time.monotonic() + prm.perturb_share * max(0.0, ctx.time_left())
    elif ctx.work_s is not None:
        # A child costs a fixed part (the Python around the kernels) and a part in m.
        budget = int(ctx.work_s * prm.perturb_share
                     / (prm.genetic_child_s + m / prm.genetic_rate))
        iters = budget if iters is None else min(iters, budget)
        work_left = ctx.work_s * (1.0 - prm.perturb_share)
    elif iters is None:
        iters = max(1, min(100, 1_000_000 // max(m, 1)))
    k = prm.genetic_k
    neigh = knn_lists(xy, k)
    soft = prm.soft_range and m >= prm.soft_min_customers \
        and not bool((types.cap >= 0).any()) and bool(np.isfinite(types.maxd).any())
    lam = prm.penalty_start
    star = prm.swap_star and m >= prm.swap_star_min_customers

    def search(rr: list[np.ndarray], rtype: np.ndarray, vehicle: np.ndarray,
               lam_: float) -> tuple[Individual, bool]:
        sg = Segments(a=np.zeros(len(rr), np.int64), b=np.zeros(len(rr), np.int64),
                      rtype=rtype, vehicle=vehicle, cost=np.zeros(len(rr)))
        res = inter_route_search(xy, _route_set(rr, sg, types, fleet),
                                 objective=fleet.objective, k=k,
                                 switches=(prm.relocate, prm.swap, prm.two_opt_star),
                                 max_evals=50 * m * k, deadline=deadline, ctx=ctx,
                                 eps=eps, intra=prm.intra, oropt=prm.oropt, neigh=neigh,
                                 lam=lam_, swap_star=star)
        keep = [r for r in range(len(res.routes)) if res.routes[r].shape[0] > 0]
        out = [res.routes[r] for r in keep]
        lens = _local_lengths(xy, out, dataclasses.replace(sg, rtype=rtype[keep]), types)
        ok = bool(np.all(lens <= types.maxd[rtype[keep]] * (1.0 + RANGE_TOL)))
        tot = float(lens.sum())
        return Individual(routes=out, rtype=rtype[keep], vehicle=vehicle[keep], cost=lens,
                          key=(tot, tot),
                          chromosome=_chromosome(xy, out, rtype[keep], types)), ok

    feasible_log: list[bool] = []

    def split_search(order: np.ndarray, lam_: float) -> tuple[Individual, bool] | None:
        """The chromosome ``order`` split (soft at penalty ``lam_``, hard when it is < 0)
        and searched; None when it cannot be split."""
        try:
            if lam_ >= 0.0:
                sg = split_soft(xy[order], types, lam_, prm.soft_reach)
            else:
                sg = split_min_total(xy[order], types, penalty_iters=prm.penalty_iters)
        except InvalidInputError:
            return None
        sg = dataclasses.replace(sg, vehicle=_assign_vehicles(sg, types, fleet))
        rr = [order[sg.a[r]:sg.b[r]] for r in range(sg.n_routes)]
        return search(rr, sg.rtype, sg.vehicle, lam_)

    def child(order: np.ndarray) -> Individual | None:
        first = split_search(order, lam if soft else -1.0)
        if first is None:
            return None
        ind, ok = first
        if not soft:
            return ind
        feasible_log.append(ok)
        if not ok:
            ind, ok = search(ind.routes, ind.rtype, ind.vehicle, lam * prm.repair_boost)
        if ok:
            return ind
        # Still over range. Near the range's floor most soft children end so, and dropping
        # them left the search with no children at all (§36); the hard split of the same
        # chromosome is feasible by construction.
        hard = split_search(order, -1.0)
        return None if hard is None else hard[0]

    pop = Population(n_close=prm.n_close, n_elite=prm.elite)
    pop.add(search(routes, seg.rtype, seg.vehicle, -1.0)[0])
    # Petal seeds (§36): with one start for every type, every other new individual of the
    # first population is a sweep of petals around it, of about as many routes as the
    # first plan's (x 0.7..1.3) from a random angle, until one is not within petal_within
    # of the best.
    one_start = bool(np.all(types.sx == types.sx[0]) and np.all(types.sy == types.sy[0]))
    petals = max(1, len(pop.best().routes))
    seeds = round(prm.petal_seeds * (prm.population - 1)) if one_start else 0
    seeded = 0
    it = 0
    while not ctx.should_stop():
        if iters is not None and it >= iters:
            break
        if deadline is not None and time.monotonic() >= deadline:
            break
        it += 1
        petal = len(pop) < prm.population and seeded < seeds and it % 2 == 0
        if petal:
            seeded += 1
            order = petal_order(xy, float(types.sx[0]), float(types.sy[0]),
                                petals * float(rng.uniform(0.7, 1.3)),
                                float(rng.uniform(-np.pi, np.pi)))
        elif len(pop) < prm.population:
            order = _reverse_some(pop.best().chromosome.copy(), rng,
                                  int(rng.integers(1, 4 * prm.perturb_moves + 1)), 12)
        else:
            p1 = pop.tournament(rng)
            p2 = pop.tournament(rng)
            i, j = sorted(int(x) for x in rng.choice(m + 1, size=2, replace=False))
            order = order_crossover(p1.chromosome, p2.chromosome, i, j)
        c = child(order)
        if petal and (c is None or c.key[0] > pop.best().key[0] * (1.0 + prm.petal_within)):
            # A petal plan that is not within reach of the best ends the seeding: the range
            # is loose enough for the tour's own children (§36).
            seeds = seeded
        if soft and len(feasible_log) >= prm.penalty_every:
            share = sum(feasible_log) / len(feasible_log)
            if share < prm.feasible_target - 0.05:
                lam = min(lam * 1.2, 1e4)
            elif share > prm.feasible_target + 0.05:
                lam = max(lam * 0.85, 1e-3)
            feasible_log.clear()
        if c is None:
            continue
        pop.add(c)
        if len(pop) >= prm.population + prm.offspring:
            pop.select_survivors(prm.population)
    best = pop.best()
    return (_segments_of(best.routes, best.rtype, best.vehicle, best.cost), best.routes,
            work_left)


def _local_lengths(xy: np.ndarray, routes: list[np.ndarray], seg: Segments,
                   types: TypeArrays) -> np.ndarray:
    """float64 (R,): the lengths of routes of local customers (0 when empty)."""
    out = np.zeros(len(routes))
    for r, q in enumerate(routes):
        if q.shape[0] == 0:
            continue
        t = int(seg.rtype[r])
        p = [np.array([[types.sx[t], types.sy[t]]]), xy[q]]
        if types.kind[t] == CLOSED:
            p.append(p[0])
        elif types.kind[t] == FIXED:
            p.append(np.array([[types.ex[t], types.ey[t]]]))
        out[r] = path_length(np.vstack(p))
    return out


def _optimise_routes(coords: np.ndarray, ctx: SearchContext, rs: RouteSet,
                     route_sites: list[np.ndarray], changed: np.ndarray, kinds: np.ndarray,
                     inv: np.ndarray, until: float | None, work_s: float | None) -> None:
    """optimise_route on every changed route (in place), each with its share of the time
    up to ``until`` or of ``work_s`` by its size."""
    from dttgf_core.routing.paths import optimise_route

    todo = [int(r) for r in np.flatnonzero(changed) if rs.routes[r].shape[0] > 1]
    sizes = [float(rs.routes[r].shape[0]) for r in todo]
    left = float(sum(sizes))
    work_left = work_s
    for r, size in zip(todo, sizes, strict=True):
        if ctx.should_stop():
            break
        share = size / left if left > 0 else 1.0
        dl = None if until is None else time.monotonic() + share * max(
            0.0, until - time.monotonic())
        ws = None if work_left is None else work_left * share
        sub = _sub_ctx(ctx, dl, ws)
        kind = int(kinds[r])
        out = optimise_route(coords, route_sites[r], closed=kind == CLOSED,
                             fixed_end=kind == FIXED, ctx=sub)
        if sub.cancelled:
            ctx.cancelled = True
        route_sites[r] = out.astype(np.int32)
        rs.routes[r] = inv[out[1:-1] if kind == FIXED else out[1:]]
        left -= size
        if work_left is not None and ws is not None:
            work_left -= ws


def _worse(a: tuple[float, float], b: tuple[float, float], eps: float) -> bool:
    """Key a is worse than b beyond rounding (lengths summed in another order)."""
    tol = eps + 1e-12 * abs(b[0])
    if a[0] > b[0] + tol:
        return True
    return abs(a[0] - b[0]) <= tol and a[1] > b[1] + eps + 1e-12 * abs(b[1])
