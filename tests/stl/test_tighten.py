"""Time tightening (`agent.stl.tighten`): screening judges a rule with its deadlines earlier
and its durations longer, so a route that passes it keeps the rule with time to spare."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.stl import parse, robustness
from agent.stl.tighten import tighten

from .strategies import formulas, traces


@settings(max_examples=300, deadline=None)
@given(formulas(max_depth=3), traces(), st.integers(1, 3))
def test_tightened_robustness_is_never_above_the_rules(phi, trace, margin_k):
    """At every sample: a trace that satisfies the tightened formula satisfies the rule."""
    sig = {k: np.array(v) for k, v in trace.items()}
    tight = robustness(tighten(phi, float(margin_k)), sig, 1.0)
    orig = robustness(phi, sig, 1.0)
    both = np.isfinite(tight) | np.isfinite(orig)
    assert np.all(tight[both] <= orig[both] + 1e-9), (str(phi), str(tighten(phi, margin_k)))


def test_a_stop_five_seconds_after_the_sign_passes_the_rule_but_not_its_screening():
    phi = parse("G[0,inf](stop_obs > 0.5 -> F[0,5](speed_kph < 0.2))")
    t = np.arange(0, 10, 0.1)
    sig = {"stop_obs": (t >= 1.0).astype(float), "speed_kph": np.where(t < 5.7, 3.0, 0.0)}
    assert robustness(phi, sig, 0.1)[0] > 0  # stopped 4.7 s after the sign: within 5
    assert robustness(tighten(phi, 1.0), sig, 0.1)[0] < 0  # but not within 4
    sig["speed_kph"] = np.where(t < 4.9, 3.0, 0.0)  # stopped 3.9 s after: both hold
    assert robustness(tighten(phi, 1.0), sig, 0.1)[0] > 0


@pytest.mark.parametrize(
    ("text", "tightened"),
    [
        ("G[0,inf](a > 0 -> F[0,5](b > 0))", "G[0,inf](a > 0 -> F[0,4](b > 0))"),
        ("G[0,inf](a > 0 -> G[0,3](b > 0))", "G[0,inf](a > 0 -> G[0,4](b > 0))"),
        # the antecedent of an implication and a negation turn the direction round
        ("F[0,2](a > 0) -> b > 0", "F[0,3](a > 0) -> b > 0"),
        ("!G[0,3](a > 0)", "!G[0,2](a > 0)"),
        ("a > 0 U[1,4] b > 0", "a > 0 U[1,3] b > 0"),
        ("F[2,3](a > 0)", "F[2,2](a > 0)"),  # never below the window's start
        ("G[0,inf](a > 0)", "G[0,inf](a > 0)"),  # unbounded windows stay
    ],
)
def test_each_bound_moves_against_the_trace(text, tightened):
    assert tighten(parse(text), 1.0) == parse(tightened)


def test_zero_margin_is_the_formula_and_a_bad_margin_is_refused():
    phi = parse("F[0,5](a > 0)")
    assert tighten(phi, 0.0) is phi
    for bad in (-1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="margin"):
            tighten(phi, bad)
