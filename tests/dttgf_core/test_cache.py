"""solve(..., cache=...) through the in-process MemoryCache, and the typed SolveStats."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dttgf_core import MemoryCache, NullCallbacks, SolveStats, StageCache, solve
from dttgf_core.cache import graph_digest, heatmap_digest
from dttgf_core.graph import EdgeSet, Heatmap
from dttgf_core.instance import make_instance
from dttgf_core.sampling import SamplingParams
from dttgf_core.subsolvers import get_subsolver
from tests.naive import is_permutation

HEAT_STAGES = {"delaunay", "sampling", "subsolve", "merge"}


class StopAtOnce(NullCallbacks):
    """Callbacks that ask to stop from the first poll on."""

    def should_stop(self) -> bool:
        return True


def pts(n: int, seed: int) -> np.ndarray:
    return np.random.default_rng(seed).random((n, 2)) * 1000.0


def test_memory_cache_is_a_stage_cache() -> None:
    assert isinstance(MemoryCache(), StageCache)


def test_a_hit_skips_the_heatmap_stages_and_plans_the_same_tour() -> None:
    c = pts(400, 1)
    cache = MemoryCache()
    cold = solve(c, seed=3, cache=cache)
    warm = solve(c, seed=3, cache=cache)
    plain = solve(c, seed=3)
    assert set(cold.timings) >= HEAT_STAGES
    assert not cold.stats.graph_cached and not cold.stats.heatmap_cached
    assert not HEAT_STAGES & set(warm.timings)
    assert warm.stats.graph_cached and warm.stats.heatmap_cached
    assert warm.stats.subgraphs == 0 and warm.stats.heatmap_edges == cold.stats.heatmap_edges
    assert np.array_equal(warm.tour, cold.tour) and np.array_equal(cold.tour, plain.tour)
    assert len(cache) == 2


def test_the_key_is_the_unit_square_points() -> None:
    # Points in other units are the same instance on the unit square (a power of
    # two scales exactly, so the normalised coordinates agree to the last bit).
    c = pts(300, 2)
    cache = MemoryCache()
    solve(c, cache=cache)
    scaled = solve(c * 4.0, cache=cache)
    assert scaled.stats.graph_cached and scaled.stats.heatmap_cached
    # The distinct points are kept sorted, so the input order does not matter either...
    shuffled = solve(c[::-1], cache=cache)
    assert shuffled.stats.heatmap_cached and is_permutation(shuffled.tour, 300)
    # ...but moving one point does.
    moved = c.copy()
    moved[7] += 1e-3
    assert not solve(moved, cache=cache).stats.graph_cached


def test_other_solver_params_miss_the_heatmap_but_share_the_graph() -> None:
    c = pts(300, 3)
    cache = MemoryCache()
    solve(c, solver_params={"k": 10}, cache=cache)
    other = solve(c, solver_params={"k": 5}, cache=cache)
    assert other.stats.graph_cached and not other.stats.heatmap_cached
    assert "subsolve" in other.timings and "delaunay" not in other.timings
    resampled = solve(c, solver_params={"k": 5}, sampling_params={"omega": 3.0}, cache=cache)
    assert not resampled.stats.heatmap_cached
    other_solver = solve(c, solver="insertion", cache=cache)
    assert not other_solver.stats.heatmap_cached


def test_an_omitted_default_and_the_same_value_given_share_an_entry() -> None:
    c = pts(300, 4)
    cache = MemoryCache()
    solve(c, cache=cache)
    explicit = solve(c, solver_params={"k": 10, "subgraph_size": 50}, cache=cache)
    assert explicit.stats.heatmap_cached


def test_a_heatmap_cut_short_is_not_stored() -> None:
    # 2000 points in sub-graphs of 4 are 2500 sub-graphs: more than one
    # sub-solver chunk, so a stop request is seen between chunks.
    c = pts(2000, 5)
    cache = MemoryCache()
    cut = solve(c, sampling_params={"size": 4}, callbacks=StopAtOnce(), cache=cache)
    assert cut.stats.cancelled and cut.stats.subgraphs_solved < cut.stats.subgraphs
    assert is_permutation(cut.tour, 2000)
    full = solve(c, sampling_params={"size": 4}, cache=cache)
    assert full.stats.graph_cached and not full.stats.heatmap_cached
    assert full.stats.subgraphs_solved == full.stats.subgraphs
    again = solve(c, sampling_params={"size": 4}, cache=cache)
    assert again.stats.heatmap_cached


def test_memory_cache_drops_the_least_recently_used() -> None:
    unit = make_instance(pts(50, 6)).unit
    edges = EdgeSet.from_pairs(50, np.array([[0, 1], [1, 2]]), unit)
    cache = MemoryCache(max_entries=2)
    cache.put_graph("a", edges)
    cache.put_graph("b", edges)
    assert cache.get_graph("a", unit) is edges  # now "b" is the least recently used
    cache.put_heatmap("a", Heatmap(edges, np.ones(edges.m)))
    assert cache.get_graph("b", unit) is None
    assert cache.get_graph("a", unit) is edges and cache.get_heatmap("a", unit) is not None
    with pytest.raises(ValueError):
        MemoryCache(max_entries=0)


def test_digests_separate_what_shapes_the_heatmap() -> None:
    unit = make_instance(pts(30, 7)).unit
    base = heatmap_digest(unit, "softdist", {"k": 10}, "1", SamplingParams())
    assert base == heatmap_digest(unit.copy(), "softdist", {"k": 10}, "1", SamplingParams())
    others = {heatmap_digest(unit, "heuristic", {"k": 10}, "1", SamplingParams()),
              heatmap_digest(unit, "softdist", {"k": 9}, "1", SamplingParams()),
              heatmap_digest(unit, "softdist", {"k": 10}, "2", SamplingParams()),
              heatmap_digest(unit, "softdist", {"k": 10}, "1", SamplingParams(omega=4.0)),
              heatmap_digest(unit[::-1], "softdist", {"k": 10}, "1", SamplingParams())}
    assert base not in others and len(others) == 5
    assert graph_digest(unit) != graph_digest(unit[::-1])


def test_stats_are_typed_and_frozen() -> None:
    c = pts(300, 8)
    c[250:] = c[:50]  # 50 duplicates
    res = solve(c, solver="heuristic", seed=1)
    s = res.stats
    assert isinstance(s, SolveStats)
    assert (s.n, s.n_unique) == (300, 250)
    assert s.subgraphs > 0 and s.subgraphs_solved == s.subgraphs and s.heatmap_edges > 0
    assert s.subgraph_size == get_subsolver("heuristic").subgraph_size
    assert s.warmup and s.warmup_iterations >= s.warmup_improvements >= 0
    assert s.warmup_length is not None and res.length <= s.warmup_length * (1 + 1e-9)
    assert not s.cancelled and not s.time_limit_hit and s.elapsed_s > 0
    assert not s.graph_cached and not s.heatmap_cached
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.cancelled = True  # type: ignore[misc]
    two_stage = solve(c, solver="softdist").stats
    assert not two_stage.warmup and two_stage.warmup_length is None
    assert two_stage.warmup_iterations == 0


def test_trivial_instances_have_empty_stats() -> None:
    s = solve(np.array([[0.0, 0.0], [1.0, 1.0], [0.0, 0.0]]), cache=MemoryCache()).stats
    assert s == SolveStats(n=3, n_unique=2, elapsed_s=s.elapsed_s)
