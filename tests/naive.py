"""Slow, obviously-correct reference implementations for tests (plain Python / numpy)."""

from __future__ import annotations

import itertools
import math

import numpy as np

_EPS = 1e-12


def _dist(coords: np.ndarray, a: int, b: int) -> float:
    return math.hypot(
        float(coords[a][0]) - float(coords[b][0]), float(coords[a][1]) - float(coords[b][1])
    )


def tour_length(coords, tour) -> float:
    """Length of the closed tour (last node back to the first); coords (n, 2), tour (n,)."""
    t = [int(v) for v in tour]
    return sum(_dist(coords, t[k], t[(k + 1) % len(t)]) for k in range(len(t))) if t else 0.0


def brute_force_tour(coords) -> tuple[np.ndarray, float]:
    """Exact optimum by enumerating permutations with node 0 fixed first (n <= 9)."""
    n = len(coords)
    if n > 9:
        raise ValueError(f"brute force is for n <= 9, got {n}")
    if n <= 3:
        t = np.arange(n, dtype=np.int64)
        return t, tour_length(coords, t)
    best_tour: tuple[int, ...] = ()
    best = math.inf
    for rest in itertools.permutations(range(1, n)):
        if rest[0] > rest[-1]:
            continue  # the mirror image of a tour already tried
        t = (0, *rest)
        length = tour_length(coords, t)
        if length < best:
            best = length
            best_tour = t
    return np.array(best_tour, dtype=np.int64), best


def two_opt_naive(coords, tour) -> np.ndarray:
    """First-improvement 2-opt over all O(n^2) edge pairs until no move gains more than 1e-12."""
    t = [int(v) for v in tour]
    n = len(t)
    improved = True
    while improved:
        improved = False
        for i in range(n - 1):
            for j in range(i + 2, n):
                a, b = t[i], t[i + 1]
                c, d = t[j], t[(j + 1) % n]
                if a == d:
                    continue
                gain = (
                    _dist(coords, a, b)
                    + _dist(coords, c, d)
                    - _dist(coords, a, c)
                    - _dist(coords, b, d)
                )
                if gain > _EPS:
                    t[i + 1 : j + 1] = t[i + 1 : j + 1][::-1]
                    improved = True
    return np.array(t, dtype=np.int64)


def is_permutation(tour, n: int) -> bool:
    """True iff tour is a 1-D sequence holding each of 0..n-1 exactly once."""
    arr = np.asarray(tour)
    if arr.ndim != 1 or arr.shape[0] != n:
        return False
    if n == 0:
        return True
    if not np.issubdtype(arr.dtype, np.integer):
        return False
    return bool(np.array_equal(np.sort(arr), np.arange(n)))
