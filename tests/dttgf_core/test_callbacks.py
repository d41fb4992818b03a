"""Best tours so far: TourCallbacks, SearchContext.improved(..., tour) and the pipeline's
mapping of decoder tours to input rows."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dttgf_core import DECODERS, solve
from dttgf_core.callbacks import (
    Callbacks,
    NullCallbacks,
    SearchContext,
    TourCallbacks,
    copy_tour,
)
from dttgf_core.decoders import get_decoder
from dttgf_core.delaunay import delaunay_graph
from dttgf_core.graph import Heatmap
from dttgf_core.instance import make_instance
from tests.naive import is_permutation, tour_length


class TourRecorder:
    """TourCallbacks that want every tour (or none) and record everything."""

    def __init__(self, want: bool = True) -> None:
        self.want = want
        self.events: list[tuple] = []
        self.tours: list[tuple[str, np.ndarray, float]] = []
        self.asked = 0

    def on_stage_start(self, stage: str) -> None:
        self.events.append(("start", stage))

    def on_stage_end(self, stage: str, seconds: float) -> None:
        self.events.append(("end", stage))

    def on_improvement(self, stage: str, length: float, elapsed: float) -> None:
        self.events.append(("improve", stage, length))

    def should_stop(self) -> bool:
        return False

    def wants_tour(self) -> bool:
        self.asked += 1
        return self.want

    def on_tour(self, stage: str, tour: np.ndarray, length: float) -> None:
        self.events.append(("tour", stage, length))
        self.tours.append((stage, tour, length))


def test_the_protocols() -> None:
    assert isinstance(TourRecorder(), TourCallbacks)
    assert isinstance(TourRecorder(), Callbacks)
    assert not isinstance(NullCallbacks(), TourCallbacks)


def _with_duplicates(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    c = rng.random((n, 2)) * 1000.0
    dup = rng.choice(n, n // 10, replace=False)
    c[dup] = c[rng.choice(n, dup.size)]  # about a tenth of the rows repeat another
    return c


@pytest.mark.parametrize("decoder", DECODERS.names())
def test_every_decoder_reports_permutations_of_the_input_rows(decoder: str) -> None:
    c = _with_duplicates(300, 3)
    assert make_instance(c).n_unique < 300
    cb = TourRecorder()
    # A one-stage sub-solver: the warm-up runs and reports its tours too.
    res = solve(c, solver="insertion", decoder=decoder, warmup=True, seed=1, callbacks=cb,
                solver_params={"subgraph_size": 40})
    stages = {s for s, _, _ in cb.tours}
    assert stages == {"warmup", "decode"}, stages
    for stage, tour, length in cb.tours:
        assert tour.dtype == np.int32 and is_permutation(tour, 300), stage
        # Each tour is reported with its own closed length in input units.
        assert length == pytest.approx(tour_length(c, tour), rel=1e-9)
    # Reported after the improvement of the same length (or alone: the decode end).
    for k, ev in enumerate(cb.events):
        if ev[0] == "tour" and cb.events[k - 1][0] == "improve":
            assert cb.events[k - 1][2] == pytest.approx(ev[2])
    # The last one is the decoded tour, given once more when the decode stage ended,
    # which is the result's tour (before routing rotates it to home).
    last_tour = max(k for k, ev in enumerate(cb.events) if ev[0] == "tour")
    assert cb.events.index(("end", "decode")) < last_tour
    assert np.array_equal(cb.tours[-1][1], res.tour)
    assert cb.tours[-1][2] == pytest.approx(res.length)


@pytest.mark.parametrize("decoder", DECODERS.names())
def test_decoders_hand_over_tours_they_no_longer_change(decoder: str) -> None:
    # Run on the decoder directly: tours in its own indexing, copied by copy_tour. A tour
    # aliased to the decoder's working array would change after it was reported, and its
    # recorded length would no longer be its length.
    unit = make_instance(np.random.default_rng(8).random((400, 2))).unit
    g = delaunay_graph(unit)
    hm = Heatmap(g, np.exp(-g.length / g.length.mean()))
    cb = TourRecorder()
    ctx = SearchContext(seed=2, callbacks=cb, tour_map=copy_tour,
                        deadline=time.monotonic() + 0.5)
    tour = get_decoder(decoder).decode(hm, unit, ctx)
    assert cb.tours
    for _, t, length in cb.tours:
        assert is_permutation(t, 400)
        assert length == pytest.approx(tour_length(unit, t), rel=1e-9)
    assert cb.tours[-1][2] == pytest.approx(tour_length(unit, tour), rel=1e-9)


def test_no_tour_is_mapped_unless_the_callbacks_want_one() -> None:
    calls: list[int] = []

    def spy(t: np.ndarray) -> np.ndarray:
        calls.append(1)
        return copy_tour(t)

    tour = np.arange(5, dtype=np.int32)
    lazy = TourRecorder(want=False)
    SearchContext(callbacks=lazy, tour_map=spy).improved(1.0, tour)
    assert lazy.asked == 1 and not calls and not lazy.tours
    assert lazy.events == [("improve", "decode", 1.0)]
    # Without a tour_map (a context whose indexing is not the input's) nothing is asked.
    eager = TourRecorder()
    SearchContext(callbacks=eager).improved(1.0, tour)
    assert eager.asked == 0 and not eager.tours
    # Without a tour, only the length is reported.
    SearchContext(callbacks=eager, tour_map=spy).improved(2.0)
    assert eager.asked == 0 and not calls
    # Plain Callbacks get the improvement only.
    plain = NullCallbacks()
    SearchContext(callbacks=plain, tour_map=spy).improved(1.0, tour)
    assert not calls
    # Wanted: mapped once, a copy, with the length in input units.
    ctx = SearchContext(callbacks=eager, tour_map=spy, length_scale=10.0, stage="warmup")
    ctx.improved(0.5, tour)
    assert calls == [1]
    stage, got, length = eager.tours[-1]
    assert stage == "warmup" and length == 5.0 and np.array_equal(got, tour)
    tour[0] = 4
    assert got[0] == 0


def test_a_solve_without_wanted_tours_maps_none() -> None:
    cb = TourRecorder(want=False)
    solve(_with_duplicates(200, 1), decoder="greedy", callbacks=cb,
          solver_params={"subgraph_size": 40})
    assert cb.asked >= 2 and not cb.tours


@settings(max_examples=60, deadline=None)
@given(st.data())
def test_mapped_tours_cover_every_input_row(data: st.DataObject) -> None:
    # The same mapping as the final tour's: every input row once, duplicates next to
    # their representative, so the closed length is the distinct points' length.
    n = data.draw(st.integers(1, 40))
    pts = data.draw(st.lists(st.tuples(st.integers(0, 4), st.integers(0, 4)),
                             min_size=n, max_size=n))
    c = np.array(pts, dtype=float)
    inst = make_instance(c)
    perm = np.array(data.draw(st.permutations(range(inst.n_unique))), dtype=np.int32)
    cb = TourRecorder()
    from dttgf_core.instance import TourExpander, expand_tour

    SearchContext(callbacks=cb, tour_map=TourExpander(inst)).improved(1.0, perm)
    got = cb.tours[0][1]
    assert is_permutation(got, n)
    assert np.array_equal(got, expand_tour(inst, perm))
    assert tour_length(c, got) == pytest.approx(
        tour_length(inst.unit, perm) * inst.scale, abs=1e-9)
