"""Parser: precedence, definitions, round trip, errors with columns, fuzzing."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.stl import (
    Always,
    And,
    Eventually,
    Implies,
    Not,
    Or,
    Pred,
    STLSyntaxError,
    Until,
    parse,
)

from .strategies import formulas

P = lambda n: Pred(((n, 1.0),), ">", 0.5)  # noqa: E731


def test_precedence_tightest_first():
    assert parse("!a & b") == And(Not(P("a")), P("b"))
    assert parse("a | b & c") == Or(P("a"), And(P("b"), P("c")))
    assert parse("a -> b -> c") == Implies(P("a"), Implies(P("b"), P("c")))
    assert parse("a & b U[0,1] c") == And(P("a"), Until(P("b"), P("c"), 0, 1))
    assert parse("G[0,2] a & b") == And(Always(P("a"), 0, 2), P("b"))
    assert parse("F[0,inf](a)") == Eventually(P("a"), 0, float("inf"))


def test_definitions_are_substituted():
    defs = {"slow": "speed_kph < 2", "stopped": "speed_kph < 0.2", "both": "slow & stopped"}
    phi = parse("G[0,inf](stop_obs -> F[0,5] both)", defs)
    inner = And(Pred((("speed_kph", 1.0),), "<", 2.0), Pred((("speed_kph", 1.0),), "<", 0.2))
    assert phi == Always(Implies(P("stop_obs"), Eventually(inner, 0, 5)), 0, float("inf"))


def test_definition_cycle_is_an_error():
    with pytest.raises(STLSyntaxError, match="cycle"):
        parse("a", {"a": "b", "b": "a"})


def test_definition_used_as_signal_is_an_error():
    with pytest.raises(STLSyntaxError, match="definition"):
        parse("slow < 3", {"slow": "speed_kph < 2"})


@pytest.mark.parametrize(
    ("text", "column"),
    [("G[0,5]", 7), ("x < ", 4), ("(x & y", 7), ("x $ 1", 3), ("G[3,1] x", 2), ("F[0,5)(x)", 6)],
)
def test_errors_carry_a_column(text, column):
    with pytest.raises(STLSyntaxError) as e:
        parse(text)
    assert e.value.column == column
    assert "column" in str(e.value)


@settings(max_examples=300, deadline=None)
@given(formulas(4))
def test_round_trip(phi):
    assert parse(str(phi)) == phi


@settings(max_examples=500, deadline=None)
@given(st.text(alphabet="GFU!&|->()[],.0123456789 xyinftrue<=", max_size=30))
def test_fuzz_never_raises_anything_else(text):
    try:
        parse(text)
    except STLSyntaxError as e:
        assert e.column >= 1


@settings(max_examples=300, deadline=None)
@given(st.text(max_size=40))
def test_fuzz_arbitrary_unicode(text):
    try:
        parse(text)
    except STLSyntaxError as e:
        assert e.column >= 1
