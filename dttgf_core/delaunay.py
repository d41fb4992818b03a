"""Stage 2: the Delaunay graph of the distinct points, as a sparse :class:`EdgeSet`."""

from __future__ import annotations

import numpy as np
from scipy.spatial import Delaunay, QhullError

from dttgf_core.graph import EdgeSet


def delaunay_graph(unit: np.ndarray) -> EdgeSet:
    """Delaunay edges of distinct points.

    unit: float64 (n, 2), distinct points (see :func:`dttgf_core.instance.make_instance`).

    Degenerate inputs never raise: Qhull rejects fewer than 3 points and
    all-collinear sets ("initial simplex is flat"), and there the Delaunay graph
    is by definition the path through the points in order along the line, so
    that is what we return. Points that Qhull leaves out as "coplanar" (closer
    than its precision to another point) are joined to their nearest vertex,
    so every node has at least one edge and the graph stays connected.
    """
    n = unit.shape[0]
    if n < 2:
        return EdgeSet.from_pairs(n, np.zeros((0, 2), np.int64), unit)
    if n >= 3:
        try:
            tri = Delaunay(unit)
        except QhullError:
            tri = None
        if tri is not None:
            s = tri.simplices.astype(np.int64)
            pairs = np.concatenate([s[:, [0, 1]], s[:, [1, 2]], s[:, [2, 0]]])
            if tri.coplanar.size:
                pairs = np.concatenate([pairs, tri.coplanar[:, [0, 2]].astype(np.int64)])
            return EdgeSet.from_pairs(n, pairs, unit)
    # Collinear (or two points): order along the direction of largest spread.
    centred = unit - unit.mean(axis=0)
    direction = np.linalg.svd(centred, full_matrices=False)[2][0]
    order = np.argsort(centred @ direction, kind="stable")
    return EdgeSet.from_pairs(n, np.stack([order[:-1], order[1:]], axis=1), unit)
