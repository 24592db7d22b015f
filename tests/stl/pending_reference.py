"""The pending bounds the numpy way (the implementation before the compiled plan, kept as
the reference `agent.stl.pending_kernel` is tested against): a closure per node, one numpy
call per operation."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np

from agent.stl.offline import pred_robustness
from agent.stl.ranges import Interval
from agent.stl.syntax import (
    Always,
    And,
    Const,
    Eventually,
    Formula,
    Implies,
    Not,
    Or,
    Pred,
    subformulas,
    window_samples,
)
from agent.stl.windows import window_max, window_min

INF = math.inf
Arrays = tuple[np.ndarray, np.ndarray]


def reference_bounds(
    f: Formula, rng: Mapping[Formula, Interval], names: list[str], rows: np.ndarray, dt: float
) -> Arrays:
    """(lo, hi) of `f` over the samples `rows` (n x signals, in `names` order)."""
    nodes: list[Formula] = []
    for g in subformulas(f):
        if g not in nodes:
            nodes.append(g)
    slot = {g: i for i, g in enumerate(nodes)}
    vals: list[Arrays] = []
    for g in nodes:
        vals.append(_compile(g, slot, rng, names, dt)(rows, vals, len(rows)))
    return vals[slot[f]]


Step = Callable[[np.ndarray, list[Arrays], int], Arrays]


def _compile(
    f: Formula,
    slot: Mapping[Formula, int],
    rng: Mapping[Formula, Interval],
    names: list[str],
    dt: float,
) -> Step:
    """One node of the interval semantics as a closure over its children's slots."""
    if isinstance(f, Const):
        c = INF if f.value else -INF

        def const(rows: np.ndarray, vals: list[Arrays], n: int) -> Arrays:
            v = np.full(n, c)
            return v, v

        return const
    if isinstance(f, Pred):
        terms = [(names.index(name), coef) for name, coef in f.terms]
        op, threshold = f.op, f.threshold

        def pred(rows: np.ndarray, vals: list[Arrays], n: int) -> Arrays:
            (k0, c0), *rest = terms
            acc = rows[:, k0] * c0 if c0 != 1.0 else rows[:, k0]
            for k, c in rest:
                acc = acc + (rows[:, k] * c if c != 1.0 else rows[:, k])
            v = np.asarray(pred_robustness(op, acc, threshold), dtype=float)
            return v, v

        return pred
    if isinstance(f, Not):
        a = slot[f.arg]

        def neg(rows: np.ndarray, vals: list[Arrays], n: int) -> Arrays:
            lo, hi = vals[a]
            return -hi, -lo

        return neg
    if isinstance(f, (And, Or, Implies)):
        a, b, imp = slot[f.left], slot[f.right], isinstance(f, Implies)
        agg = np.minimum if isinstance(f, And) else np.maximum

        def binary(rows: np.ndarray, vals: list[Arrays], n: int) -> Arrays:
            alo, ahi = vals[a]
            if imp:
                alo, ahi = -ahi, -alo
            blo, bhi = vals[b]
            return agg(alo, blo), agg(ahi, bhi)

        return binary
    if isinstance(f, (Always, Eventually)):
        c = slot[f.arg]
        w0, w1 = window_samples(f.lo, f.hi, dt)
        r_lo, r_hi = rng[f.arg]
        is_min = isinstance(f, Always)

        def window(rows: np.ndarray, vals: list[Arrays], n: int) -> Arrays:
            clo, chi = vals[c]
            grow = n if w1 is None else min(w1, n)  # the last `grow` indices may still grow
            if is_min:
                lo, hi = window_min(clo, w0, w1), window_min(chi, w0, w1)
                if grow and r_lo < INF:
                    lo[n - grow :] = np.minimum(lo[n - grow :], r_lo)
                return lo, hi
            lo, hi = window_max(clo, w0, w1), window_max(chi, w0, w1)
            if grow and r_hi > -INF:
                hi[n - grow :] = np.maximum(hi[n - grow :], r_hi)
            return lo, hi

        return window
    lo_s, hi_s = rng[f]  # U: its static range (sound; U runs on the reference operators)

    def static(rows: np.ndarray, vals: list[Arrays], n: int) -> Arrays:
        return np.full(n, lo_s), np.full(n, hi_s)

    return static
