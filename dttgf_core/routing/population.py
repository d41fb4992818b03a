"""The population of the routing stage's genetic search (docs/decisions.md §27).

Route-first in the style of Vidal's hybrid genetic search (HGS, Vidal et al. 2012, and
Vidal 2022 for CVRP): an individual is a plan, its *chromosome* the giant tour read off
its routes; a child is the order crossover (OX) of two parents' chromosomes, split
exactly and improved by the local search; survivors are chosen by a biased fitness that
ranks both cost and the contribution to diversity, measured by the broken-pairs distance.

Everything here is O(m) per individual (or O(m) per pair of individuals): arrays of
successors and predecessors, never m x m. Customers are local indices 0..m-1.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


def order_crossover(p1: np.ndarray, p2: np.ndarray, i: int, j: int) -> np.ndarray:
    """OX: the child keeps ``p1[i:j]`` in place and fills the other positions, from j
    onwards cyclically, with the customers missing so far in the order they appear in
    ``p2`` read cyclically from j.

    p1, p2: int64 (m,), permutations of 0..m-1; 0 <= i < j <= m. Returns int64 (m,).
    """
    m = p1.shape[0]
    child = np.empty(m, dtype=np.int64)
    child[i:j] = p1[i:j]
    kept = np.zeros(m, dtype=bool)
    kept[p1[i:j]] = True
    rest = np.roll(p2, -(j % m)) if m > 0 else p2
    rest = rest[~kept[rest]]
    slots = np.concatenate([np.arange(j, m), np.arange(0, i)])
    child[slots] = rest
    return child


def petal_order(xy: np.ndarray, sx: float, sy: float, petals: float,
                offset: float) -> np.ndarray:
    """A giant tour of petals around the start: the customers by angle around (sx, sy)
    from ``offset`` (radians), cut into ``2 x petals`` sectors of equal count (at least
    one customer each), each read by distance to the start, outwards in the even
    sectors and inwards in the odd ones (docs/decisions.md §36).

    Under a tight range the split's natural route is then one petal: out along one
    sector and back along the next (the sweep of Gillett and Miller 1974, with the
    petals of Ryan, Hjorring and Glover 1993). A TSP tour follows the boundary of the
    region instead, and its pieces near the boundary spend most of their range on the
    way out and back, so its split needs more routes there.

    xy: float64 (m, 2); petals > 0. Returns int64 (m,), a permutation of 0..m-1.
    """
    m = xy.shape[0]
    dx = xy[:, 0] - sx
    dy = xy[:, 1] - sy
    ang = np.mod(np.arctan2(dy, dx) - offset, 2.0 * np.pi)
    rad = np.hypot(dx, dy)
    by_angle = np.lexsort((rad, ang))
    size = max(1, round(m / (2.0 * petals)))
    out = np.empty(m, dtype=np.int64)
    for k, lo in enumerate(range(0, m, size)):
        blk = by_angle[lo:lo + size]
        blk = blk[np.argsort(rad[blk], kind="stable")]
        out[lo:lo + blk.shape[0]] = blk if k % 2 == 0 else blk[::-1]
    return out


def neighbours_of(routes: list[np.ndarray], m: int) -> tuple[np.ndarray, np.ndarray]:
    """(pred, succ) int64 (m,): each customer's neighbours in its route, -1 for the
    route's start or end."""
    pred = np.full(m, -1, dtype=np.int64)
    succ = np.full(m, -1, dtype=np.int64)
    for q in routes:
        if q.shape[0] > 1:
            succ[q[:-1]] = q[1:]
            pred[q[1:]] = q[:-1]
    return pred, succ


def broken_pairs(pa: np.ndarray, sa: np.ndarray, pb: np.ndarray, sb: np.ndarray) -> float:
    """The broken-pairs distance of two plans given as (pred, succ) arrays: the share of
    customers whose successor in a is neither its successor nor its predecessor in b, or
    whose route start in a (no predecessor) is not a route end in b (Vidal 2012). 0 for
    the same plan, symmetric for routes read in either direction."""
    m = pa.shape[0]
    if m == 0:
        return 0.0
    broken = (sa != sb) & (sa != pb)
    broken |= (pa == -1) & (pb != -1) & (sb != -1)
    return float(broken.sum()) / m


@dataclass
class Individual:
    """One plan of the population: ``routes`` (int64 arrays of local customers, none
    empty), its vehicle types and vehicles (int32 (R,)), its split costs, its ``key``
    (the objective, then the total) and its chromosome (int64 (m,))."""

    routes: list[np.ndarray]
    rtype: np.ndarray
    vehicle: np.ndarray
    cost: np.ndarray
    key: tuple[float, float]
    chromosome: np.ndarray
    pred: np.ndarray = field(init=False)
    succ: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.pred, self.succ = neighbours_of(self.routes, self.chromosome.shape[0])


class Population:
    """Individuals and their pairwise broken-pairs distances (P x P for P <= mu + lambda,
    a few dozen), with HGS's biased fitness and survivor selection.

    ``n_close``: how many nearest individuals a diversity contribution averages over;
    ``n_elite``: the individuals whose fitness weighs cost alone (the weight of the
    diversity rank is 1 - n_elite / P).
    """

    def __init__(self, n_close: int, n_elite: int) -> None:
        self.members: list[Individual] = []
        self.dist = np.zeros((0, 0))
        self.n_close = n_close
        self.n_elite = n_elite

    def __len__(self) -> int:
        return len(self.members)

    def add(self, ind: Individual) -> None:
        d = np.array([broken_pairs(ind.pred, ind.succ, o.pred, o.succ)
                      for o in self.members])
        P = len(self.members)
        new = np.zeros((P + 1, P + 1))
        new[:P, :P] = self.dist
        new[P, :P] = d
        new[:P, P] = d
        self.dist = new
        self.members.append(ind)

    def remove(self, i: int) -> None:
        del self.members[i]
        self.dist = np.delete(np.delete(self.dist, i, axis=0), i, axis=1)

    def best(self) -> Individual:
        return min(self.members, key=lambda x: x.key)

    def biased_fitness(self) -> np.ndarray:
        """float64 (P,): cost rank / (P - 1) + (1 - n_elite / P) x diversity rank /
        (P - 1), ranks from 0 (best: cheapest, most distant from its ``n_close`` nearest)."""
        P = len(self.members)
        if P <= 1:
            return np.zeros(P)
        keys = [x.key for x in self.members]
        cost_rank = np.empty(P)
        cost_rank[sorted(range(P), key=lambda i: keys[i])] = np.arange(P)
        d = self.dist.copy()
        np.fill_diagonal(d, np.inf)
        close = min(self.n_close, P - 1)
        contrib = np.sort(d, axis=1)[:, :close].mean(axis=1)
        div_rank = np.empty(P)
        # Stable, so ties keep the cost order's tie-break deterministic.
        div_rank[np.argsort(-contrib, kind="stable")] = np.arange(P)
        w = 1.0 - min(self.n_elite, P) / P
        return (cost_rank + w * div_rank) / (P - 1)

    def select_survivors(self, size: int) -> None:
        """Drop individuals until ``size`` remain: a clone (distance 0 to another) first,
        else the worst biased fitness; the best individual is never dropped."""
        while len(self.members) > size:
            fit = self.biased_fitness()
            best = min(range(len(self.members)), key=lambda i: self.members[i].key)
            d = self.dist.copy()
            np.fill_diagonal(d, np.inf)
            clone = d.min(axis=1) <= 0.0
            clone[best] = False
            fit[best] = -np.inf
            cand = np.flatnonzero(clone) if clone.any() else np.arange(len(self.members))
            self.remove(int(cand[np.argmax(fit[cand])]))

    def tournament(self, rng: np.random.Generator) -> Individual:
        """Binary tournament on the biased fitness."""
        fit = self.biased_fitness()
        P = len(self.members)
        a, b = int(rng.integers(0, P)), int(rng.integers(0, P))
        return self.members[a if fit[a] <= fit[b] else b]
