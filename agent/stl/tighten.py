"""Time tightening: a formula whose deadlines come earlier and whose durations last longer.

Screening judges a planned trajectory, but the vehicle follows it late (PX4's velocity loop
lags the reference by its response time) and the belief's events come late or early (a stop
sign mapped 0.3 m off puts "the sign is in range" 0.3 s off at 1 m/s). A route screened
against `F[0,5] stopped` can then stop 5.3 s after the true event. `tighten(phi, m)` moves
every bound by `m` seconds in the direction that makes the formula harder to satisfy:
under positive polarity `F[a,b]` and `U[a,b]` become `[a, b - m]` (the event must come
sooner) and a bounded `G[a,b]` becomes `[a, b + m]` (it must hold longer); under negation
(the antecedent of `->` included) the other way. Each step only shrinks an existential
window or grows a universal one, so the tightened robustness is never above the original's
at any sample (tested with hypothesis): a trace satisfying the tightened formula satisfies
the rule. Unbounded windows stay as they are.
"""

from __future__ import annotations

import math

from .syntax import Always, And, Const, Eventually, Formula, Implies, Not, Or, Pred, Until


def tighten(phi: Formula, margin_s: float) -> Formula:
    """`phi` with its time bounds moved by `margin_s` (>= 0) against the trace."""
    if not (math.isfinite(margin_s) and margin_s >= 0):
        raise ValueError(f"margin must be a finite number >= 0, got {margin_s}")
    if margin_s == 0:
        return phi
    return _t(phi, margin_s, True)


def _sooner(lo: float, hi: float, m: float, positive: bool) -> float:
    """Upper bound of an existential window (F, U): earlier when positive, later if not."""
    if math.isinf(hi):
        return hi
    return max(lo, hi - m) if positive else hi + m


def _longer(lo: float, hi: float, m: float, positive: bool) -> float:
    """Upper bound of a universal window (G): longer when positive, shorter if not."""
    if math.isinf(hi):
        return hi
    return hi + m if positive else max(lo, hi - m)


def _t(f: Formula, m: float, pos: bool) -> Formula:
    if isinstance(f, (Const, Pred)):
        return f
    if isinstance(f, Not):
        return Not(_t(f.arg, m, not pos))
    if isinstance(f, And):
        return And(_t(f.left, m, pos), _t(f.right, m, pos))
    if isinstance(f, Or):
        return Or(_t(f.left, m, pos), _t(f.right, m, pos))
    if isinstance(f, Implies):
        return Implies(_t(f.left, m, not pos), _t(f.right, m, pos))
    if isinstance(f, Always):
        return Always(_t(f.arg, m, pos), f.lo, _longer(f.lo, f.hi, m, pos))
    if isinstance(f, Eventually):
        return Eventually(_t(f.arg, m, pos), f.lo, _sooner(f.lo, f.hi, m, pos))
    if isinstance(f, Until):
        return Until(_t(f.left, m, pos), _t(f.right, m, pos), f.lo, _sooner(f.lo, f.hi, m, pos))
    raise TypeError(f"not a formula: {f!r}")
