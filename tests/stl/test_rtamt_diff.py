"""Differential tests: our offline robustness against rtamt's discrete-time offline monitor."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings

from agent.stl import parse, robustness

from .strategies import SIGNALS, formulas, to_rtamt, traces

rtamt = pytest.importorskip("rtamt")


def rtamt_offline(text: str, trace: dict[str, list[float]]) -> np.ndarray:
    spec = rtamt.StlDiscreteTimeSpecification()
    for s in SIGNALS:
        spec.declare_var(s, "float")
    spec.set_sampling_period(1, "s", 0.1)
    spec.spec = text
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        spec.parse()
        n = len(trace["x"])
        data = {"time": [float(i) for i in range(n)], **trace}
        out = spec.evaluate(data)
    return np.array([v for _, v in out], dtype=float)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(phi=formulas(4), trace=traces())
def test_offline_matches_rtamt(phi, trace):
    try:
        text = to_rtamt(phi)
    except ValueError:
        assume(False)
    ours = robustness(phi, trace, dt=1.0)
    ref = rtamt_offline(text, trace)
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    "text",
    [
        "G[0,inf](sidewalk -> F[0,5](!sidewalk))",
        "G[0,inf](speed_kph < 5)",
        "G[0,inf](stop_obs -> (F[0,5](speed_kph < 2) & F[0,5](speed_kph < 0.2)))",
        "G[0,inf](at_stop -> G[0,3](speed_kph == 0))",
        "(speed_kph < 2) U[1,3] sidewalk",
    ],
)
def test_paper_rules_match_rtamt_at_dt_0_1(text):
    """The rule shapes at the agent's dt = 0.1 s (interval bounds in seconds)."""
    rng = np.random.default_rng(7)
    n = 400
    trace = {
        "speed_kph": rng.uniform(0, 6, n).round(1),
        "sidewalk": (rng.random(n) < 0.6).astype(float),
        "stop_obs": (rng.random(n) < 0.1).astype(float),
        "at_stop": (rng.random(n) < 0.05).astype(float),
    }
    phi = parse(text)
    ours = robustness(phi, trace, dt=0.1)
    spec = rtamt.StlDiscreteTimeSpecification()
    for s in trace:
        spec.declare_var(s, "float")
    spec.set_sampling_period(100, "ms", 0.1)
    rt = (
        text.replace("G[0,inf]", "always")
        .replace("G[", "always[")
        .replace("F[", "eventually[")
        .replace("U[", "until[")
        .replace("!", "not ")
        .replace("&", "and")
        .replace("->", "implies")
        .replace("sidewalk", "(sidewalk > 0.5)")
        .replace("stop_obs", "(stop_obs > 0.5)")
        .replace("at_stop", "(at_stop > 0.5)")
    )
    spec.spec = rt
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        spec.parse()
        data = {
            "time": [round(0.1 * i, 10) for i in range(n)],
            **{k: v.tolist() for k, v in trace.items()},
        }
        ref = np.array([v for _, v in spec.evaluate(data)])
    np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9)
