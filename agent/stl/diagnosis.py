"""Violation diagnosis: which time intervals make a trace's robustness negative.

For `G[a,b](body)` the answer is the maximal runs of samples in the window where the body is
negative, each with its worst value; a conjunction reports its violated parts; any other
violated formula reports its own evaluation window. Planning repairs only these segments.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .offline import as_trace, evaluate_all
from .syntax import Always, And, Formula, horizon_samples, window_samples


class Violation(NamedTuple):
    t_start: float
    t_end: float
    worst_rho: float
    subformula: Formula


def violations(phi: Formula, signals: Mapping[str, ArrayLike], dt: float) -> list[Violation]:
    """Intervals (seconds, inclusive) responsible for `phi` being violated at time 0."""
    arrays, n = as_trace(phi, signals)
    if n == 0:
        return []
    memo = evaluate_all(phi, arrays, n, dt)
    out: list[Violation] = []
    _diagnose(phi, 0, memo, n, dt, out)
    out.sort(key=lambda v: (v.t_start, v.t_end))
    return out


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Maximal [start, end] index runs where mask is true."""
    if not mask.any():
        return []
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    ends = np.flatnonzero(edges == -1) - 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def _diagnose(
    f: Formula,
    k: int,
    memo: Mapping[Formula, np.ndarray],
    n: int,
    dt: float,
    out: list[Violation],
) -> None:
    if not memo[f][k] < 0:
        return
    if isinstance(f, And):
        _diagnose(f.left, k, memo, n, dt, out)
        _diagnose(f.right, k, memo, n, dt, out)
        return
    if isinstance(f, Always):
        lo, hi = window_samples(f.lo, f.hi, dt)
        start, stop = k + lo, n - 1 if hi is None else min(n - 1, k + hi)
        body = memo[f.arg][start : stop + 1]
        for s, e in _runs(body < 0):
            worst = float(body[s : e + 1].min())
            out.append(Violation((start + s) * dt, (start + e) * dt, worst, f.arg))
        return
    h = horizon_samples(f, dt)
    end = n - 1 if h == float("inf") else min(n - 1, k + int(h))
    out.append(Violation(k * dt, end * dt, float(memo[f][k]), f))
