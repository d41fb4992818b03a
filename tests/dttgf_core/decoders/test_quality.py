"""Quality regression tests: outcomes, not timings."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dttgf_core import solve
from dttgf_core.callbacks import NullCallbacks, SearchContext
from dttgf_core.decoders import DECODERS, get_decoder
from dttgf_core.delaunay import delaunay_graph
from dttgf_core.graph import Heatmap
from dttgf_core.instance import make_instance
from tests.naive import brute_force_tour, tour_length

REF = json.loads((Path(__file__).parents[2] / "data" / "lkh3_tsp200.json").read_text())

# Small, deterministic budgets (counts, not seconds) per decoder.
QUICK: dict[str, dict[str, Any]] = {"ls": {"max_kicks": 3000}, "mcts": {"T": 0.002, "threads": 1},
         "sample2opt": {"samples": 8}, "greedy": {}}


class Lengths(NullCallbacks):
    def __init__(self) -> None:
        self.seen: list[float] = []

    def on_improvement(self, stage: str, length: float, elapsed: float) -> None:
        self.seen.append(length)


@pytest.mark.parametrize("name", DECODERS.names())
def test_never_worse_than_its_starting_tour(name: str) -> None:
    unit = make_instance(np.random.default_rng(11).random((400, 2))).unit
    g = delaunay_graph(unit)
    hm = Heatmap(g, np.exp(-g.length / g.length.mean()))
    rec = Lengths()
    tour = get_decoder(name, **QUICK[name]).decode(hm, unit, SearchContext(seed=2, callbacks=rec))
    assert rec.seen, "a decoder reports its first tour as an improvement"
    assert tour_length(unit, tour) <= rec.seen[0] + 1e-9
    assert tour_length(unit, tour) == pytest.approx(min(rec.seen))


@pytest.mark.parametrize("name", ["ls", "mcts", "sample2opt"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_small_instances_reach_the_brute_force_optimum(name: str, seed: int) -> None:
    c = np.random.default_rng(100 + seed).random((9, 2))
    _, best = brute_force_tour(c)
    res = solve(c, decoder=name, seed=seed, decoder_params=QUICK[name])
    assert res.length <= best * (1 + 1e-9)


def test_ls_reaches_lkh3_on_the_fixed_200_instance() -> None:
    c = np.array(REF["coords"], dtype=np.float64)
    # A fixed kick count keeps the run deterministic; the k-opt chains reach
    # LKH-3's length itself, and the tolerance only absorbs float rounding.
    res = solve(c, decoder="ls", seed=0,
                decoder_params={"max_kicks": 2_000, "stall_kicks": 10**9})
    assert res.length <= REF["lkh3_length"] * (1 + 1e-6)
