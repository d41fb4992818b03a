"""Redis caches of triangulations and heatmaps, under content-hash keys.

- ``dttgf:tri:<sha256 of the unit-square coordinates>`` -> Delaunay edges (u, v).
- ``dttgf:heat:<sha256 of coordinates + solver + params + model version>`` ->
  the merged heatmap (u, v, p) before the warm-up.

Values are :mod:`app.service.codec` blobs, never pickle. Writes are skipped
while Redis uses more memory than ``cache_max_memory_bytes``; every entry has
``cache_ttl_s``. A heatmap of a seeded one-stage solver (``heuristic``) is
reused across seeds: the cache trades exact seed reproducibility of such
solvers for speed, while ``softdist`` is deterministic anyway.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

import numpy as np
import redis

from app.core.config import Settings
from app.service import codec
from dttgf_core.graph import EdgeSet, Heatmap


def _digest(*parts: bytes) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(len(p).to_bytes(8, "little"))
        h.update(p)
    return h.hexdigest()


def tri_key(unit: np.ndarray) -> str:
    return "dttgf:tri:" + _digest(np.ascontiguousarray(unit, "<f8").tobytes())


def heat_key(unit: np.ndarray, solver: str, params: dict[str, Any], version: str,
             sampling: dict[str, Any] | None = None) -> str:
    meta = json.dumps({"solver": solver, "params": params, "version": version,
                       "sampling": sampling or {}}, sort_keys=True).encode()
    return "dttgf:heat:" + _digest(np.ascontiguousarray(unit, "<f8").tobytes(), meta)


class ArtifactCache:
    def __init__(self, r: redis.Redis, settings: Settings) -> None:
        self.r = r
        self.settings = settings

    def _room(self) -> bool:
        cap = self.settings.cache_max_memory_bytes
        if cap <= 0:
            return True
        try:
            return int(self.r.info("memory")["used_memory"]) < cap
        except redis.RedisError:
            return False

    def _put(self, key: str, blob: bytes) -> bool:
        if not self._room():
            return False
        self.r.set(key, blob, ex=self.settings.cache_ttl_s)
        return True

    def get_graph(self, key: str, unit: np.ndarray) -> EdgeSet | None:
        blob = self.r.get(key)
        if blob is None:
            return None
        a = codec.unpack(blob)
        return EdgeSet.from_pairs(unit.shape[0], np.stack([a["u"], a["v"]], axis=1), unit)

    def put_graph(self, key: str, graph: EdgeSet) -> bool:
        return self._put(key, codec.pack(u=graph.u, v=graph.v))

    def get_heatmap(self, key: str, unit: np.ndarray) -> Heatmap | None:
        blob = self.r.get(key)
        if blob is None:
            return None
        a = codec.unpack(blob)
        edges = EdgeSet.from_pairs(unit.shape[0], np.stack([a["u"], a["v"]], axis=1), unit)
        p = np.zeros(edges.m)
        p[edges.find(a["u"], a["v"])] = a["p"]
        return Heatmap(edges, p)

    def put_heatmap(self, key: str, heatmap: Heatmap) -> bool:
        e = heatmap.edges
        return self._put(key, codec.pack(u=e.u, v=e.v, p=heatmap.p))
