"""The split: a sequence of customers (the giant tour's order) into feasible routes.

Prins (2004) route-first cluster-second, exact over the given order:

- :func:`split_min_total` minimises the sum of route lengths. Each segment is flown by
  the best vehicle type for its start, end and limits. Types with a range relax forward
  while the segment's inner length fits the range, so a split costs O(m x route size);
  types without one use a monotone deque over their ``max_sites`` window (Vidal 2016),
  O(m): a vehicle without limits never makes the split quadratic. Caps on the number of
  routes of a type (``count x sorties``) are met by a Lagrangian penalty per route of
  that type, searched by doubling then bisection; a split that still needs more routes
  than the fleet flies raises :class:`InvalidInputError`.
- :func:`split_min_max` cuts the sequence into at most one block per physical vehicle
  (in fleet order), each block split into that vehicle's sorties, minimising the largest
  block cost: bisection on the bound, with a greedy feasibility check (each vehicle takes
  the longest block it can fly within the bound, exact since a block's best split cost
  never decreases as the block grows), and an exact sortie-layered DP per block.

Coordinates are the customers' in sequence order (float64 (m, 2)); the result names
segments ``[a, b)`` of that sequence.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dttgf_core._lazy import lazy_module
from dttgf_core.errors import InvalidInputError

_k = lazy_module("dttgf_core.routing._kernels")

# End kinds, as in the kernels.
CLOSED, FIXED, OPEN = 0, 1, 2
# Relative slack on every range comparison (the split's sums and a route's length summed
# in another order differ by rounding).
RANGE_TOL = 1e-9
# Sortie layers x positions of the min-max block DP above which it keeps one label per
# position instead (memory: 12 bytes per cell).
LAYER_CELLS = 10_000_000


@dataclass(frozen=True)
class TypeArrays:
    """The vehicle types as the kernels read them; arrays (T,).

    sx, sy / ex, ey: float64 start / end coordinates (the start again when closed, unused
    when open); kind: int32 end kind; maxd: float64 range (inf: none); maxs: int64
    waypoint cap (a number >= every sequence when none); cap: int64 routes the type may
    fly in all (count x sorties; -1: no cap); per_vehicle: int64 sorties of one vehicle
    (-1: no cap).
    """

    sx: np.ndarray
    sy: np.ndarray
    ex: np.ndarray
    ey: np.ndarray
    kind: np.ndarray
    maxd: np.ndarray
    maxs: np.ndarray
    cap: np.ndarray
    per_vehicle: np.ndarray

    @property
    def n_types(self) -> int:
        return int(self.sx.shape[0])


@dataclass(frozen=True)
class Segments:
    """Routes as segments of the sequence.

    a, b: int64 (R,), route r visits sequence positions a[r] .. b[r]-1; rtype: int32
    (R,) its vehicle type; vehicle: int32 (R,) its physical vehicle (-1: not assigned
    yet); cost: float64 (R,) its length as the split computed it.
    """

    a: np.ndarray
    b: np.ndarray
    rtype: np.ndarray
    vehicle: np.ndarray
    cost: np.ndarray

    @property
    def n_routes(self) -> int:
        return int(self.a.shape[0])


def prefix_lengths(xy: np.ndarray) -> np.ndarray:
    """float64 (m,): P[0] = 0, P[k] = P[k-1] + |xy[k] - xy[k-1]|."""
    m = xy.shape[0]
    P = np.zeros(m)
    if m > 1:
        np.cumsum(np.hypot(*(np.diff(xy, axis=0)).T), out=P[1:])
    return P


def segment_cost(xy: np.ndarray, types: TypeArrays, t: int, a: int, b: int) -> float:
    """The length of the route of type t over sequence positions a..b-1 (b > a)."""
    p = xy[a:b]
    inner = float(np.hypot(*np.diff(p, axis=0).T).sum()) if b - a > 1 else 0.0
    s = np.array([types.sx[t], types.sy[t]])
    out = float(np.hypot(*(p[0] - s))) + inner
    if types.kind[t] == CLOSED:
        out += float(np.hypot(*(p[-1] - s)))
    elif types.kind[t] == FIXED:
        out += float(np.hypot(*(p[-1] - np.array([types.ex[t], types.ey[t]]))))
    return out


def _dp(xy: np.ndarray, P: np.ndarray, types: TypeArrays, pen: np.ndarray,
        lam: float = -1.0, reach: float = 1.0
        ) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    V, pred, ptype = _k.split_dp(
        np.ascontiguousarray(xy[:, 0]), np.ascontiguousarray(xy[:, 1]), P, types.sx,
        types.sy, types.ex, types.ey, types.kind, types.maxd, types.maxs,
        np.ascontiguousarray(pen, dtype=np.float64), RANGE_TOL, float(lam), float(reach))
    m = xy.shape[0]
    if not np.isfinite(V[m]):
        return float("inf"), np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int32)
    a_l: list[int] = []
    t_l: list[int] = []
    j = m
    while j > 0:
        a_l.append(int(pred[j]))
        t_l.append(int(ptype[j]))
        j = int(pred[j])
    a = np.array(a_l[::-1], dtype=np.int64)
    b = np.append(a[1:], m).astype(np.int64)
    return float(V[m]), a, b, np.array(t_l[::-1], dtype=np.int32)


def _segments(xy: np.ndarray, types: TypeArrays, a: np.ndarray, b: np.ndarray,
              t: np.ndarray, vehicle: np.ndarray | None = None) -> Segments:
    cost = np.array([segment_cost(xy, types, int(t[r]), int(a[r]), int(b[r]))
                     for r in range(a.shape[0])], dtype=np.float64)
    veh = np.full(a.shape[0], -1, np.int32) if vehicle is None else vehicle.astype(np.int32)
    return Segments(a=a, b=b, rtype=t.astype(np.int32), vehicle=veh, cost=cost)


def split_soft(xy: np.ndarray, types: TypeArrays, lam: float, reach: float) -> Segments:
    """The exact split of the sequence with soft ranges: a route of a type with a range
    may be up to ``reach`` x that range long and costs its length plus ``lam`` per unit
    beyond the range (the genetic search's penalised split, docs/decisions.md §27).
    Waypoint caps stay hard; route caps are not applied (the caller uses this only when
    no type caps its routes). ``cost`` holds the routes' plain lengths.

    xy: float64 (m, 2), the customers in sequence order; lam >= 0, reach >= 1. Raises
    InvalidInputError ("vehicles") when no split exists even so.
    """
    if lam < 0 or reach < 1.0:
        raise ValueError(f"need lam >= 0 and reach >= 1, got {lam!r}, {reach!r}")
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    m = xy.shape[0]
    if m == 0:
        z = np.zeros(0, np.int64)
        return Segments(z, z, np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros(0))
    cost, a, b, t = _dp(xy, prefix_lengths(xy), types, np.zeros(types.n_types), lam, reach)
    if not np.isfinite(cost):
        raise InvalidInputError("vehicles", "no vehicle type can fly the sites in this "
                                "order, even with soft ranges")
    return _segments(xy, types, a, b, t)


def split_min_total(xy: np.ndarray, types: TypeArrays, *, penalty_iters: int = 40,
                    refine_iters: int = 8) -> Segments:
    """The split of the sequence minimising the total route length, within every type's
    range, waypoint cap and route cap.

    xy: float64 (m, 2), the customers in sequence order. Raises InvalidInputError
    ("vehicles") when no split in this order fits the caps.
    """
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    m = xy.shape[0]
    T = types.n_types
    if m == 0:
        z = np.zeros(0, np.int64)
        return Segments(z, z, np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros(0))
    P = prefix_lengths(xy)
    capped = types.cap >= 0
    pen = np.zeros(T)
    cost, a, b, t = _dp(xy, P, types, pen)
    if not np.isfinite(cost):
        raise InvalidInputError("vehicles", "no vehicle type can fly the sites in any "
                                "split of the planned order")

    def over(tt: np.ndarray) -> np.ndarray:
        counts = np.bincount(tt, minlength=T)
        return capped & (counts > types.cap)

    if not over(t).any():
        return _segments(xy, types, a, b, t)
    # A route's penalty starts at about one leg and doubles per round; past the scale of
    # every route of the sequence together it can only trade routes for routes.
    scale = float(P[-1] + 2.0 * np.hypot(*(xy - xy.mean(axis=0)).T).sum()) + 1.0
    base = max(scale / m, 1e-9)
    lo = pen.copy()
    best: tuple[float, np.ndarray, np.ndarray, np.ndarray] | None = None
    hi: np.ndarray | None = None
    for _ in range(penalty_iters):
        bad = over(t)
        if not bad.any():
            hi = pen.copy()
            best = (float(sum(segment_cost(xy, types, int(t[r]), int(a[r]), int(b[r]))
                              for r in range(a.shape[0]))), a, b, t)
            break
        lo = pen.copy()
        if (pen[bad] > 1e6 * scale).all():
            break
        pen[bad] = np.maximum(pen[bad] * 2.0, base)
        _, a, b, t = _dp(xy, P, types, pen)
    if best is None or hi is None:
        counts = np.bincount(t, minlength=T)
        bad = np.flatnonzero(over(t))
        k = int(bad[0])
        raise InvalidInputError(
            "vehicles", f"the sites need at least {int(counts[k])} routes of vehicles[{k}] "
            f"in the planned order, but its vehicles fly at most {int(types.cap[k])} "
            "(count x sorties)")
    # Bisection between the last penalties that broke a cap and the first that met all.
    for _ in range(refine_iters):
        mid = 0.5 * (lo + hi)
        _, a, b, t = _dp(xy, P, types, mid)
        if over(t).any():
            lo = mid
            continue
        hi = mid
        c = float(sum(segment_cost(xy, types, int(t[r]), int(a[r]), int(b[r]))
                      for r in range(a.shape[0])))
        if c < best[0]:
            best = (c, a, b, t)
    return _segments(xy, types, best[1], best[2], best[3])


def _blocks(xy: np.ndarray, P: np.ndarray, types: TypeArrays, vtype: np.ndarray,
            bound: float, scratch: dict[int, tuple[np.ndarray, np.ndarray]],
            cnt: np.ndarray, keep: bool) -> tuple[bool, list[tuple[int, int, int, int]], float]:
    """Greedy blocks within ``bound``: (all covered, [(vehicle, a, b, type)], max block)."""
    m = xy.shape[0]
    cx = np.ascontiguousarray(xy[:, 0])
    cy = np.ascontiguousarray(xy[:, 1])
    i = 0
    out: list[tuple[int, int, int, int]] = []
    worst = 0.0
    for veh in range(vtype.shape[0]):
        if i >= m:
            break
        t = int(vtype[veh])
        per = int(types.per_vehicle[t])
        layers = per if per > 0 and (per + 1) * (m + 1) <= LAYER_CELLS else 0
        key = max(layers, 1)
        if key not in scratch:
            scratch[key] = (np.empty((key + 1, m + 1)), np.empty((key + 1, m + 1), np.int32))
        V, pred = scratch[key]
        j, r, cost = _k.block_dp(cx, cy, P, types.sx[t], types.sy[t], types.ex[t],
                                 types.ey[t], int(types.kind[t]), types.maxd[t],
                                 int(types.maxs[t]), i, bound, layers,
                                 per if layers == 0 else -1, V, pred, cnt, RANGE_TOL)
        if j <= i:
            continue
        worst = max(worst, float(cost))
        if keep:
            e = int(j)
            row = int(r) if layers >= 1 else 0
            while e > i:
                s = int(pred[row, e])
                out.append((veh, s, e, t))
                e = s
                if layers >= 1:
                    row -= 1
        i = int(j)
    return i >= m, out, worst


def split_min_max(xy: np.ndarray, types: TypeArrays, vtype: np.ndarray, *,
                  iters: int = 40) -> Segments:
    """The split of the sequence into consecutive blocks, one per physical vehicle (in
    order; a vehicle may get none), each split into its sorties, minimising the largest
    block cost (a vehicle's workload) over the given order.

    xy: float64 (m, 2) customers in sequence order; vtype: int32 (V,) the type of each
    physical vehicle. Raises InvalidInputError ("vehicles") when the vehicles cannot
    cover the sequence within their sortie caps whatever the bound.
    """
    xy = np.ascontiguousarray(xy, dtype=np.float64)
    m = xy.shape[0]
    if m == 0:
        z = np.zeros(0, np.int64)
        return Segments(z, z, np.zeros(0, np.int32), np.zeros(0, np.int32), np.zeros(0))
    P = prefix_lengths(xy)
    scratch: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    cnt = np.empty(m + 1, np.int32)
    ok, _, hi = _blocks(xy, P, types, vtype, np.inf, scratch, cnt, False)
    if not ok:
        raise InvalidInputError(
            "vehicles", f"the {vtype.shape[0]} vehicles cannot fly all {m} sites within "
            "their sorties and limits in the planned order")
    lo = 0.0
    for _ in range(iters):
        if hi - lo <= 1e-9 * max(hi, 1e-300):
            break
        mid = 0.5 * (lo + hi)
        ok, _, worst = _blocks(xy, P, types, vtype, mid, scratch, cnt, False)
        if ok:
            hi = worst
        else:
            lo = mid
    ok, blocks, _ = _blocks(xy, P, types, vtype, hi, scratch, cnt, True)
    assert ok
    blocks.sort(key=lambda q: (q[0], q[1]))
    a = np.array([q[1] for q in blocks], np.int64)
    b = np.array([q[2] for q in blocks], np.int64)
    t = np.array([q[3] for q in blocks], np.int32)
    v = np.array([q[0] for q in blocks], np.int32)
    return _segments(xy, types, a, b, t, v)
