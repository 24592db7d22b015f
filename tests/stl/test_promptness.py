"""Promptness oracle: the online verdict is decided as soon as it is certain.

At each prefix the tightest bounds on the final robustness are the extremes over every
continuation within the signals' declared ranges (including ending now). For monotone
formulas (no negation, predicates increasing in their signal) of bounded horizon H, the
extremes of a continuation of a given length are reached by holding every signal at its
range end, and lengths past H change nothing: a brute force over lengths 0..H is exact.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agent.stl import Always, And, Eventually, Implies, OnlineMonitor, Or, Pred, robustness
from agent.stl.syntax import horizon_samples

DT = 1.0
LO, HI = -2.0, 2.0
RANGES = {"x": (LO, HI), "y": (LO, HI)}

_iv = st.tuples(st.integers(0, 3), st.integers(0, 4)).map(lambda t: (float(t[0]), float(sum(t))))
_pred = st.builds(
    lambda n, op, c: Pred(((n, 1.0),), op, float(c)),
    st.sampled_from(["x", "y"]),
    st.sampled_from([">", ">="]),
    st.integers(-2, 2),
)
_bool = st.recursive(_pred, lambda ch: st.builds(And, ch, ch) | st.builds(Or, ch, ch), max_leaves=3)
_window = st.builds(lambda a, i: Always(a, *i), _bool, _iv) | st.builds(
    lambda a, i: Eventually(a, *i), _bool, _iv
)
# temporal operators over Boolean combinations of predicates, combined by & and |
FLAT = st.recursive(
    _window | _pred, lambda ch: st.builds(And, ch, ch) | st.builds(Or, ch, ch), max_leaves=4
)
NESTED = st.recursive(
    _pred,
    lambda ch: st.one_of(
        st.builds(And, ch, ch),
        st.builds(Or, ch, ch),
        st.builds(lambda a, i: Always(a, *i), ch, _iv),
        st.builds(lambda a, i: Eventually(a, *i), ch, _iv),
    ),
    max_leaves=6,
)


def oracle(phi, prefix: dict[str, list[float]], horizon: int) -> tuple[float, float]:
    k = len(prefix["x"])
    lo, hi = math.inf, -math.inf
    for c in range(max(horizon + 1 - k, 0) + 1):
        for fill, agg in ((LO, "lo"), (HI, "hi")):
            tr = {n: np.array(v + [fill] * c) for n, v in prefix.items()}
            r = float(robustness(phi, tr, DT)[0])
            if agg == "lo":
                lo = min(lo, r)
            else:
                hi = max(hi, r)
    return lo, hi


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    phi=FLAT,
    values=st.lists(st.tuples(st.integers(-2, 2), st.integers(-2, 2)), min_size=1, max_size=14),
    compiled=st.booleans(),
)
def test_status_is_decided_exactly_when_certain(phi, values, compiled) -> None:
    h = int(horizon_samples(phi, DT))
    mon = OnlineMonitor(phi, DT, ranges=RANGES, compiled=compiled)
    prefix: dict[str, list[float]] = {"x": [], "y": []}
    for k, (x, y) in enumerate(values):
        prefix["x"].append(float(x))
        prefix["y"].append(float(y))
        v = mon.update({"x": float(x), "y": float(y)})
        lo, hi = oracle(phi, prefix, h)
        assert v.lower <= lo and hi <= v.upper, (k, v, (lo, hi))  # sound
        certain = "violated" if hi < 0 else "satisfied" if lo > 0 else "undecided"
        assert v.status == certain, (k, v, (lo, hi))  # prompt, and never early


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    phi=NESTED,
    values=st.lists(st.tuples(st.integers(-2, 2), st.integers(-2, 2)), min_size=1, max_size=14),
    compiled=st.booleans(),
)
def test_nested_status_is_decided_exactly_when_certain(phi, values, compiled) -> None:
    """Temporal operators under temporal operators: the pending inner values are bounded by
    what has been seen of their windows (`pending.py`), not by their static ranges."""
    test_status_is_decided_exactly_when_certain.hypothesis.inner_test(phi, values, compiled)


def test_nested_window_decides_at_the_sample_that_makes_it_certain() -> None:
    """`G[0,0](G[0,1](x > 0))` after x = -1: every continuation gives at most -1, so the
    verdict is `violated` at that sample (it was undecided until the next one while the
    inner window's value was bounded by its static range)."""
    phi = Always(Always(Pred((("x", 1.0),), ">", 0.0), 0.0, 1.0), 0.0, 0.0)
    lo, hi = oracle(phi, {"x": [-1.0], "y": [0.0]}, 1)
    assert hi == -1.0
    for compiled in (True, False):
        mon = OnlineMonitor(phi, DT, ranges=RANGES, compiled=compiled)
        v = mon.update({"x": -1.0, "y": 0.0})
        assert (v.status, v.upper) == ("violated", -1.0)


def test_stop_rule_is_violated_when_the_vehicle_moves_at_the_stop() -> None:
    """R4.2's shape, `G(at_stop -> G[0,3] stopped)`: moving at the stop is a violation at
    that sample, not 3 s later when the inner window closes."""
    at, stopped = Pred((("x", 1.0),), ">", 0.0), Pred((("y", 1.0),), ">", 0.0)
    phi = Always(Implies(at, Always(stopped, 0.0, 3.0)), 0.0, math.inf)
    for compiled in (True, False):
        mon = OnlineMonitor(phi, DT, ranges=RANGES, compiled=compiled)
        assert mon.update({"x": -1.0, "y": -1.0}).status == "undecided"
        assert mon.update({"x": 1.0, "y": 1.0}).status == "undecided"
        v = mon.update({"x": -1.0, "y": -1.0})  # still inside the pause after the stop
        assert (v.status, v.upper) == ("violated", -1.0)
