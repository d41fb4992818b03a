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


@settings(max_examples=50, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 30), st.just(2)), elements=finite))
def test_unit_coordinates_stay_in_unit_square(coords):
    inst = make_instance(coords)
    assert inst.unit.min() >= 0.0 and inst.unit.max() <= 1.0 + 1e-12
    assert np.array_equal(np.unique(inst.unique_index), np.arange(inst.n_unique))
    assert np.allclose(inst.unit[inst.unique_index] * inst.scale + coords.min(axis=0)
                       if inst.n_unique > 1 else coords, coords, atol=1e-6 * max(1.0, inst.scale))


def test_tour_length_matches_naive():
    rng = np.random.default_rng(3)
    c = rng.random((20, 2))
    t = rng.permutation(20)
    assert tour_length(c, t) == pytest.approx(naive_length(c, t))
