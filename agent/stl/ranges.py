"""Static robustness ranges: an interval containing a formula's value at any index of any
trace whose signals stay in their declared ranges (unknown signals range over all reals).

The online monitor uses these for values it has not seen yet.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from .syntax import (
    Always,
    And,
    Const,
    Eventually,
    Formula,
    Implies,
    Not,
    Or,
    Pred,
    Until,
    subformulas,
    window_samples,
)

INF = math.inf
Interval = tuple[float, float]
FULL: Interval = (-INF, INF)


def pred_range(f: Pred, ranges: Mapping[str, Interval]) -> Interval:
    lo = hi = 0.0
    for name, coef in f.terms:
        a, b = ranges.get(name, FULL)
        x, y = coef * a, coef * b
        lo += min(x, y)
        hi += max(x, y)
    c = f.threshold
    if f.op in ("<", "<="):
        return (c - hi, c - lo)
    if f.op in (">", ">="):
        return (lo - c, hi - c)
    near = 0.0 if lo <= c <= hi else min(abs(lo - c), abs(hi - c))
    return (-max(abs(lo - c), abs(hi - c)), -near)


def static_ranges(
    phi: Formula, ranges: Mapping[str, Interval], dt: float
) -> dict[Formula, Interval]:
    out: dict[Formula, Interval] = {}
    for f in subformulas(phi):
        out[f] = _range(f, out, ranges, dt)
    return out


def _range(
    f: Formula, out: Mapping[Formula, Interval], ranges: Mapping[str, Interval], dt: float
) -> Interval:
    if isinstance(f, Const):
        v = INF if f.value else -INF
        return (v, v)
    if isinstance(f, Pred):
        return pred_range(f, ranges)
    if isinstance(f, Not):
        lo, hi = out[f.arg]
        return (-hi, -lo)
    if isinstance(f, (And, Or, Implies)):
        a = out[f.left]
        if isinstance(f, Implies):
            a = (-a[1], -a[0])
        b = out[f.right]
        if isinstance(f, And):
            return (min(a[0], b[0]), min(a[1], b[1]))
        return (max(a[0], b[0]), max(a[1], b[1]))
    if isinstance(f, (Always, Eventually)):
        lo_k, _ = window_samples(f.lo, f.hi, dt)
        c_lo, c_hi = out[f.arg]
        if lo_k > 0:  # the window may be empty at the end of the trace
            return (c_lo, INF) if isinstance(f, Always) else (-INF, c_hi)
        return (c_lo, c_hi)
    if isinstance(f, Until):
        lo_k, _ = window_samples(f.lo, f.hi, dt)
        b_lo, b_hi = out[f.right]
        return (b_lo if lo_k == 0 else -INF, b_hi)
    raise TypeError(f"not an STL formula: {f!r}")
