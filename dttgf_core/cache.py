"""Caches of stage outputs that :func:`dttgf_core.solve` looks up and fills.

Two outputs are worth keeping between calls on the same points: the Delaunay
graph (stage 2) and the merged heatmap before the warm-up (stages 3-5, the
expensive part). ``solve(..., cache=...)`` asks a :class:`StageCache` for them
under content digests that the core computes itself, so every caller (the
service's Redis cache, a notebook's :class:`MemoryCache`) keys them the same
way and no caller needs to rebuild the instance to find its key:

- :func:`graph_digest`: sha256 of the distinct points on the unit square.
- :func:`heatmap_digest`: sha256 of those points, the sub-solver's name, its
  resolved params and version (a learned solver's version names its weights
  file), and the sampling params.

The seed is not part of the heatmap digest: a seeded one-stage sub-solver's
heatmap is replayed for every seed, trading seed-exact reproducibility of
such solvers for speed (``softdist`` and the two-stage solvers are
deterministic anyway). Only complete heatmaps are stored; one cut short by a
deadline or a cancel is not.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import threading
from collections import OrderedDict
from typing import Any, Protocol, runtime_checkable

import numpy as np

from dttgf_core.graph import EdgeSet, Heatmap


@runtime_checkable
class StageCache(Protocol):
    """Where :func:`dttgf_core.solve` gets and puts stage outputs.

    ``unit`` is the float64 (n, 2) array of distinct unit-square points the
    key was computed from: a cache that stores only edge lists rebuilds the
    edge set (lengths, neighbour order) on it. A get that fails must return
    None and a put that fails must do nothing: a cache never fails a solve.
    """

    def get_graph(self, key: str, unit: np.ndarray) -> EdgeSet | None: ...

    def put_graph(self, key: str, graph: EdgeSet) -> None: ...

    def get_heatmap(self, key: str, unit: np.ndarray) -> Heatmap | None: ...

    def put_heatmap(self, key: str, heatmap: Heatmap) -> None: ...


def _sha256(*parts: bytes) -> str:
    h = hashlib.sha256()
    for p in parts:
        # Length-prefixed so that no two part lists hash alike by concatenation.
        h.update(len(p).to_bytes(8, "little"))
        h.update(p)
    return h.hexdigest()


def _coords_bytes(unit: np.ndarray) -> bytes:
    return np.ascontiguousarray(unit, "<f8").tobytes()


def graph_digest(unit: np.ndarray) -> str:
    """Hex sha256 of float64 (n, 2) unit-square points: the Delaunay graph's key."""
    return _sha256(_coords_bytes(unit))


def _plain(params: Any) -> Any:
    if dataclasses.is_dataclass(params) and not isinstance(params, type):
        return dataclasses.asdict(params)
    return params


def heatmap_digest(unit: np.ndarray, solver: str, solver_params: Any, version: str,
                   sampling: Any) -> str:
    """Hex sha256 of the points and everything that shapes the merged heatmap.

    ``solver_params`` and ``sampling`` are params dataclasses or dicts; the
    resolved dataclass is preferred so that an omitted default and the same
    value given explicitly share one entry.
    """
    meta = json.dumps({"solver": solver, "params": _plain(solver_params), "version": version,
                       "sampling": _plain(sampling)}, sort_keys=True, default=str)
    return _sha256(_coords_bytes(unit), meta.encode())


class MemoryCache:
    """An in-process :class:`StageCache`: least recently used entries beyond
    ``max_entries`` are dropped.

    Graphs and heatmaps share the bound. Entries are the objects themselves
    (edge sets and heatmaps are never mutated by the pipeline), so a hit costs
    nothing; a lock makes one instance safe to share between threads.
    """

    def __init__(self, max_entries: int = 16) -> None:
        if max_entries < 1:
            raise ValueError(f"max_entries must be >= 1, got {max_entries}")
        self.max_entries = max_entries
        self._entries: OrderedDict[tuple[str, str], Any] = OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._entries)

    def _get(self, kind: str, key: str) -> Any:
        with self._lock:
            val = self._entries.get((kind, key))
            if val is not None:
                self._entries.move_to_end((kind, key))
            return val

    def _put(self, kind: str, key: str, val: Any) -> None:
        with self._lock:
            self._entries[(kind, key)] = val
            self._entries.move_to_end((kind, key))
            while len(self._entries) > self.max_entries:
                self._entries.popitem(last=False)

    def get_graph(self, key: str, unit: np.ndarray) -> EdgeSet | None:
        return self._get("graph", key)

    def put_graph(self, key: str, graph: EdgeSet) -> None:
        self._put("graph", key, graph)

    def get_heatmap(self, key: str, unit: np.ndarray) -> Heatmap | None:
        return self._get("heatmap", key)

    def put_heatmap(self, key: str, heatmap: Heatmap) -> None:
        self._put("heatmap", key, heatmap)
