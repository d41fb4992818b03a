"""Fleet planning: split, inter-route moves, per-route local search (in progress)."""

from __future__ import annotations

import numpy as np

from dttgf_core.callbacks import SearchContext
from dttgf_core.routing.model import Fleet, Plan


def plan_fleet(coords: np.ndarray, tour: np.ndarray, fleet: Fleet, ctx: SearchContext,
               params: object, *, hold_s: np.ndarray | None = None) -> Plan:
    raise NotImplementedError("fleet routing is being built")
