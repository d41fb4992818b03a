"""Per-route optimisation: ``optimise_route`` (closed tours, open paths, fixed ends).

PLACEHOLDER of the routing branch: a plain 2-opt over k-nearest candidate lists on the
route as a path (a closed route is the path back to a copy of its start), so that the
routing stage and its tests run before the paths branch (which owns this module and
replaces this file) is merged. It follows the contract: sites[0] never moves, a fixed
end stays last, the result is never longer than the input order.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from dttgf_core.callbacks import SearchContext
from dttgf_core.graph import knn_lists

_K = 8
_EPS = 1e-12


@nb.njit(cache=True)
def _hyp(X: np.ndarray, Y: np.ndarray, a: int, b: int) -> float:
    dx = X[a] - X[b]
    dy = Y[a] - Y[b]
    return np.sqrt(dx * dx + dy * dy)


@nb.njit(cache=True)
def _path_two_opt(X: np.ndarray, Y: np.ndarray, p: np.ndarray, neigh: np.ndarray,
                  fixed_end: bool, max_moves: int, eps: float) -> int:
    """2-opt on the path p (int64 (L,), node ids 0..L-1 into X, Y); p[0] stays first,
    and p[L-1] stays last when fixed_end. Returns the moves made (<= max_moves)."""
    L = p.shape[0]
    pos = np.empty(L, dtype=np.int64)
    for i in range(L):
        pos[p[i]] = i
    moves = 0
    improved = True
    while improved and moves < max_moves:
        improved = False
        for i in range(L - 1):
            a = p[i]
            b = p[i + 1]
            dab = _hyp(X, Y, a, b)
            for kk in range(neigh.shape[1]):
                c = neigh[a, kk]
                j = pos[c]
                lo = -1
                hi = -1
                if j > i + 1:
                    if j + 1 < L:
                        d = p[j + 1]
                        g = dab + _hyp(X, Y, c, d) - _hyp(X, Y, a, c) - _hyp(X, Y, b, d)
                    elif not fixed_end:
                        g = dab - _hyp(X, Y, a, c)
                    else:
                        continue
                    if g > eps:
                        lo = i + 1
                        hi = j
                elif j < i and j + 1 < i + 1:
                    cn = p[j + 1]
                    if cn == a:
                        continue
                    g = _hyp(X, Y, c, cn) + dab - _hyp(X, Y, c, a) - _hyp(X, Y, cn, b)
                    if g > eps:
                        lo = j + 1
                        hi = i
                if lo >= 0:
                    while lo < hi:
                        x = p[lo]
                        p[lo] = p[hi]
                        p[hi] = x
                        pos[p[lo]] = lo
                        pos[p[hi]] = hi
                        lo += 1
                        hi -= 1
                    moves += 1
                    improved = True
                    break
            if moves >= max_moves:
                break
    return moves


def _length(pts: np.ndarray, closed: bool) -> float:
    if pts.shape[0] < 2:
        return 0.0
    q = np.vstack([pts, pts[:1]]) if closed else pts
    return float(np.hypot(*np.diff(q, axis=0).T).sum())


def optimise_route(coords: np.ndarray, sites: np.ndarray, *, closed: bool, fixed_end: bool,
                   ctx: SearchContext) -> np.ndarray:
    """The route ``sites`` reordered to be shorter (see the module docstring).

    coords: float64 (n, 2); sites: int32 (m,), distinct rows in flying order, sites[0]
    the start. Returns int32 (m,).
    """
    sites = np.ascontiguousarray(sites, dtype=np.int32)
    m = sites.shape[0]
    if m <= 2 or (m == 3 and (fixed_end or closed)):
        return sites.copy()
    pts = np.ascontiguousarray(coords[sites], dtype=np.float64)
    if closed:
        pts_path = np.vstack([pts, pts[:1]])
        fixed = True
    else:
        pts_path = pts
        fixed = fixed_end
    L = pts_path.shape[0]
    neigh = knn_lists(pts_path, _K)
    p = np.arange(L, dtype=np.int64)
    X = np.ascontiguousarray(pts_path[:, 0])
    Y = np.ascontiguousarray(pts_path[:, 1])
    chunk = max(100, 1_000_000 // L)
    while True:
        moves = _path_two_opt(X, Y, p, neigh, fixed, chunk, _EPS)
        if moves < chunk or ctx.should_stop() or ctx.work_s is not None:
            break
    order = p[:m] if closed else p
    out = sites[order]
    if _length(coords[out], closed) > _length(pts, closed):
        return sites.copy()
    return out.astype(np.int32)
