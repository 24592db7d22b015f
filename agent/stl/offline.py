"""Offline quantitative robustness over whole traces, vectorised with numpy.

Discrete time: sample k is at time k*dt. Windows are cut short at the trace end exactly like
rtamt's discrete-time offline monitor (empty min = +inf, empty max = -inf). Each distinct
sub-formula is evaluated once.
"""

from __future__ import annotations

from collections.abc import Mapping
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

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
    signals_of,
    subformulas,
    window_samples,
)
from .windows import shift, until_unbounded, window_max, window_min


class SignalError(ValueError):
    """Signals that cannot be monitored: missing, wrong shape, unequal lengths, NaN."""


def pred_robustness(op: str, value: Any, threshold: float) -> Any:
    """Robustness of `value op threshold` (value is the predicate's linear expression)."""
    if op in ("<", "<="):
        return threshold - value
    if op in (">", ">="):
        return value - threshold
    return -abs(value - threshold)


def linear_value(p: Pred, signals: Mapping[str, np.ndarray]) -> np.ndarray:
    (name, coef), *rest = p.terms
    acc = signals[name] * coef if coef != 1.0 else signals[name]
    for name, coef in rest:
        acc = acc + (signals[name] * coef if coef != 1.0 else signals[name])
    return acc


def as_trace(phi: Formula, signals: Mapping[str, ArrayLike]) -> tuple[dict[str, np.ndarray], int]:
    """Validate and convert the signals a formula needs into float64 arrays of one length."""
    need = _needed(phi)
    missing = [n for n in need if n not in signals]
    if missing:
        raise SignalError(f"missing signal(s) {missing}; given {sorted(signals)}")
    arrays: dict[str, np.ndarray] = {}
    n: int | None = None
    for name in need:
        arr = np.asarray(signals[name], dtype=np.float64)
        if arr.ndim != 1:
            raise SignalError(f"signal '{name}' must be 1-D, got shape {arr.shape}")
        if n is None:
            n = len(arr)
        elif len(arr) != n:
            raise SignalError(f"signal '{name}' has {len(arr)} samples, others have {n}")
        if np.isnan(arr).any():
            raise SignalError(
                f"signal '{name}' contains NaN at sample {int(np.isnan(arr).argmax())}"
            )
        arrays[name] = arr
    if n is None:
        n = max((len(np.asarray(v)) for v in signals.values()), default=0)
    return arrays, n


@lru_cache(maxsize=1024)
def _needed(phi: Formula) -> list[str]:
    return sorted(signals_of(phi))


@lru_cache(maxsize=1024)
def _plan(phi: Formula, dt: float) -> tuple[tuple[Formula, tuple[int, int | None] | None], ...]:
    """Sub-formulas in evaluation order with their windows in samples: computed once per
    (formula, dt), since this fixed work dominates short traces."""
    out: list[tuple[Formula, tuple[int, int | None] | None]] = []
    for f in subformulas(phi):
        timed = isinstance(f, (Always, Eventually, Until))
        out.append((f, window_samples(f.lo, f.hi, dt) if timed else None))  # type: ignore[union-attr]
    return tuple(out)


def robustness(phi: Formula, signals: Mapping[str, ArrayLike], dt: float) -> np.ndarray:
    """Robustness of `phi` at every sample; `rho[0]` is the robustness of the whole trace."""
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    arrays, n = as_trace(phi, signals)
    return evaluate_all(phi, arrays, n, dt)[phi]


def evaluate_all(
    phi: Formula, arrays: Mapping[str, np.ndarray], n: int, dt: float
) -> dict[Formula, np.ndarray]:
    """Robustness arrays of every distinct sub-formula (shared ones once)."""
    memo: dict[Formula, np.ndarray] = {}
    for f, window in _plan(phi, dt):
        memo[f] = _node(f, memo, arrays, n, window)
    return memo


def _node(
    f: Formula,
    memo: Mapping[Formula, np.ndarray],
    arrays: Mapping[str, np.ndarray],
    n: int,
    window: tuple[int, int | None] | None,
) -> np.ndarray:
    if isinstance(f, Const):
        return np.full(n, np.inf if f.value else -np.inf)
    if isinstance(f, Pred):
        return np.asarray(pred_robustness(f.op, linear_value(f, arrays), f.threshold), dtype=float)
    if isinstance(f, Not):
        return -memo[f.arg]
    if isinstance(f, And):
        return np.minimum(memo[f.left], memo[f.right])
    if isinstance(f, Or):
        return np.maximum(memo[f.left], memo[f.right])
    if isinstance(f, Implies):
        return np.maximum(-memo[f.left], memo[f.right])
    if isinstance(f, Always):
        assert window is not None
        return window_min(memo[f.arg], *window)
    if isinstance(f, Eventually):
        assert window is not None
        return window_max(memo[f.arg], *window)
    if isinstance(f, Until):
        assert window is not None
        return until(memo[f.left], memo[f.right], *window)
    raise TypeError(f"not an STL formula: {f!r}")


def until(a: np.ndarray, b: np.ndarray, lo: int, hi: int | None) -> np.ndarray:
    """rho(a U[lo,hi] b)[k] = max_{j in [k+lo, k+hi]} min(b[j], min a[k..j-1]) (rtamt's form).

    Uses U[lo,hi] = min(G[0,lo-1] a, U[0,hi-lo] shifted by lo) and
    U[0,w] = min(F[0,w] b, U[0,inf]), both exact in discrete time.
    """
    u0 = until_unbounded(a, b)
    if hi is not None:
        u0 = np.minimum(window_max(b, 0, hi - lo), u0)
    if lo == 0:
        return u0
    return np.minimum(window_min(a, 0, lo - 1), shift(u0, lo, -np.inf))
