"""Progress callbacks and the search context that decoders poll."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable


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
    """

    seed: int = 0
    deadline: float | None = None
    callbacks: Callbacks = field(default_factory=NullCallbacks)
    stage: str = "decode"
    length_scale: float = 1.0
    t0: float = field(default_factory=time.monotonic)
    cancelled: bool = False
    work_s: float | None = None

    def time_left(self) -> float:
        return float("inf") if self.deadline is None else self.deadline - time.monotonic()

    def should_stop(self) -> bool:
        """True once the deadline passed or the caller cancelled (then it stays True)."""
        if not self.cancelled and self.callbacks.should_stop():
            self.cancelled = True
        return self.cancelled or self.time_left() <= 0.0

    def improved(self, unit_length: float) -> None:
        self.callbacks.on_improvement(
            self.stage, unit_length * self.length_scale, time.monotonic() - self.t0
        )
