"""Instances, range limits and the one plan checker of the fleet benchmarks.

Pure numpy (no dttgf, no anchor), so that every solver's answer -- ours and the
anchors' -- goes through the same :func:`check_routes`.

- :func:`uniform` and :func:`clustered` draw deterministic instances in the unit square
  from a seed. ``clustered`` is TSPLIB/DIMACS-like: ``max(3, n // 100)`` Gaussian
  clusters with uniform random centres, Dirichlet(1) random sizes (each >= 1) and random
  spreads, rescaled into the unit square.
- :func:`central_site` is the depot: the site nearest the centre of the bounding box.
- :func:`limit_for_routes` turns a target route count into a range limit: the smallest
  limit at which a greedy split of a Hilbert-curve tour needs at most that many routes,
  never below ``floor_factor`` times twice the largest depot distance (below twice that
  distance some site cannot be reached and back). The greedy split of a fixed order is
  itself a feasible plan, so its route count is also an upper bound on the vehicles a
  solver needs (:func:`greedy_split_count`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# The library's curve order (re-exported: the benchmark's limits follow the same curve).
from dttgf_core.routing.fleet import hilbert_order

DISTS: tuple[str, ...] = ("uniform", "clustered")
# Relative slack of the range check: float round-off of a sum of arc lengths only.
LIMIT_RTOL = 1e-9


def uniform(n: int, seed: int) -> np.ndarray:
    """float64 (n, 2): n uniform points in the unit square."""
    return np.random.default_rng(seed).random((n, 2))


def clustered(n: int, seed: int) -> np.ndarray:
    """float64 (n, 2): Gaussian clusters with random centres, sizes and spreads, rescaled
    into the unit square (min-max over both axes by one factor, so shapes are kept)."""
    rng = np.random.default_rng(seed)
    k = max(3, n // 100)
    centres = rng.random((k, 2))
    weights = rng.dirichlet(np.ones(k))
    sizes = 1 + rng.multinomial(n - k, weights)
    sd = rng.uniform(0.5, 1.5, size=k) * 0.25 / np.sqrt(k)
    label = np.repeat(np.arange(k), sizes)
    pts = centres[label] + rng.standard_normal((n, 2)) * sd[label, None]
    pts -= pts.min(axis=0)
    return pts / pts.max()


def make_instance(dist: str, n: int, seed: int) -> np.ndarray:
    if dist == "uniform":
        return uniform(n, seed)
    if dist == "clustered":
        return clustered(n, seed)
    raise ValueError(f"unknown distribution {dist!r} (one of {', '.join(DISTS)})")


def central_site(coords: np.ndarray) -> int:
    """The row nearest the centre of the bounding box."""
    mid = (coords.min(axis=0) + coords.max(axis=0)) / 2.0
    return int(np.argmin(((coords - mid) ** 2).sum(axis=1)))


def nearest_site(coords: np.ndarray, point: tuple[float, float]) -> int:
    return int(np.argmin(((coords - np.asarray(point)) ** 2).sum(axis=1)))


def greedy_split_count(coords: np.ndarray, order: np.ndarray, depot: int, limit: float) -> int:
    """Routes of the greedy split of the waypoint sequence ``order`` (depot left out):
    each route takes the next sites while it can still fly back within ``limit``.
    Raises ValueError when some site is farther than ``limit / 2`` from the depot."""
    seq = order[order != depot]
    if seq.size == 0:
        return 0
    p = coords[seq]
    home = np.hypot(*(p - coords[depot]).T).tolist()
    if 2.0 * max(home) > limit:
        raise ValueError("a site is out of reach of the depot and back")
    step = np.hypot(*np.diff(p, axis=0).T).tolist()
    routes, cur = 1, home[0]
    for j in range(1, len(home)):
        nxt = cur + step[j - 1]
        if nxt + home[j] <= limit:
            cur = nxt
        else:
            routes += 1
            cur = home[j]
    return routes


def max_depot_distance(coords: np.ndarray, depot: int) -> float:
    return float(np.hypot(*(coords - coords[depot]).T).max())


@dataclass(frozen=True)
class Limit:
    """A range limit chosen for a target route count."""

    target: int
    limit: float
    factor: float  # limit / (2 * largest depot distance)
    greedy_routes: int  # routes of the greedy Hilbert split at this limit
    at_floor: bool  # the target needed a limit below the floor


def limit_for_routes(coords: np.ndarray, depot: int, target: int, *,
                     floor_factor: float = 1.02, iters: int = 40) -> Limit:
    """The smallest limit (to ~1e-6 relative) at which the greedy split of the Hilbert
    tour needs at most ``target`` routes, but at least ``floor_factor * 2 * dmax``."""
    order = hilbert_order(coords)
    reach = 2.0 * max_depot_distance(coords, depot)
    lo = floor_factor * reach
    if greedy_split_count(coords, order, depot, lo) <= target:
        return Limit(target, lo, floor_factor, greedy_split_count(coords, order, depot, lo),
                     at_floor=True)
    hi = lo
    while greedy_split_count(coords, order, depot, hi) > target:
        hi *= 2.0
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if greedy_split_count(coords, order, depot, mid) <= target:
            hi = mid
        else:
            lo = mid
        if hi - lo <= 1e-7 * hi:
            break
    return Limit(target, hi, hi / reach, greedy_split_count(coords, order, depot, hi),
                 at_floor=False)


def route_length(coords: np.ndarray, start: int, waypoints: list[int] | np.ndarray,
                 end: int) -> float:
    """start -> waypoints -> end, in float (end = start for a closed route)."""
    seq = np.concatenate([[start], np.asarray(waypoints, dtype=np.int64), [end]])
    p = coords[seq]
    return float(np.hypot(*np.diff(p, axis=0).T).sum())


@dataclass
class Check:
    """The checker's verdict on one plan; lengths recomputed in float from the sites."""

    ok: bool
    errors: list[str] = field(default_factory=list)
    lengths: list[float] = field(default_factory=list)

    @property
    def total(self) -> float:
        return float(sum(self.lengths))

    @property
    def longest(self) -> float:
        return float(max(self.lengths, default=0.0))

    @property
    def n_routes(self) -> int:
        return len(self.lengths)


def check_routes(coords: np.ndarray, routes: list[list[int]], *, start: int,
                 end: int | None = None, max_distance: float | None = None,
                 max_routes: int | None = None, max_sites: int | None = None) -> Check:
    """Check a plan: every site other than ``start`` and ``end`` in exactly one route, no
    depot as a waypoint, each route's float length within ``max_distance``, at most
    ``max_routes`` routes and at most ``max_sites`` waypoints a route. ``routes`` hold
    waypoints only; each route flies ``start -> waypoints -> end`` (``end`` None: back to
    ``start``). Empty closed routes are dropped; an empty open route is the flight from
    start to end."""
    n = coords.shape[0]
    stop = start if end is None else end
    depots = {start, stop}
    errors: list[str] = []
    seen = np.zeros(n, dtype=np.int64)
    lengths: list[float] = []
    for k, r in enumerate(routes):
        w = np.asarray(r, dtype=np.int64)
        if w.size == 0 and end is None:
            continue
        if w.size and (w.min() < 0 or w.max() >= n):
            errors.append(f"route {k}: a site outside 0..{n - 1}")
            continue
        if max_sites is not None and w.size > max_sites:
            errors.append(f"route {k}: {w.size} waypoints > max_sites {max_sites}")
        if any(int(s) in depots for s in w):
            errors.append(f"route {k}: a depot as a waypoint")
        np.add.at(seen, w, 1)
        length = route_length(coords, start, w, stop)
        if max_distance is not None and length > max_distance * (1.0 + LIMIT_RTOL):
            errors.append(f"route {k}: length {length:.9g} > limit {max_distance:.9g}")
        lengths.append(length)
    for d in depots:
        seen[d] = 1 if seen[d] == 0 else seen[d] + 1
    missing = np.flatnonzero(seen == 0)
    twice = np.flatnonzero(seen > 1)
    if missing.size:
        errors.append(f"{missing.size} sites not visited (e.g. {missing[:5].tolist()})")
    if twice.size:
        errors.append(f"{twice.size} sites visited twice (e.g. {twice[:5].tolist()})")
    if max_routes is not None and len(lengths) > max_routes:
        errors.append(f"{len(lengths)} routes > {max_routes}")
    return Check(ok=not errors, errors=errors, lengths=lengths)


def ceil_distance_matrix(coords: np.ndarray, scale: float, *,
                         dtype: type = np.int64, block: int = 1024) -> np.ndarray:
    """int (n, n): Euclidean distances x ``scale``, rounded up (so that an integer route
    within an integer limit ``floor(limit * scale)`` is within the limit in float)."""
    n = coords.shape[0]
    out: np.ndarray = np.empty((n, n), dtype=dtype)
    for i in range(0, n, block):
        blk = coords[i:i + block, None, :] - coords[None, :, :]
        out[i:i + block] = np.ceil(np.sqrt((blk * blk).sum(-1)) * scale)
    return out
