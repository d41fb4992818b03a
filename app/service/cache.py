"""The Redis :class:`~dttgf_core.cache.StageCache` the workers hand to ``dttgf_core.solve``.

The core computes the content digests (:mod:`dttgf_core.cache`); this module
only names them in Redis (:func:`app.service.store.tri_key`,
:func:`app.service.store.heat_key`):

- ``dttgf:tri:<sha256 of the unit-square coordinates>`` -> Delaunay edges (u, v).
- ``dttgf:heat:<sha256 of coordinates + solver + params + model version +
  sampling>`` -> the merged heatmap (u, v, p) before the warm-up.

Values are :mod:`app.service.codec` blobs, never pickle. Writes are skipped
while Redis uses more memory than ``cache_max_memory_bytes``; every entry has
``cache_ttl_s``. A Redis error on a lookup is a miss and on a write a skipped
write: the cache saves time, it never fails a job.
"""

from __future__ import annotations

import logging

import numpy as np
import redis

from app.core.config import Settings
from app.service import codec
from app.service.metrics import CACHE_LOOKUPS
from app.service.store import as_bytes, heat_key, tri_key
from dttgf_core.graph import EdgeSet, Heatmap

log = logging.getLogger("dttgf.cache")


class RedisStageCache:
    """Delaunay graphs and merged heatmaps in Redis, shared by every worker."""

    def __init__(self, r: redis.Redis, settings: Settings) -> None:
        self.r = r
        self.settings = settings

    def _room(self) -> bool:
        cap = self.settings.cache_max_memory_bytes
        if cap <= 0:
            return True
        return int(self.r.info("memory")["used_memory"]) < cap

    def _get(self, key: str, cache: str) -> dict[str, np.ndarray] | None:
        try:
            blob = self.r.get(key)
            found = None if blob is None else codec.unpack(as_bytes(blob))
        except (redis.RedisError, ValueError) as exc:
            log.warning("cache lookup of %s failed: %s", key, exc)
            found = None
        CACHE_LOOKUPS.labels(cache=cache, result="miss" if found is None else "hit").inc()
        return found

    def _put(self, key: str, blob: bytes) -> None:
        try:
            if self._room():
                self.r.set(key, blob, ex=self.settings.cache_ttl_s)
        except redis.RedisError as exc:
            log.warning("cache write of %s failed: %s", key, exc)

    def get_graph(self, key: str, unit: np.ndarray) -> EdgeSet | None:
        a = self._get(tri_key(key), "triangulation")
        if a is None:
            return None
        return EdgeSet.from_pairs(unit.shape[0], np.stack([a["u"], a["v"]], axis=1), unit)

    def put_graph(self, key: str, graph: EdgeSet) -> None:
        self._put(tri_key(key), codec.pack(u=graph.u, v=graph.v))

    def get_heatmap(self, key: str, unit: np.ndarray) -> Heatmap | None:
        a = self._get(heat_key(key), "heatmap")
        if a is None:
            return None
        edges = EdgeSet.from_pairs(unit.shape[0], np.stack([a["u"], a["v"]], axis=1), unit)
        p = np.zeros(edges.m)
        p[edges.find(a["u"], a["v"])] = a["p"]
        return Heatmap(edges, p)

    def put_heatmap(self, key: str, heatmap: Heatmap) -> None:
        e = heatmap.edges
        self._put(heat_key(key), codec.pack(u=e.u, v=e.v, p=heatmap.p))
