from __future__ import annotations

import numpy as np
import pytest

from agent.stl import parse, violations


def test_runs_of_a_violated_always():
    phi = parse("G[0,inf](speed_kph < 5)")
    speed = np.array([1, 6, 7, 1, 1, 8, 1], float)
    segs = violations(phi, {"speed_kph": speed}, 0.5)
    assert [(s.t_start, s.t_end, s.worst_rho) for s in segs] == [(0.5, 1.0, -2.0), (2.5, 2.5, -3.0)]
    assert str(segs[0].subformula) == "speed_kph < 5"


def test_sidewalk_segment():
    phi = parse("G[0,inf](sidewalk -> F[0,2](!sidewalk))")
    s = np.array([0, 1, 1, 1, 1, 0, 0], float)
    segs = violations(phi, {"sidewalk": s}, 1.0)
    # on the sidewalk from t=1 to t=4: at t=1 and t=2 the exit within 2 s is not possible
    assert [(v.t_start, v.t_end) for v in segs] == [(1.0, 2.0)]
    assert segs[0].worst_rho == pytest.approx(-0.5)


def test_conjunction_reports_each_part():
    phi = parse("G[0,inf](x < 1) & G[0,inf](y < 1)")
    segs = violations(phi, {"x": [0, 2, 0], "y": [3, 0, 0]}, 1.0)
    assert [(v.t_start, v.t_end) for v in segs] == [(0.0, 0.0), (1.0, 1.0)]


def test_satisfied_trace_has_no_violations():
    assert violations(parse("G[0,inf](x < 1)"), {"x": [0.0, 0.5]}, 1.0) == []
