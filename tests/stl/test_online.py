"""Online monitor: bounds always contain the final offline value; finish equals offline."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from agent.stl import OnlineMonitor, SignalError, parse, robustness

from .strategies import formulas, traces

ORDER = {"undecided": 0, "violated": 1, "satisfied": 1}


def _check(phi, trace, dt, ranges=None, compiled=True):
    n = len(next(iter(trace.values())))
    final = robustness(phi, trace, dt)[0]
    mon = OnlineMonitor(phi, dt, ranges=ranges, compiled=compiled)
    prev = "undecided"
    prev_lo, prev_hi = -math.inf, math.inf
    for k in range(n):
        v = mon.update({s: trace[s][k] for s in trace})
        assert v.lower <= final <= v.upper, (k, v, final)
        assert v.lower >= prev_lo and v.upper <= prev_hi
        if prev != "undecided":
            assert v.status == prev
        prev, prev_lo, prev_hi = v.status, v.lower, v.upper
        if v.status == "violated":
            assert final < 0
        if v.status == "satisfied":
            assert final > 0
    assert mon.finish() == final


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "reference"])
@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(phi=formulas(4), trace=traces(1, 40))
def test_bounds_contain_final_and_finish_is_offline(compiled, phi, trace):
    _check(phi, trace, 1.0, compiled=compiled)


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "reference"])
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(phi=formulas(3), trace=traces(1, 30))
def test_bounds_with_declared_ranges(compiled, phi, trace):
    _check(phi, trace, 1.0, ranges={s: (-5.0, 5.0) for s in ("x", "y", "z")}, compiled=compiled)


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(phi=formulas(3), trace=traces(60, 120))
def test_long_traces_past_the_ring_buffer(phi, trace):
    """Traces longer than every horizon exercise the compiled monitor's ring-buffer finish."""
    _check(phi, trace, 1.0)


def test_compiled_path_covers_the_paper_rules():
    for text in [
        "G[0,inf](speed_kph < 5)",
        "G[0,inf](sidewalk -> F[0,5](!sidewalk))",
        "G[0,inf](stop_obs -> (F[0,5](speed_kph < 2) & F[0,5](speed_kph < 0.2)))",
        "G[0,inf](at_stop -> G[0,3](speed_kph < 0.2))",
    ]:
        assert OnlineMonitor(parse(text), 0.1).compiled


def test_speed_limit_violated_at_the_offending_sample():
    phi = parse("G[0,inf](speed_kph < 5)")
    mon = OnlineMonitor(phi, 0.1)
    speeds = [1, 2, 3, 4.9, 5.2, 1]
    statuses = [mon.update({"speed_kph": s}).status for s in speeds]
    assert statuses.index("violated") == 4
    assert mon.verdict.upper == pytest.approx(-0.2)


def test_sidewalk_exit_violated_when_five_seconds_have_elapsed():
    phi = parse("G[0,inf](sidewalk -> F[0,5](!sidewalk))")
    mon = OnlineMonitor(phi, 0.1, ranges={"sidewalk": (0.0, 1.0)})
    trace = [0.0] * 10 + [1.0] * 100
    first = None
    for k, s in enumerate(trace):
        if mon.update({"sidewalk": s}).status == "violated":
            first = k
            break
    assert first == 10 + 50  # on the sidewalk from sample 10; 5 s = 50 samples later


def test_leaving_the_sidewalk_in_time_is_not_violated():
    phi = parse("G[0,inf](sidewalk -> F[0,5](!sidewalk))")
    mon = OnlineMonitor(phi, 0.1)
    for s in [1.0] * 49 + [0.0] * 10:
        assert mon.update({"sidewalk": s}).status == "undecided"
    assert mon.finish() == pytest.approx(0.5)


def test_bounded_eventually_satisfied_early():
    mon = OnlineMonitor(parse("F[0,10](x > 1)"), 1.0)
    assert mon.update({"x": 0.0}).status == "undecided"
    v = mon.update({"x": 3.0})
    assert v.status == "satisfied" and v.lower == 2.0


@pytest.mark.parametrize("compiled", [True, False])
def test_memory_is_bounded_by_the_window(compiled):
    phi = parse("G[0,inf](sidewalk -> F[0,5](!sidewalk))")
    mon = OnlineMonitor(phi, 0.1, compiled=compiled)
    rng = np.random.default_rng(0)
    for s in (rng.random(20000) < 0.5).astype(float):
        mon.update({"sidewalk": float(s)})
    impl = mon._impl
    if compiled:
        buffers = [v for v in impl._state().values() if hasattr(v, "__len__")] + [impl._ring]
    else:
        buffers = []
        for op in impl._ops:
            for name in ("qa", "qb", "stored", "va", "vb"):
                if hasattr(op, name):
                    buffers.append(getattr(op, name))
            if hasattr(op, "ext"):
                buffers.append(op.ext._mins)
    assert buffers and max(len(b) for b in buffers) <= 51  # the 5 s window at dt 0.1


@pytest.mark.parametrize("compiled", [True, False])
def test_bad_samples_are_rejected(compiled):
    mon = OnlineMonitor(parse("x < 1"), 0.1, ranges={"x": (0.0, 2.0)}, compiled=compiled)
    with pytest.raises(SignalError, match="lacks signal 'x'"):
        mon.update({"y": 1.0})
    with pytest.raises(SignalError, match="not finite"):
        mon.update({"x": float("nan")})
    with pytest.raises(SignalError, match="range"):
        mon.update({"x": 3.0})
    with pytest.raises(SignalError, match="no samples"):
        mon.finish()


@given(st.lists(st.floats(0, 10), min_size=1, max_size=60))
def test_so_far_is_worst_seen_for_always(speeds):
    mon = OnlineMonitor(parse("G[0,inf](speed_kph < 5)"), 0.1)
    for s in speeds:
        mon.update({"speed_kph": s})
    assert mon.so_far == pytest.approx(min(5 - s for s in speeds))


def test_monitors_of_one_formula_share_its_code_and_nothing_else():
    """The generated code is made once per (formula, dt, ranges), ranges given as lists
    included; each monitor keeps its own state: a fresh one judges its own trace."""
    phi = parse("G[0,1](x < 1)")
    a = OnlineMonitor(phi, 0.1, ranges={"x": [0, 5]})
    b = OnlineMonitor(phi, 0.1, ranges={"x": (0.0, 5.0)})
    assert a.compiled and a._impl.source is b._impl.source  # one generation
    for _ in range(12):
        a.update({"x": 3.0})
    assert a.verdict.status == "violated"
    assert b.update({"x": 0.0}).status == "undecided" and b.samples == 1
    with pytest.raises(SignalError, match="range"):
        b.update({"x": 6.0})  # the declared range is in the shared code
    c = OnlineMonitor(phi, 0.2, ranges={"x": (0.0, 5.0)})  # another dt: its own code
    assert [c.update({"x": 0.0}).status for _ in range(6)][-2:] == ["undecided", "satisfied"]
