"""The `ls` decoder's Python layer: candidate lists, the chunked Held-Karp ascent, params."""

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from dttgf_core.decoders._kernels.candidates import ascent_rounds
from dttgf_core.decoders.ls import LSParams, alpha_candidates, held_karp_pi
from dttgf_core.delaunay import delaunay_graph
from dttgf_core.graph import EdgeSet, knn_lists
from dttgf_core.instance import make_instance
from tests.naive import tour_edges
from tests.naive import tour_length as naive_length


def _pool(c):
    n = c.shape[0]
    knn = knn_lists(c, 10)
    g = delaunay_graph(c)
    pairs = np.concatenate([np.stack([g.u, g.v], 1),
                            np.stack([np.repeat(np.arange(n), knn.shape[1]), knn.ravel()], 1)])
    return EdgeSet.from_pairs(n, pairs, c)


@pytest.mark.parametrize("n", [4, 5, 12, 300])
def test_alpha_candidates_are_valid_nearest_first_lists(n):
    c = make_instance(np.random.default_rng(n).random((n, 2))).unit
    cand = alpha_candidates(c, delaunay_graph(c), 5)
    k = min(5, n - 1)
    assert cand.shape == (n, k) and cand.dtype == np.int32
    for i in range(n):
        row = cand[i]
        assert i not in row and len(set(row.tolist())) == k
        d = np.hypot(*(c[row] - c[i]).T)
        assert (np.diff(d) >= -1e-12).all()


def test_alpha_candidates_hold_more_optimal_edges_than_nearest_neighbours():
    # The reference is a long `ls` run on 200 fixed points (near-optimal at this
    # size): alpha-nearness exists to hold its edges with fewer candidates.
    from dttgf_core.pipeline import solve

    c = make_instance(np.random.default_rng(3).random((200, 2))).unit
    tour = solve(c, decoder="ls", decoder_params={"max_kicks": 20000, "k": 8}).tour
    edges = tour_edges(tour)

    def missing(cand):
        have = {frozenset((i, int(j))) for i in range(200) for j in cand[i]}
        return len(edges - have)

    assert missing(alpha_candidates(c, delaunay_graph(c), 4)) < missing(knn_lists(c, 4))


@pytest.mark.parametrize("field,value", [("kopt", 2), ("kopt", 7), ("ascent_iters", 0),
                                         ("accept", -0.1), ("window", 3),
                                         ("candidates", "nope"), ("restart_stall", -1),
                                         ("restart_shake", 0.0), ("restart_shake", 1.5)])
def test_ls_params_reject_bad_values_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        LSParams(**{field: value})


def _one_shot(pool, iters, step):
    n = pool.n
    pi, vprev, best = np.zeros(n), np.zeros(n), np.zeros(n)
    track = np.array([step, -np.inf])
    ascent_rounds(n, pool.u, pool.v, pool.length, iters, 0.01 ** (1 / iters), pi, vprev, best,
                  track)
    return best, track[1]


@pytest.mark.parametrize("budget", [float("inf"), 1e9])
def test_ascent_in_chunks_matches_one_call_when_the_budget_is_ample(budget):
    # Doubling chunks carry the whole ascent state, so cutting the rounds into chunks
    # changes nothing unless the budget forces fewer rounds.
    c = make_instance(np.random.default_rng(4).random((150, 2))).unit
    pool = _pool(c)
    step = 0.2 * float(pool.length.mean())
    want_pi, want_bound = _one_shot(pool, 60, step)
    pi, bound = held_karp_pi(pool, 60, step, budget)
    assert np.array_equal(pi, want_pi)
    assert bound == want_bound


def test_ascent_without_time_still_runs_one_round():
    c = make_instance(np.random.default_rng(5).random((80, 2))).unit
    pool = _pool(c)
    step = 0.2 * float(pool.length.mean())
    # A spent budget keeps the first round only: its bound is the plain 1-tree's.
    pi, bound = held_karp_pi(pool, 60, step, 0.0)
    _, want = _one_shot(pool, 1, step)
    assert np.array_equal(pi, np.zeros(80)) and bound == want
    assert bound < held_karp_pi(pool, 60, step)[1]


def test_two_walks_merge_their_bests_and_the_child_is_what_they_go_on_from(monkeypatch):
    # docs/decisions.md §31: after a chunk the two bests are crossed; a child shorter than
    # both must become the run's best (reported through the context), and the tour the
    # decoder returns is never longer than the best it reported.
    from dttgf_core.callbacks import NullCallbacks, SearchContext
    from dttgf_core.decoders._kernels import crossover as cross_mod
    from dttgf_core.decoders.ls import descend, improve_tour

    real = cross_mod.partition_crossover
    gains: list[float] = []

    def counted(coords, a, b, out, max_tests):
        res = real(coords, a, b, out, max_tests)
        gains.append(float(res[0]))
        return res

    monkeypatch.setattr(cross_mod, "partition_crossover", counted)
    # 4,000 nodes: chunks of 500 kicks, so 4 merges in the budget, while both walks still
    # improve in places of their own (at 1,500 nodes two walks can sit in one optimum).
    n = 4000
    c = make_instance(np.random.default_rng(5).random((n, 2))).unit
    neigh = knn_lists(c, 6)
    start = descend(c, np.random.default_rng(0).permutation(n).astype(np.int32), neigh,
                    None, 5)
    reported: list[float] = []

    class Record(NullCallbacks):
        def on_improvement(self, stage: str, length: float, elapsed: float) -> None:
            reported.append(length)

    ctx = SearchContext(seed=1, work_s=1.0, callbacks=Record())
    tour = improve_tour(c, start, neigh, ctx, LSParams(threads=2))
    assert sorted(tour.tolist()) == list(range(n))
    assert any(g > 0 for g in gains), "the two walks never had anything to merge"
    assert naive_length(c, tour) == pytest.approx(min(reported), abs=1e-9)


def _descended(n: int, seed: int):
    from dttgf_core.decoders.ls import descend

    c = make_instance(np.random.default_rng(seed).random((n, 2))).unit
    neigh = knn_lists(c, 6)
    start = descend(c, np.random.default_rng(seed).permutation(n).astype(np.int32), neigh,
                    None, 5)
    return c, neigh, start


def test_restarts_merge_into_the_elite_and_the_best_reported_is_returned(monkeypatch):
    # docs/decisions.md §34: a walk stuck for restart_stall kicks gives its best to the
    # elite (by partition crossover) and starts again from a shake of it; the run still
    # returns the shortest tour it reported, the same one for the same request.
    from dttgf_core.callbacks import NullCallbacks, SearchContext
    from dttgf_core.decoders import ls as ls_mod
    from dttgf_core.decoders.ls import improve_tour

    real = ls_mod._merge_elite
    merges: list[tuple[float, float, float]] = []

    def counted(coords, elite, elite_len, tour, length):
        out = real(coords, elite, elite_len, tour, length)
        merges.append((elite_len, length, out[1]))
        return out

    monkeypatch.setattr(ls_mod, "_merge_elite", counted)
    c, neigh, start = _descended(300, 7)

    def run() -> tuple[np.ndarray, list[float]]:
        reported: list[float] = []

        class Record(NullCallbacks):
            def on_improvement(self, stage: str, length: float, elapsed: float) -> None:
                reported.append(length)

        ctx = SearchContext(seed=3, work_s=1.0, callbacks=Record())
        tour = improve_tour(c, start, neigh, ctx, LSParams(restart_stall=60, kick_rate=1500))
        return tour, reported

    tour, reported = run()
    assert sorted(tour.tolist()) == list(range(300))
    assert len(merges) >= 3, "the walk never restarted"
    for elite_len, length, merged in merges:
        assert merged <= min(elite_len, length) + 1e-9
    assert naive_length(c, tour) == pytest.approx(min(reported), abs=1e-9)
    assert naive_length(c, tour) <= naive_length(c, start) + 1e-9
    again, _ = run()
    assert np.array_equal(tour, again)


def test_restarts_follow_n_by_default_and_zero_turns_them_off():
    from dttgf_core.callbacks import SearchContext
    from dttgf_core.decoders.ls import _RESTART_STALL, improve_tour

    c, neigh, start = _descended(300, 8)
    params = [LSParams(kick_rate=1500), LSParams(kick_rate=1500,
                                                 restart_stall=round(_RESTART_STALL * 300)),
              LSParams(kick_rate=1500, restart_stall=0)]
    tours = [improve_tour(c, start, neigh, SearchContext(seed=3, work_s=1.0), p)
             for p in params]
    assert np.array_equal(tours[0], tours[1])
    assert not np.array_equal(tours[0], tours[2])


@settings(max_examples=25, deadline=None)
@given(st.integers(8, 60), st.integers(0, 2**32 - 1))
def test_merge_elite_is_never_longer_than_either_tour(n, seed):
    from dttgf_core.decoders.ls import _merge_elite, descend

    rng = np.random.default_rng(seed)
    c = make_instance(rng.random((n, 2))).unit
    assume(len({tuple(p) for p in c.tolist()}) == n)
    neigh = knn_lists(c, min(6, n - 1))
    a = descend(c, rng.permutation(n).astype(np.int32), neigh, None, 5)
    b = descend(c, rng.permutation(n).astype(np.int32), neigh, None, 5)
    la, lb = naive_length(c, a), naive_length(c, b)
    first, first_len = _merge_elite(c, None, float("inf"), a, la)
    assert np.array_equal(first, a) and first is not a and first_len == la
    child, length = _merge_elite(c, a, la, b, lb)
    assert sorted(child.tolist()) == list(range(n))
    assert length == pytest.approx(naive_length(c, child), abs=1e-9)
    assert length <= min(la, lb) + 1e-9


def test_default_restarts_end_above_the_size_limit(monkeypatch):
    from dttgf_core.callbacks import SearchContext
    from dttgf_core.decoders import ls as ls_mod

    c, neigh, start = _descended(300, 9)
    monkeypatch.setattr(ls_mod, "_RESTART_MAX_N", 299)
    tours = [ls_mod.improve_tour(c, start, neigh, SearchContext(seed=4, work_s=1.0), p)
             for p in (LSParams(kick_rate=1500), LSParams(kick_rate=1500, restart_stall=0))]
    assert np.array_equal(tours[0], tours[1])


@pytest.mark.parametrize(("limit", "chain"), [(301, 3), (300, 5)])
def test_default_chain_follows_n(monkeypatch, limit, chain):
    # kopt_chain None: 3 below _LONG_CHAIN_N nodes, 5 from there (docs/decisions.md §39).
    from dttgf_core.callbacks import SearchContext
    from dttgf_core.decoders import ls as ls_mod

    c, neigh, start = _descended(300, 10)
    monkeypatch.setattr(ls_mod, "_LONG_CHAIN_N", limit)
    tours = {p.kopt_chain: ls_mod.improve_tour(c, start, neigh,
                                               SearchContext(seed=5, work_s=1.0), p)
             for p in (LSParams(kick_rate=1500), LSParams(kick_rate=1500, kopt_chain=3),
                       LSParams(kick_rate=1500, kopt_chain=5))}
    assert not np.array_equal(tours[3], tours[5])
    assert np.array_equal(tours[None], tours[chain])
