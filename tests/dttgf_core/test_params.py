"""build_params checks each value against its field's annotation, strictly, naming the
field and the type expected (issue 18)."""

from __future__ import annotations

import dataclasses
import math
import re
import typing
from typing import Any, Literal

import pytest
from hypothesis import HealthCheck, assume, given
from hypothesis import settings as hsettings
from hypothesis import strategies as st

from dttgf_core.decoders import DECODERS
from dttgf_core.errors import InvalidInputError
from dttgf_core.params import build_params, describe_type, field_types, type_problem
from dttgf_core.subsolvers import SUBSOLVERS

FIELDS = [(kind, cls, f.name) for kind, reg in (("solver_params", SUBSOLVERS),
                                                 ("decoder_params", DECODERS))
          for name in reg.names() if (cls := reg.params_class(name)) is not None
          for f in dataclasses.fields(cls)]
VALUES = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6),
                   st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8),
                   st.lists(st.integers(), max_size=2),
                   st.dictionaries(st.text(max_size=2), st.integers(), max_size=1))


def fits(tp: Any, v: object) -> bool:
    """What JSON-typed strictness means, spelled out independently of params.py."""
    args = typing.get_args(tp) if typing.get_origin(tp) in (typing.Union, type(int | str)) \
        else (tp,)
    for a in args:
        if typing.get_origin(a) is Literal:
            if any(type(v) is type(x) and v == x for x in typing.get_args(a)):
                return True
        elif a is type(None):
            if v is None:
                return True
        elif a is bool:
            if isinstance(v, bool):
                return True
        elif a is int:
            if type(v) is int:
                return True
        elif a is float:
            if type(v) in (int, float) and math.isfinite(v):  # type: ignore[arg-type]
                return True
        elif a is str and isinstance(v, str):
            return True
    return False


@pytest.mark.parametrize(("kind", "cls", "name"), FIELDS,
                         ids=[f"{c.__name__}.{n}" for _, c, n in FIELDS])
@given(value=VALUES)
@hsettings(max_examples=40, deadline=None)
def test_a_value_of_the_wrong_type_is_named(kind: str, cls: type, name: str,
                                            value: object) -> None:
    tp = field_types(cls)[name]
    assume(not fits(tp, value))
    with pytest.raises(InvalidInputError) as err:
        build_params(cls, kind, {name: value})
    assert err.value.field == f"{kind}.{name}"
    assert err.value.message.startswith("expected "), err.value.message


def own_values(cls: type, name: str) -> list[object]:
    """The field's default and the members of its Literals: values of its type that the
    general strategy would rarely draw."""
    tp = field_types(cls)[name]
    out = [next(f.default for f in dataclasses.fields(cls) if f.name == name)]
    for a in typing.get_args(tp) or (tp,):
        if typing.get_origin(a) is Literal:
            out += list(typing.get_args(a))
    return out


@pytest.mark.parametrize(("kind", "cls", "name"), FIELDS,
                         ids=[f"{c.__name__}.{n}" for _, c, n in FIELDS])
@given(data=st.data())
@hsettings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
def test_a_value_of_the_right_type_passes_the_type_check(kind: str, cls: type, name: str,
                                                         data: st.DataObject) -> None:
    tp = field_types(cls)[name]
    value = data.draw(st.one_of(VALUES, st.sampled_from(own_values(cls, name))))
    assume(fits(tp, value))
    assert type_problem(tp, value) is None
    try:
        build_params(cls, kind, {name: value})
    except InvalidInputError as exc:
        # The dataclass's own range checks may still refuse it, naming the field, or, for
        # a check across two fields (MCTS's min_candidates <= candidates), naming the other
        # one with this one in the message.
        assert not exc.message.startswith("expected "), exc.message
        other = exc.field.removeprefix(f"{kind}.")
        assert exc.field == f"{kind}.{name}" or (
            other in field_types(cls) and re.search(rf"\b{name}\b", exc.message)), exc


def test_messages_name_the_type() -> None:
    from dttgf_core.decoders.ls import LSParams
    from dttgf_core.decoders.mcts import MCTSParams

    with pytest.raises(InvalidInputError, match=r"^decoder_params\.k: expected an integer, "
                       r"got 'five'$"):
        build_params(LSParams, "decoder_params", {"k": "five"})
    assert describe_type(field_types(MCTSParams)["patience"]) == \
        "an integer, 'auto' or null"
    assert describe_type(field_types(LSParams)["candidates"]) == \
        "one of 'alpha', 'heatmap', 'knn'"
    # An int is fine for a float; a bool is not an int; a float is not an int.
    assert build_params(LSParams, "decoder_params", {"accept": 1}).accept == 1
    for bad in (True, 5.0, "5"):
        with pytest.raises(InvalidInputError):
            build_params(LSParams, "decoder_params", {"k": bad})
    with pytest.raises(InvalidInputError, match="finite"):
        build_params(LSParams, "decoder_params", {"accept": math.inf})
