"""Progress callbacks and the search context that decoders poll."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Callbacks(Protocol):
    """What :func:`dttgf_core.solve` reports; workers publish these as job progress.

    Lengths are in input units. ``should_stop`` is polled often (at least
    every few hundred milliseconds of work); returning True cancels the solve,
    which still returns the best tour found so far.
    """

    def on_stage_start(self, stage: str) -> None: ...

    def on_stage_end(self, stage: str, seconds: float) -> None: ...

    def on_improvement(self, stage: str, length: float, elapsed: float) -> None: ...

    def should_stop(self) -> bool: ...


@runtime_checkable
class TourCallbacks(Callbacks, Protocol):
    """Callbacks that also want the best tour so far, not only its length.

    Tours cost memory and time at large n, so the search asks first:
    ``wants_tour`` is polled at each improvement that comes with a tour, and only when
    it returns True is the tour mapped to input rows (O(n)) and handed to ``on_tour``
    (right after the ``on_improvement`` of the same length). A callback that throttles
    (the service publishes at most one tour a second) says False in between, and the
    improvement then costs nothing more than without this protocol.

    ``on_tour``'s ``tour`` is int32 (n_input,), rows of the points given to
    :func:`dttgf_core.solve`: a closed tour over every input row exactly once
    (duplicates right after their representative, as in the final tour), not repeating
    its start, and not yet rotated to start at home. It is a fresh array the callback
    may keep. ``length`` is its closed length in input units. The stages that report
    tours are the warm-up and the decoder; the routing stage reports lengths only
    (docs/decisions.md §17).
    """

    def wants_tour(self) -> bool: ...

    def on_tour(self, stage: str, tour: np.ndarray, length: float) -> None: ...


class NullCallbacks:
    """Callbacks that report nothing and never stop."""

    def on_stage_start(self, stage: str) -> None:
        pass

    def on_stage_end(self, stage: str, seconds: float) -> None:
        pass

    def on_improvement(self, stage: str, length: float, elapsed: float) -> None:
        pass

    def should_stop(self) -> bool:
        return False


@dataclass
class SearchContext:
    """Per-call search state handed to decoders and the warm-up.

    Attributes:
        seed: the RNG seed of this call.
        deadline: a ``time.monotonic()`` instant, or None for no limit.
        callbacks: where improvements go and where cancellation is asked.
        stage: the stage name reported with improvements.
        length_scale: input units per unit-square unit, for reported lengths.
        t0: the monotonic start of the whole solve, for elapsed times.
        work_s: deterministic mode's budget, in nominal seconds (None: not in that
            mode). There is no deadline then; each decoder turns these seconds into a
            work count (kicks, samples, work units) by a fixed rate parameter of its
            own, so the same call does the same work on any machine load.
        tour_map: maps a tour in the decoder's node indexing (int32, its ``coords``
            rows) to a fresh int32 array of input rows, for
            :meth:`TourCallbacks.on_tour`. None: this context's tours are not reported
            (their indexing is not the input's, e.g. the routing stage's path
            problems). :func:`dttgf_core.solve` sets it on the warm-up and decode
            contexts (:class:`dttgf_core.instance.TourExpander`); a decoder run by hand
            on distinct points can pass :func:`copy_tour`.
    """

    seed: int = 0
    deadline: float | None = None
    callbacks: Callbacks = field(default_factory=NullCallbacks)
    stage: str = "decode"
    length_scale: float = 1.0
    t0: float = field(default_factory=time.monotonic)
    cancelled: bool = False
    work_s: float | None = None
    tour_map: Callable[[np.ndarray], np.ndarray] | None = None

    def time_left(self) -> float:
        return float("inf") if self.deadline is None else self.deadline - time.monotonic()

    def should_stop(self) -> bool:
        """True once the deadline passed or the caller cancelled (then it stays True)."""
        if not self.cancelled and self.callbacks.should_stop():
            self.cancelled = True
        return self.cancelled or self.time_left() <= 0.0

    def improved(self, unit_length: float, tour: np.ndarray | None = None) -> None:
        """Report a new best closed length (in the decoder's unit-square units).

        ``tour``: that tour, int32 (n,) in the decoder's node indexing. It is read here
        and nowhere later (the decoder may keep mutating its array): only when the
        callbacks are :class:`TourCallbacks`, this context has a ``tour_map`` and the
        callbacks' ``wants_tour()`` says yes, it is mapped to input rows (a copy) and
        given to ``on_tour``.
        """
        length = unit_length * self.length_scale
        self.callbacks.on_improvement(self.stage, length, time.monotonic() - self.t0)
        if tour is not None:
            self.offer_tour(tour, length)

    def offer_tour(self, tour: np.ndarray, length: float) -> bool:
        """Give ``tour`` (decoder indexing; ``length`` in input units) to ``on_tour`` if
        the callbacks want one now (see :meth:`improved`), without reporting an
        improvement. Returns whether it was given."""
        cb = self.callbacks
        if (self.tour_map is None or not isinstance(cb, TourCallbacks)
                or not cb.wants_tour()):
            return False
        cb.on_tour(self.stage, self.tour_map(tour), length)
        return True


def copy_tour(tour: np.ndarray) -> np.ndarray:
    """The identity :attr:`SearchContext.tour_map`: a fresh int32 copy."""
    return np.array(tour, dtype=np.int32, copy=True)
