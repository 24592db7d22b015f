"""Online monitor on deep formulas and long traces: finish() == offline, compiled ==
reference at every prefix, memory bounded by the windows."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from agent.stl import Always, Eventually, OnlineMonitor, parse, robustness, unbounded_memory
from agent.stl.compiled import supports
from agent.stl.syntax import horizon_samples

from .strategies import formulas, traces

DT = 0.1
# depth up to 4, windows up to 30 samples (3 s at 0.1 s), traces up to 200 samples
DEEP = formulas(4, lo_max=10, width_max=20, scale=DT)
# a bounded window at the root over a temporal child: its window closes long before the end
_WIN = st.tuples(st.integers(0, 10), st.integers(0, 20)).map(
    lambda t: (round(t[0] * DT, 9), round(sum(t) * DT, 9))
)
ROOTED = st.builds(
    lambda op, a, w: op(a, *w),
    st.sampled_from([Always, Eventually]),
    formulas(3, until=False, unbounded=False, lo_max=10, width_max=20, scale=DT).filter(
        lambda f: horizon_samples(f, DT) > 0
    ),
    _WIN,
)


def _samples(trace: dict[str, list[float]]) -> list[dict[str, float]]:
    n = len(next(iter(trace.values())))
    return [{s: trace[s][k] for s in trace} for k in range(n)]


def test_finish_of_nested_bounded_windows_regression() -> None:
    """Found by random testing: the last update was exact (-0.9), finish() returned -inf
    (an empty window of the cone read the ring through a negative slice)."""
    phi = parse("G[0.4,2.4](F[0.7,2.7]((b >= -0.02)))")
    rng = np.random.default_rng(3)
    b = rng.normal(size=58)
    b[10:40] = -0.92
    off = float(robustness(phi, {"b": b}, DT)[0])
    for compiled in (True, False):
        mon = OnlineMonitor(phi, DT, compiled=compiled)
        for x in b:
            v = mon.update({"b": float(x)})
        assert v.lower == v.upper == off
        assert mon.finish() == off == pytest.approx(-0.9)


def _trace_near_horizon(phi, data) -> dict[str, list[float]]:
    """Up to 200 samples; half the time between one and three horizons of `phi` long, where
    windows close before the trace ends (the regression above needs that)."""
    h = horizon_samples(phi, DT)
    if math.isfinite(h) and h > 0 and data.draw(st.booleans()):
        n = data.draw(st.integers(int(h), min(int(3 * h) + 30, 200)))
        return data.draw(traces(n, n))
    return data.draw(traces(1, 200))


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(phi=DEEP | ROOTED, data=st.data())
def test_deep_formulas_long_traces_finish_is_offline(phi, data) -> None:
    trace = _trace_near_horizon(phi, data)
    final = float(robustness(phi, trace, DT)[0])
    mon = OnlineMonitor(phi, DT)
    for s in _samples(trace):
        v = mon.update(s)
        assert v.lower <= final <= v.upper
    assert mon.finish() == final


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(phi=formulas(4, until=False, lo_max=10, width_max=20, scale=DT) | ROOTED, data=st.data())
def test_compiled_equals_reference_at_every_prefix(phi, data) -> None:
    trace = _trace_near_horizon(phi, data)
    assume(supports(phi))  # the formulas the compiled path takes (no U)
    fast = OnlineMonitor(phi, DT, compiled=True)
    ref = OnlineMonitor(phi, DT, compiled=False)
    for k, s in enumerate(_samples(trace)):
        a, b = fast.update(s), ref.update(s)
        assert (a.lower, a.upper, a.status) == (b.lower, b.upper, b.status), (k, a, b)
    assert fast.finish() == ref.finish()


@pytest.mark.parametrize(
    "text",
    [
        "G[0,inf](speed_kph < 5)",
        "G[0,inf](dist_o_m >= 2)",
        "G[0,inf](sidewalk -> F[0,3](!sidewalk))",
        "G[0,inf](stop_obs -> (F[0,5](speed_kph < 2) & F[0,5](speed_kph < 0.2)))",
        "G[0,inf](at_stop -> G[0,3](speed_kph < 0.2))",
        "G[0,inf]((speed_kph < 2) U[0,3] sidewalk)",
    ],
)
def test_memory_after_a_million_updates_equals_memory_after_ten_thousand(text: str) -> None:
    phi = parse(text)
    assert unbounded_memory(phi) is None
    probs = {"sidewalk": (0.0, 1.0), "stop_obs": (0.0, 1.0), "at_stop": (0.0, 1.0)}
    mon = OnlineMonitor(phi, DT, ranges=probs)
    rng = np.random.default_rng(0)
    names = mon.signals
    block = {n: (rng.random(10_000) * (1 if n in probs else 6)).tolist() for n in names}
    peaks = []  # the most values held at any point of the first and of the last 10^4
    for rep in range(100):
        watch = rep in (0, 99)
        peak = 0
        for k in range(10_000):
            mon.update({n: block[n][k] for n in names})
            if watch:
                peak = max(peak, mon.stored_values())
        if watch:
            peaks.append(peak)
    assert mon.samples == 1_000_000
    assert peaks[0] == peaks[1] > 0


@pytest.mark.parametrize(
    "text, culprit",
    [
        ("sidewalk U[0,inf] grass", "(sidewalk > 0.5 U[0,inf] grass > 0.5)"),
        ("G[0,5](F[0,inf](x > 0))", "F[0,inf](x > 0)"),
        ("G[0,inf](x > 0 -> G[0,inf](y > 0))", "G[0,inf](y > 0)"),
    ],
)
def test_unbounded_memory_is_named(text: str, culprit: str) -> None:
    hit = unbounded_memory(parse(text))
    assert hit is not None and str(hit) == culprit
    mon = OnlineMonitor(parse(text), DT)
    for k in range(2000):
        mon.update({"x": math.sin(k), "y": 1.0, "sidewalk": 1.0, "grass": 0.0})
    assert mon.stored_values() >= 1000  # what the refusal protects against: it grows


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(phi=formulas(4, until=False, lo_max=10, width_max=20, scale=DT), data=st.data())
def test_compiled_pending_bounds_equal_the_numpy_reference(phi, data) -> None:
    """The compiled plan's bounds at every node equal the numpy closures' (the code before
    it, `pending_reference`), for random formulas over random sample suffixes."""
    from collections import deque

    from agent.stl.pending import PendingBounds
    from agent.stl.ranges import static_ranges
    from agent.stl.syntax import subformulas

    from .pending_reference import reference_bounds
    from .strategies import SIGNALS

    ranges = {"x": (-5.0, 5.0), "y": (-5.0, 5.0), "z": (-5.0, 5.0)}
    if data.draw(st.booleans()):
        ranges["y"] = (-math.inf, math.inf)
    rng = static_ranges(phi, ranges, DT)
    names = list(SIGNALS)
    cap = data.draw(st.integers(1, 60))
    n_total = data.draw(st.integers(1, 120))
    values = data.draw(st.lists(st.floats(-5, 5, allow_nan=False), min_size=3 * n_total,
                                max_size=3 * n_total))  # fmt: skip
    ring: deque[tuple[float, ...]] = deque(maxlen=cap)
    targets = list(subformulas(phi))
    pend = PendingBounds(targets, rng, names, ring, DT)
    for m in range(1, n_total + 1):
        ring.append(tuple(values[3 * (m - 1) : 3 * m]))
        if m % data.draw(st.integers(1, 4)) and m != n_total:
            continue  # asked at some sample counts only: the ring is synced across gaps
        rows = np.array(list(ring))
        for f in targets:
            lo, hi, start = pend.get(f, m)
            want_lo, want_hi = reference_bounds(f, rng, names, rows, DT)
            assert start == m - len(rows)
            assert lo.tolist() == want_lo.tolist() and hi.tolist() == want_hi.tolist(), str(f)
