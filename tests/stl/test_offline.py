"""Offline robustness: hand-computed values per operator, trace ends, edge cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent.stl import SignalError, parse, robustness


def rho(text, dt=1.0, **sig):
    return robustness(parse(text), {k: np.asarray(v, float) for k, v in sig.items()}, dt)


def test_predicates():
    np.testing.assert_array_equal(rho("x < 3", x=[1, 4]), [2, -1])
    np.testing.assert_array_equal(rho("x >= 3", x=[1, 4]), [-2, 1])
    np.testing.assert_array_equal(rho("speed == 0", speed=[0, 2, -3]), [0, -2, -3])
    np.testing.assert_array_equal(rho("p", p=[0.9, 0.2]), [0.4, -0.3])
    np.testing.assert_array_equal(rho("x - 2*y < 1", x=[3, 0], y=[1, 1]), [0, 3])


def test_boolean_operators():
    np.testing.assert_array_equal(rho("!(x < 3)", x=[1]), [-2])
    np.testing.assert_array_equal(rho("x < 3 & y > 0", x=[1, 1], y=[5, -1]), [2, -1])
    np.testing.assert_array_equal(rho("x < 3 | y > 0", x=[5, 5], y=[1, -1]), [1, -1])
    np.testing.assert_array_equal(rho("x > 0 -> y > 0", x=[1, -2], y=[-1, -1]), [-1, 2])
    assert rho("true", x=[0])[0] == math.inf and rho("false", x=[0])[0] == -math.inf


def test_windows_cut_at_trace_end():
    np.testing.assert_array_equal(rho("F[0,2](x > 0)", x=[-1, -2, 3, -4]), [3, 3, 3, -4])
    np.testing.assert_array_equal(rho("G[1,2](x > 0)", x=[5, 1, 2, 3]), [1, 2, 3, math.inf])
    np.testing.assert_array_equal(rho("F[1,2](x > 0)", x=[5, 1, 2, 3]), [2, 3, 3, -math.inf])
    np.testing.assert_array_equal(rho("G[0,inf](x > 0)", x=[3, 1, 2]), [1, 1, 2])


def test_seconds_and_dt():
    # F[0,0.2] at dt 0.1 covers 3 samples
    np.testing.assert_array_equal(rho("F[0,0.2](x > 0)", dt=0.1, x=[-1, -1, 2, -3]), [2, 2, 2, -3])


def test_until_rtamt_convention():
    # a must hold from t up to just before b's sample
    r = rho("a > 0 U[0,2] b > 0", a=[1, -5, 1], b=[-1, 2, -1])
    # t0: j=0 min(b0)=-1; j=1 min(2, a0=1)=1; j=2 min(-1,...)=-1 -> 1
    assert r[0] == 1
    assert r[1] == 2  # j=1: b1 itself, no a needed
    assert r[2] == -1


def test_nested_temporal():
    r = rho("G[0,1](F[0,1](x > 0))", x=[-1, 2, -3, -4])
    # F: [2, 2, -3, -4]; G over 2: [2, -3, -4, -4]
    np.testing.assert_array_equal(r, [2, -3, -4, -4])


def test_empty_and_one_sample_traces():
    assert rho("G[0,5](x < 1)", x=[]).shape == (0,)
    np.testing.assert_array_equal(rho("G[0,5](x < 1)", x=[0.5]), [0.5])
    np.testing.assert_array_equal(rho("F[1,5](x < 1)", x=[0.5]), [-math.inf])


def test_window_length_beyond_trace():
    np.testing.assert_array_equal(rho("F[0,500](x > 0)", x=[1, 5, 2]), [5, 5, 2])


def test_signal_errors():
    phi = parse("x < 1 & y < 1")
    with pytest.raises(SignalError, match="missing"):
        robustness(phi, {"x": [1.0]}, 1.0)
    with pytest.raises(SignalError, match="samples"):
        robustness(phi, {"x": [1.0], "y": [1.0, 2.0]}, 1.0)
    with pytest.raises(SignalError, match="NaN"):
        robustness(phi, {"x": [1.0], "y": [float("nan")]}, 1.0)
    with pytest.raises(ValueError, match="dt"):
        robustness(phi, {"x": [1.0], "y": [1.0]}, 0.0)
