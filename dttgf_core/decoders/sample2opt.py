"""`sample2opt`: the paper's S+2-OPT decoder.

Draw tours from the heatmap with the sampling decoder (Kool et al. 2019), improve
each with 2-opt over k-nearest neighbour lists with don't-look bits, keep the
best. Stops after ``samples`` draws, or at the deadline or a cancel. With
``samples`` left unset it draws until the deadline when the call has one (a time
limit is a budget to use), else :func:`default_samples` draws.

By default the local search also makes Or-opt moves (segments of 1-3 nodes): a
much lower gap for a few times the time (measured in BENCHMARKS.md).
``or_opt=False`` is the paper's plain 2-opt.

Randomness: one numpy Generator per call, seeded by ``seed``, draws each sample's
start node and the kernel's RNG state, so the same seed gives the same tours.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dttgf_core._kernels import GAIN_EPS
from dttgf_core._lazy import lazy_module
from dttgf_core.callbacks import SearchContext
from dttgf_core.decoders.base import DECODERS, grid_side
from dttgf_core.decoders.tours import sample_tour, tour_length, two_opt
from dttgf_core.graph import Heatmap, knn_lists
from dttgf_core.params import bounded, build_params

_rng = lazy_module("dttgf_core._kernels.rng")

def default_samples(n: int) -> int:
    """256 at n = 500, 12 at n = 10k, 4 at 100k: the draws fall as 1/n so that sampling
    costs about the same at every n."""
    return int(min(256, max(4, 128_000 // max(n, 1))))


@dataclass(frozen=True)
class Sample2OptParams:
    """samples: tours drawn (None: until the deadline when there is one, else
    :func:`default_samples`). k: neighbour-list length. sample_rate: sampled and
    improved nodes per nominal second in deterministic mode (``SearchContext.work_s``),
    where it sets the sample count (an explicit ``samples`` still caps it).
    or_opt: add Or-opt moves to the 2-opt local search."""

    samples: int | None = bounded(100_000, default=None)
    k: int = bounded(50, default=10)
    or_opt: bool = True
    sample_rate: float = bounded(50_000_000.0, default=500_000.0)

    def __post_init__(self) -> None:
        if self.samples is not None and self.samples < 1:
            raise ValueError(f"samples must be >= 1, got {self.samples}")
        if not self.sample_rate > 0:
            raise ValueError(f"sample_rate must be > 0, got {self.sample_rate}")
        if self.k < 1:
            raise ValueError(f"k must be >= 1, got {self.k}")


def sample_and_improve(heatmap: Heatmap, coords: np.ndarray, neigh: np.ndarray,
                       samples: int | None, ctx: SearchContext, seed: int,
                       report: bool = True, or_opt: bool = True) -> tuple[np.ndarray, float]:
    """Best of ``samples`` sampled-then-2-opted tours (None: until ``ctx`` says stop,
    which needs a deadline or a cancel). At least one is always drawn.

    coords float64 (n, 2) on [0, 1]^2; neigh int32 (n, k). Returns (int32 (n,), length).
    """
    n = coords.shape[0]
    edges = heatmap.edges
    slot_p = heatmap.slot_p()
    row_start = edges.indptr[:-1].astype(np.int64)
    row_end = edges.indptr[1:].astype(np.int64)
    g = grid_side(n)
    rng = np.random.default_rng(seed)
    best: np.ndarray | None = None
    best_len = np.inf
    if samples is None and ctx.deadline is None:
        raise ValueError("unbounded sampling needs a deadline")
    i = 0
    while samples is None or i < samples:
        if i > 0 and ctx.should_stop():
            break
        i += 1
        start = int(rng.integers(n))
        tour = sample_tour(coords, row_start, row_end, edges.indices, slot_p, start, g,
                           _rng.state_from(rng))
        tour = two_opt(coords, tour, neigh, ctx, or_opt)
        length = tour_length(coords, tour)
        if length < best_len - GAIN_EPS:
            best, best_len = tour, length
            if report:
                ctx.improved(length, tour)
    assert best is not None
    return best, best_len


class Sample2Opt:
    name = "sample2opt"

    def __init__(self, params: Sample2OptParams) -> None:
        self.params = params

    def decode(self, heatmap: Heatmap, coords: np.ndarray, ctx: SearchContext) -> np.ndarray:
        neigh = knn_lists(coords, self.params.k)
        n = coords.shape[0]
        samples = self.params.samples
        if ctx.work_s is not None:
            # Deterministic mode: the nominal seconds become a sample count.
            budget = max(1, round(ctx.work_s * self.params.sample_rate / n))
            samples = budget if samples is None else min(samples, budget)
        elif samples is None and ctx.deadline is None:
            samples = default_samples(n)
        tour, _ = sample_and_improve(heatmap, coords, neigh, samples, ctx, ctx.seed,
                                     or_opt=self.params.or_opt)
        return tour


@DECODERS.register(
    "sample2opt", params_class=Sample2OptParams, kind="decoder",
    stops="the time limit (drawing tours until then); without one, after `samples` "
          "draws (default_samples(n)); an explicit `samples` ends it earlier; in "
          "deterministic mode time limit x sample_rate / n draws")
def _make(**params: object) -> Sample2Opt:
    return Sample2Opt(build_params(Sample2OptParams, "decoder_params", params))
