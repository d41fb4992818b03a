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
        small = np.arange(n, dtype=np.int64)
        return small, tour_length(coords, small)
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


def edge_set_is_one_tour(n: int, edges) -> bool:
    """True iff the undirected edges (pairs) form one Hamiltonian cycle on n nodes."""
    adj: dict[int, list[int]] = {i: [] for i in range(n)}
    for a, b in edges:
        adj[int(a)].append(int(b))
        adj[int(b)].append(int(a))
    if any(len(v) != 2 for v in adj.values()):
        return False
    prev, cur, seen = -1, 0, 0
    while True:
        seen += 1
        nxt = adj[cur][0] if adj[cur][0] != prev else adj[cur][1]
        prev, cur = cur, nxt
        if cur == 0:
            return seen == n


def tour_edges(tour) -> set[frozenset[int]]:
    t = [int(v) for v in tour]
    return {frozenset((t[k], t[(k + 1) % len(t)])) for k in range(len(t))}


def alpha_naive(n: int, u, v, w) -> np.ndarray:
    """alpha of every edge of a connected graph: w minus the heaviest edge on the
    minimum-spanning-tree path between its ends, by Prim and a DFS per edge."""
    m = len(u)
    adj: dict[int, list[tuple[int, float]]] = {i: [] for i in range(n)}
    for e in range(m):
        adj[int(u[e])].append((int(v[e]), float(w[e])))
        adj[int(v[e])].append((int(u[e]), float(w[e])))
    in_tree = {0}
    tree: dict[int, list[tuple[int, float]]] = {i: [] for i in range(n)}
    while len(in_tree) < n:
        best: tuple[int, int, float] | None = None
        for a in in_tree:
            for b, wb in adj[a]:
                if b not in in_tree and (best is None or wb < best[2]):
                    best = (a, b, wb)
        assert best is not None, "the graph must be connected"
        a, b, wb = best
        tree[a].append((b, wb))
        tree[b].append((a, wb))
        in_tree.add(b)
    out = np.zeros(m)
    for e in range(m):
        src, dst = int(u[e]), int(v[e])
        stack = [(src, -1, -math.inf)]
        while stack:
            x, par, mx = stack.pop()
            if x == dst:
                out[e] = float(w[e]) - mx
                break
            stack.extend((y, x, max(mx, wy)) for y, wy in tree[x] if y != par)
    return out


def taus88_next(state: list[int]) -> int:
    """One step of L'Ecuyer's Tausworthe-88 on a list of three 32-bit ints (changed in
    place), written from the paper's recurrences with Python's unbounded ints."""
    m = 0xFFFFFFFF
    s1, s2, s3 = state
    b = (((s1 << 13) & m) ^ s1) >> 19
    s1 = (((s1 & 0xFFFFFFFE) << 12) & m) ^ b
    b = (((s2 << 2) & m) ^ s2) >> 25
    s2 = (((s2 & 0xFFFFFFF8) << 4) & m) ^ b
    b = (((s3 << 3) & m) ^ s3) >> 11
    s3 = (((s3 & 0xFFFFFFF0) << 17) & m) ^ b
    state[:] = [s1, s2, s3]
    return s1 ^ s2 ^ s3


def sample_tour_naive(coords, rows, start: int, state: list[int]) -> list[int]:
    """The sampling decoder, literally: ``rows[i]`` is a list of (neighbour, weight); from
    the current node draw an unvisited neighbour with weight > 0 with probability
    proportional to its weight (one Taus88 draw, u = x / 2^32, taken as the first whose
    running sum reaches u times the total), else go to the nearest unvisited node."""
    n = len(coords)
    visited = [False] * n
    tour = []
    cur = start
    for k in range(n):
        tour.append(cur)
        visited[cur] = True
        if k == n - 1:
            break
        total = 0.0
        for j, w in rows[cur]:
            if not visited[j]:
                total += w
        nxt = -1
        if total > 0.0:
            r = taus88_next(state) / 2**32 * total
            acc = 0.0
            for j, w in rows[cur]:
                if not visited[j] and w > 0.0:
                    acc += w
                    nxt = j
                    if acc >= r:
                        break
        if nxt < 0:
            left = [j for j in range(n) if not visited[j]]
            nxt = min(left, key=lambda j: _dist(coords, cur, j))
        cur = nxt
    return tour


def reverse_naive(tour, i: int, j: int) -> list[int]:
    """The tour with the cyclic position range i..j (inclusive, walking forward, possibly
    wrapping) read backwards in place."""
    t = [int(v) for v in tour]
    n = len(t)
    idx = [(i + q) % n for q in range((j - i) % n + 1)]
    vals = [t[p] for p in idx]
    for p, v in zip(idx, reversed(vals), strict=True):
        t[p] = v
    return t


def same_cycle(a, b) -> bool:
    """True iff tours a and b are the same cycle (up to rotation and direction)."""
    return tour_edges(a) == tour_edges(b)


# -- routing: splits of a customer sequence into routes ---------------------------------------
# A vehicle type here is a dict: start (x, y); end "start" (closed), (x, y) (fixed end) or
# None (open path); maxd (None: no range); maxs (None: no waypoint cap).


def route_cost(points, vtype) -> float:
    """Length of one route of ``vtype`` flying ``points`` (a list of (x, y)) in order."""
    sx, sy = vtype["start"]
    path = [(sx, sy), *[(float(x), float(y)) for x, y in points]]
    if vtype["end"] == "start":
        path.append((sx, sy))
    elif vtype["end"] is not None:
        path.append(tuple(vtype["end"]))
    return sum(math.hypot(path[k + 1][0] - path[k][0], path[k + 1][1] - path[k][1])
               for k in range(len(path) - 1))


def route_fits(points, vtype, tol: float = 1e-9) -> bool:
    if vtype["maxs"] is not None and len(points) > vtype["maxs"]:
        return False
    return vtype["maxd"] is None or route_cost(points, vtype) <= vtype["maxd"] * (1 + tol)


def split_naive(xy, vtypes) -> float:
    """The least total cost of cutting the sequence ``xy`` into consecutive routes, each
    flown by the best fitting type: O(m^2 x types) segments, each costed from scratch."""
    m = len(xy)
    best = [math.inf] * (m + 1)
    best[0] = 0.0
    for j in range(1, m + 1):
        for i in range(j):
            seg = [tuple(p) for p in xy[i:j]]
            for vt in vtypes:
                if route_fits(seg, vt):
                    best[j] = min(best[j], best[i] + route_cost(seg, vt))
    return best[m]


def soft_cost(points, vtype, lam: float) -> float:
    """A route's length plus ``lam`` per unit beyond its range (HGS's penalised cost)."""
    c = route_cost(points, vtype)
    if vtype["maxd"] is None:
        return c
    return c + lam * max(0.0, c - vtype["maxd"])


def split_soft_naive(xy, vtypes, lam: float, reach: float) -> float:
    """The least total soft cost of cutting ``xy`` into consecutive routes, a route of a
    type with a range at most ``reach`` x that range long, waypoint caps hard: every cut
    enumerated (2^(m-1) of them), each route costed from scratch."""
    m = len(xy)
    pts = [tuple(p) for p in xy]
    best = math.inf
    for mask in range(1 << max(m - 1, 0)):
        cuts = [0, *[k + 1 for k in range(m - 1) if mask >> k & 1], m]
        total = 0.0
        for a, b in itertools.pairwise(cuts):
            seg = pts[a:b]
            c = math.inf
            for vt in vtypes:
                if vt["maxs"] is not None and len(seg) > vt["maxs"]:
                    continue
                if vt["maxd"] is not None and \
                        route_cost(seg, vt) > vt["maxd"] * reach * (1 + 1e-12):
                    continue
                c = min(c, soft_cost(seg, vt, lam))
            total += c
        best = min(best, total)
    return best


def swap_star_naive(xy, route1, route2, vtype1, vtype2) -> float:
    """The least change of the summed length over every exchange of u (route1) and v
    (route2), each inserted at every place in the other route without the other (its
    own old place included), both routes within their limits after it (min_total,
    hard ranges); inf when no exchange fits. Each candidate costed from scratch."""
    pts = [tuple(p) for p in xy]
    base = route_cost([pts[c] for c in route1], vtype1) + \
        route_cost([pts[c] for c in route2], vtype2)

    def best_insert(rest, c, vtype) -> float:
        out = math.inf
        for k in range(len(rest) + 1):
            seq = [pts[x] for x in [*rest[:k], c, *rest[k:]]]
            if route_fits(seq, vtype):
                out = min(out, route_cost(seq, vtype))
        return out

    best = math.inf
    for i, u in enumerate(route1):
        for j, v in enumerate(route2):
            c1 = best_insert([*route1[:i], *route1[i + 1:]], v, vtype1)
            c2 = best_insert([*route2[:j], *route2[j + 1:]], u, vtype2)
            best = min(best, c1 + c2 - base)
    return best


def order_crossover_naive(p1, p2, i: int, j: int) -> list[int]:
    """OX as textbooks give it: keep p1[i:j]; walk p2 cyclically from j, writing each
    customer not yet in the child at the next free position from j, cyclically."""
    m = len(p1)
    child: list[int | None] = [None] * m
    for k in range(i, j):
        child[k] = int(p1[k])
    used = {int(x) for x in p1[i:j]}
    pos = j % m if m else 0
    for k in range(m):
        x = int(p2[(j + k) % m])
        if x in used:
            continue
        while child[pos] is not None:
            pos = (pos + 1) % m
        child[pos] = x
        used.add(x)
    return [int(c) for c in child if c is not None]


def broken_pairs_naive(routes_a, routes_b, m: int) -> float:
    """The share of customers whose successor in plan a (the route's end counts as -1)
    is neither their successor nor their predecessor in plan b, or that start a route
    in a and are inside a route in b; plans are lists of customer lists."""
    def links(routes):
        pred, succ = {}, {}
        for q in routes:
            for k, c in enumerate(q):
                pred[int(c)] = int(q[k - 1]) if k > 0 else -1
                succ[int(c)] = int(q[k + 1]) if k + 1 < len(q) else -1
        return pred, succ

    pa, sa = links(routes_a)
    pb, sb = links(routes_b)
    broken = 0
    for c in range(m):
        if (sa[c] != sb[c] and sa[c] != pb[c]) or (pa[c] == -1 and -1 not in (pb[c], sb[c])):
            broken += 1
    return broken / m if m else 0.0


def block_cost_naive(points, vtype, cap) -> float:
    """The least cost of flying ``points`` in order as at most ``cap`` (None: any number)
    consecutive routes of ``vtype``; 0 for no points, inf when impossible."""
    m = len(points)
    if m == 0:
        return 0.0
    layers = m if cap is None else min(cap, m)
    # f[r][j]: the first j points in exactly r routes.
    f = [[math.inf] * (m + 1) for _ in range(layers + 1)]
    f[0][0] = 0.0
    for r in range(1, layers + 1):
        for j in range(1, m + 1):
            for i in range(j):
                seg = [tuple(p) for p in points[i:j]]
                if f[r - 1][i] < math.inf and route_fits(seg, vtype):
                    f[r][j] = min(f[r][j], f[r - 1][i] + route_cost(seg, vtype))
    return min(f[r][m] for r in range(layers + 1))


def min_max_naive(xy, vehicles) -> float:
    """The least largest vehicle workload over every cut of the sequence into consecutive
    blocks, one per vehicle in order (possibly empty); ``vehicles`` is a list of
    (vtype, sortie cap or None)."""
    m = len(xy)
    pts = [tuple(p) for p in xy]
    best = math.inf

    def rec(v: int, i: int, worst: float) -> None:
        nonlocal best
        if worst >= best:
            return
        if i == m:
            best = worst
            return
        if v == len(vehicles):
            return
        vt, cap = vehicles[v]
        for j in range(i, m + 1):
            c = block_cost_naive(pts[i:j], vt, cap)
            if c < math.inf:
                rec(v + 1, j, max(worst, c))

    rec(0, 0, 0.0)
    return best

def path_length(coords, order) -> float:
    """Length of the open path through ``order`` (no return to its first node)."""
    t = [int(v) for v in order]
    return sum(_dist(coords, t[k], t[k + 1]) for k in range(len(t) - 1))


def brute_force_route(coords, start: int, end: int | None = None,
                      closed: bool = False) -> tuple[list[int], float]:
    """Shortest route over every row of ``coords`` (n <= 9) from ``start``, by enumerating
    the orders of the other rows: a closed tour when ``closed``, else a path that ends at
    ``end`` (None: anywhere). Returns (order, length)."""
    n = len(coords)
    if n > 9:
        raise ValueError(f"brute force is for n <= 9, got {n}")
    fixed = end is not None and not closed
    inner = [v for v in range(n) if v != start and not (fixed and v == end)]
    tail: list[int] = [end] if fixed and end is not None else []
    best: list[int] = []
    best_len = math.inf
    for rest in itertools.permutations(inner):
        order = [start, *rest, *tail]
        length = tour_length(coords, order) if closed else path_length(coords, order)
        if length < best_len:
            best_len = length
            best = order
    return best, best_len


# -- partitioned search: a cell's sub-problem -------------------------------------------------


def cell_subproblem_naive(tour, cell, fixed=None) -> tuple[list[int], set[frozenset[int]],
                                                           set[int]]:
    """A cell's sub-problem by walking the tour once: (its nodes in tour order, from any
    piece start; the fixed pairs; the exits). Pieces are maximal runs of consecutive cell
    nodes; one-node pieces are dropped; consecutive kept nodes that are not neighbours in
    the tour are a fixed pair, the first of them (in tour direction) an exit. ``fixed``: a
    pair of tour neighbours whose edge is not the cell's to change (it ends a piece)."""
    t = [int(v) for v in tour]
    n = len(t)
    inside = {int(v) for v in cell}
    cut = frozenset(fixed) if fixed is not None else None

    def joined(a, b):
        return a in inside and b in inside and frozenset((a, b)) != cut

    if all(joined(t[i - 1], t[i]) for i in range(n)):
        return t, set(), set()
    starts = [i for i in range(n) if t[i] in inside and not joined(t[i - 1], t[i])]
    pieces = []
    for s in starts:
        run = [t[s]]
        i = s + 1
        while joined(t[(i - 1) % n], t[i % n]):
            run.append(t[i % n])
            i += 1
        pieces.append(run)
    kept = [v for run in pieces if len(run) > 1 for v in run]
    pairs: set[frozenset[int]] = set()
    exits: set[int] = set()
    where = {v: i for i, v in enumerate(t)}
    for i, a in enumerate(kept):
        b = kept[(i + 1) % len(kept)]
        if (where[b] - where[a]) % n != 1 or frozenset((a, b)) == cut:
            pairs.add(frozenset((a, b)))
            exits.add(a)
    return kept, pairs, exits


def partition_crossover_naive(coords, a, b, max_tests: int = 64
                              ) -> tuple[float, int, int, set[frozenset[int]]]:
    """Partition crossover of tours a and b by edge sets (docs/decisions.md §31).

    Components: the connected parts of the edges in exactly one tour; a path of shared edges
    whose two ends attach to the same component joins it. The components in which b's edges
    are shorter are taken from b, best gain first (ties by number), when both tours visit
    the component as one run of consecutive nodes, or else (at most ``max_tests`` of them)
    when the child with it is still one cycle.
    Returns (gain over a, components, taken, the child's edge set).
    """
    n = len(a)
    ea, eb = tour_edges(a), tour_edges(b)
    shared = ea & eb
    comp: dict[int, int] = {}
    adj: dict[int, list[int]] = {}
    for e in ea ^ eb:
        x, y = tuple(e)
        adj.setdefault(x, []).append(y)
        adj.setdefault(y, []).append(x)
    m = 0
    for start in sorted(adj):
        if start in comp:
            continue
        stack = [start]
        comp[start] = m
        while stack:
            x = stack.pop()
            for y in adj[x]:
                if y not in comp:
                    comp[y] = m
                    stack.append(y)
        m += 1
    # Maximal paths of nodes whose every edge is shared, with the labelled nodes they reach.
    sadj: dict[int, list[int]] = {}
    for e in shared:
        x, y = tuple(e)
        sadj.setdefault(x, []).append(y)
        sadj.setdefault(y, []).append(x)
    seen: set[int] = set()
    for start in range(n):
        if start in comp or start in seen or m == 0:
            continue
        path, ends, stack = [], [], [start]
        seen.add(start)
        while stack:
            x = stack.pop()
            path.append(x)
            for y in sadj[x]:
                if y in comp:
                    ends.append(comp[y])
                elif y not in seen:
                    seen.add(y)
                    stack.append(y)
        if len(ends) == 2 and ends[0] == ends[1]:
            for x in path:
                comp[x] = ends[0]

    def runs(t, c):
        t = [int(v) for v in t]
        return sum(1 for k in range(n) if comp.get(t[k]) == c and comp.get(t[k - 1]) != c)

    def inner(edges, c):
        return [e for e in edges if all(comp.get(x) == c for x in e)]

    def length(edges):
        return sum(_dist(coords, *tuple(e)) for e in edges)

    child = set(ea)
    gain, taken, tested = 0.0, 0, 0
    cands = []
    for c in range(m):
        members = sum(1 for v in comp.values() if v == c)
        ia, ib = inner(ea, c), inner(eb, c)
        if members < n and length(ib) < length(ia) - _EPS:
            cands.append((-(length(ia) - length(ib)), c, ia, ib))
    for neg, c, ia, ib in sorted(cands, key=lambda x: (x[0], x[1])):
        trial = (child - set(ia)) | set(ib)
        if runs(a, c) != 1 or runs(b, c) != 1:
            if tested >= max_tests:
                continue
            tested += 1
            if not edge_set_is_one_tour(n, [tuple(e) for e in trial]):
                continue
        child = trial
        gain -= neg
        taken += 1
    return gain, m, taken, child


def petal_order_naive(xy, sx: float, sy: float, petals: float, offset: float) -> list[int]:
    """routing.population.petal_order by sorting lists: by (angle from offset, distance),
    chunks of round(m / (2 petals)) (at least 1), each by distance, every other one
    reversed."""
    m = len(xy)
    ang = [float(np.mod(np.arctan2(xy[i][1] - sy, xy[i][0] - sx) - offset, 2 * np.pi))
           for i in range(m)]
    rad = [float(np.hypot(xy[i][0] - sx, xy[i][1] - sy)) for i in range(m)]
    by_angle = sorted(range(m), key=lambda i: (ang[i], rad[i]))
    size = max(1, round(m / (2.0 * petals)))
    out: list[int] = []
    for k in range(0, m, size):
        blk = sorted(by_angle[k:k + size], key=lambda i: rad[i])
        out += blk if (k // size) % 2 == 0 else blk[::-1]
    return out
