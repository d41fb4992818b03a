"""Deterministic mode: a time limit becomes a work budget, so no clock decides the tour."""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from dttgf_core import NullCallbacks, solve
from dttgf_core.decoders import DECODERS
from dttgf_core.params import field_types
from dttgf_core.routing import Fleet, Vehicle


class SlowPolls(NullCallbacks):
    """Sleeps at every cancel poll: the same work then takes several times the wall time,
    as on a heavily loaded machine."""

    def should_stop(self) -> bool:
        time.sleep(0.002)
        return False


@contextlib.contextmanager
def busy_thread() -> Iterator[None]:
    """A thread that competes for the GIL and a core while the block runs: every Python
    step of the solve (chunk loops, stage glue) then comes at other moments."""
    stop = threading.Event()

    def spin() -> None:
        x = 0
        while not stop.is_set():
            x = (x * 31 + 7) % 1_000_003

    t = threading.Thread(target=spin, daemon=True)
    t.start()
    try:
        yield
    finally:
        stop.set()
        t.join()


def _two_threads(decoder: str) -> dict[str, int]:
    # The decoders with parallel parts run them (threads is host-only, not the default).
    cls = DECODERS.params_class(decoder)
    return {"threads": 2} if cls is not None and "threads" in field_types(cls) else {}


# None: one closed tour. The fleet: a range that needs several routes over three vehicles
# (the routing stage's split, inter-route moves and per-route search all run).
FLEETS = {"tour": None,
          "fleet": Fleet((Vehicle(count=3, max_distance=4000.0),), objective="min_max")}


@pytest.mark.parametrize("fleet", FLEETS)
@pytest.mark.parametrize("decoder", DECODERS.names())
def test_every_stage_gives_the_same_plan_under_load(decoder: str, fleet: str) -> None:
    # A one-stage sub-solver (parallel prange kernels) with the warm-up, the decoder on
    # two threads where it has them, and a fleet: every stage runs, each timed differently
    # in the second call (slow polls and a busy thread), and the plans must be equal.
    c = np.random.default_rng(11).random((300, 2)) * 1000.0
    kw: dict[str, Any] = dict(solver="heuristic", decoder=decoder, warmup=True,
                              time_limit=0.4, seed=9, deterministic=True,
                              fleet=FLEETS[fleet], decoder_params=_two_threads(decoder))
    first = solve(c, **kw)
    with busy_thread():
        second = solve(c, callbacks=SlowPolls(), **kw)
    assert np.array_equal(first.tour, second.tour)
    assert [(r.vehicle, r.sortie, r.sites.tolist()) for r in first.plan.routes] == \
        [(r.vehicle, r.sortie, r.sites.tolist()) for r in second.plan.routes]
    assert first.stats.warmup and first.stats.deterministic and second.stats.deterministic
    if fleet == "fleet":
        assert first.plan.n_routes > 1


@pytest.mark.parametrize("decoder", DECODERS.names())
def test_the_same_call_gives_the_same_tour_under_any_load(decoder: str) -> None:
    c = np.random.default_rng(7).random((400, 2))
    quick = solve(c, decoder=decoder, time_limit=0.3, seed=5, deterministic=True)
    slow = solve(c, decoder=decoder, time_limit=0.3, seed=5, deterministic=True,
                 callbacks=SlowPolls())
    assert np.array_equal(quick.tour, slow.tour)
    assert quick.stats.deterministic and slow.stats.deterministic
    assert not quick.stats.time_limit_hit


@pytest.mark.parametrize("decoder", [d for d in DECODERS.names() if d != "greedy"])
def test_a_larger_time_limit_buys_more_work(decoder: str) -> None:
    # The budget scales with the time limit: a tenfold one is not the same search.
    c = np.random.default_rng(8).random((600, 2))
    short = solve(c, decoder=decoder, time_limit=0.05, seed=2, deterministic=True)
    long = solve(c, decoder=decoder, time_limit=0.5, seed=2, deterministic=True)
    assert long.length <= short.length + 1e-9
    assert long.stats.elapsed_s > short.stats.elapsed_s


def test_wall_clock_mode_says_so() -> None:
    c = np.random.default_rng(9).random((300, 2))
    assert not solve(c, time_limit=0.3).stats.deterministic
    # Without a time limit no clock is read either.
    assert solve(c, decoder="greedy").stats.deterministic
