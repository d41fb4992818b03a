import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dttgf_core.errors import InvalidInputError
from dttgf_core.instance import expand_tour, make_instance, tour_length
from tests.naive import tour_length as naive_length


@pytest.mark.parametrize(
    ("coords", "needle"),
    [
        ([[0.0, 0.0], [np.nan, 1.0]], "row 1 is not finite"),
        ([[0.0, np.inf]], "row 0 is not finite"),
        (np.zeros((3, 3)), "expected shape (n, 2)"),
        (np.zeros(4), "expected shape (n, 2)"),
        (np.zeros((0, 2)), "at least 1 point"),
        ([["a", "b"]], "not a numeric array"),
    ],
)
def test_rejects_bad_input_naming_the_problem(coords, needle):
    with pytest.raises(InvalidInputError) as err:
        make_instance(coords)
    assert err.value.field == "coords"
    assert needle in str(err.value)


def test_normalises_to_unit_square_keeping_aspect():
    inst = make_instance([[10.0, 5.0], [30.0, 5.0], [20.0, 15.0]])
    assert inst.scale == pytest.approx(20.0)
    assert inst.unit.min() == pytest.approx(0.0)
    assert inst.unit[:, 0].max() == pytest.approx(1.0)
    assert inst.unit[:, 1].max() == pytest.approx(0.5)


def test_duplicates_collapse_and_expand_without_cost():
    coords = np.array([[0, 0], [1, 0], [0, 0], [1, 1], [1, 0]], dtype=float)
    inst = make_instance(coords)
    assert inst.n == 5 and inst.n_unique == 3
    tour = expand_tour(inst, np.array([2, 0, 1], dtype=np.int32))
    assert sorted(tour.tolist()) == list(range(5))
    unique_len = tour_length(inst.unit, np.array([2, 0, 1])) * inst.scale
    assert tour_length(coords, tour) == pytest.approx(unique_len)


finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
# A few repeated values, so that duplicate rows (and single-point instances) are common.
repeated = st.sampled_from([-2.5, 0.0, 1.0, 7.0])


@settings(max_examples=100, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 30), st.just(2)),
              elements=st.one_of(finite, repeated)))
def test_unit_coordinates_match_an_independent_normalisation(coords):
    inst = make_instance(coords)
    rows = [tuple(r) for r in coords.tolist()]
    assert inst.n_unique == len(set(rows))
    ui = inst.unique_index
    assert np.array_equal(np.unique(ui), np.arange(inst.n_unique))
    for i in range(len(rows)):
        for j in range(i):
            assert (ui[i] == ui[j]) == (rows[i] == rows[j])
    # The longer side of the bounding box spans [0, 1]; one distinct point sits at 0.
    lo = [min(r[k] for r in rows) for k in range(2)]
    span = max(max(r[k] for r in rows) - lo[k] for k in range(2))
    expected = np.array([[(r[k] - lo[k]) / span if span > 0 else 0.0 for k in range(2)]
                         for r in rows])
    assert np.allclose(inst.unit[ui], expected, rtol=0.0, atol=1e-12)
    assert inst.unit.min() >= 0.0 and inst.unit.max() <= 1.0
    if span > 0:
        assert inst.scale == pytest.approx(span)
        assert inst.unit.max() == pytest.approx(1.0)


def test_tour_length_matches_naive():
    rng = np.random.default_rng(3)
    c = rng.random((20, 2))
    t = rng.permutation(20)
    assert tour_length(c, t) == pytest.approx(naive_length(c, t))
