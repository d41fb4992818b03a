"""Deterministic mode: a time limit becomes a work budget, so no clock decides the tour."""

from __future__ import annotations

import time

import numpy as np
import pytest

from dttgf_core import NullCallbacks, solve
from dttgf_core.decoders import DECODERS


class SlowPolls(NullCallbacks):
    """Sleeps at every cancel poll: the same work then takes several times the wall time,
    as on a heavily loaded machine."""

    def should_stop(self) -> bool:
        time.sleep(0.002)
        return False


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
