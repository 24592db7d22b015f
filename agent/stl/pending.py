"""Bounds on the values a monitor has not finalised yet, from the last samples it has seen.

A sub-formula under a temporal operator finalises its value at index j once its window has
been seen; until then the value is *pending*: it depends on samples not seen yet, or on the
trace ending now. A pending value is still partly known (`G[0,3] stopped` at a sample where
`stopped` is false is at most that sample's robustness whatever comes next), and an outer
operator that bounded it by the static range alone decided late: `G(at_stop -> G[0,3]
stopped)` reported a violation 3 s after it was certain.

`PendingBounds` evaluates the interval semantics over a suffix of the trace whose continuation
is unknown (any length, signals within their declared ranges): each sub-formula gets (lo, hi)
arrays. Exact where the window lies inside the suffix; at the suffix end, windows that may
still grow take the child's static range on the side where growing can move them, and
windows that may stay empty the empty value (+inf for G, -inf for F). `fold_window0` folds
the pending part into the index-0 bounds of a top-level (cone) `G`/`F`. Both monitors (the
compiled one and the reference operators) use both.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from .offline import pred_robustness
from .ranges import Interval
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
    subformulas,
    window_samples,
)
from .windows import window_max, window_min

INF = math.inf
Arrays = tuple[np.ndarray, np.ndarray]


class PendingBounds:
    """Pending intervals of given sub-formulas over the last samples, computed at most once
    per sample count and only when asked.

    The samples come from the monitor's ring (a deque of tuples, signals in `names` order);
    they are copied into a numpy ring written twice (slots p and p + L), so the last L
    samples are always one contiguous view, at O(1) per sample. The evaluation plan (node
    kinds, windows, child slots) is built once: hashing formulas per sample cost more than
    the arithmetic."""

    def __init__(
        self,
        targets: Sequence[Formula],
        rng: Mapping[Formula, Interval],
        names: Sequence[str],
        ring: deque[tuple[float, ...]],
        dt: float,
    ) -> None:
        self.ring = ring
        cap = ring.maxlen or 1
        self._buf = np.zeros((2 * cap, max(len(names), 1)))
        self._cap, self._pos, self._fill, self._seen = cap, 0, 0, 0
        self._m = -1
        self._vals: list[Arrays] = []
        nodes: list[Formula] = []
        for t in targets:
            for f in subformulas(t):
                if f not in nodes:
                    nodes.append(f)
        slot = {f: i for i, f in enumerate(nodes)}
        self._slot = {t: slot[t] for t in targets}
        self._plan = [_compile(f, slot, rng, list(names), dt) for f in nodes]

    def _sync(self, m: int) -> np.ndarray:
        """Copy the samples that arrived since the last call; the last samples as rows."""
        new = min(m - self._seen, len(self.ring))
        cap, buf = self._cap, self._buf
        for k in range(len(self.ring) - new, len(self.ring)):
            row = self.ring[k]
            buf[self._pos] = row
            buf[self._pos + cap] = row
            self._pos = (self._pos + 1) % cap
        self._fill = min(self._fill + new, cap)
        self._seen = m
        first = self._pos + cap - self._fill
        return buf[first : first + self._fill]

    def get(self, f: Formula, m: int) -> tuple[np.ndarray, np.ndarray, int]:
        """(lo, hi, start): bounds of f at trace indices start .. m-1."""
        if m != self._m:
            rows = self._sync(m)
            n = len(rows)
            vals: list[Arrays] = []
            for step in self._plan:
                vals.append(step(rows, vals, n))
            self._vals, self._m = vals, m
        lo, hi = self._vals[self._slot[f]]
        return lo, hi, m - len(lo)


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


def fold_window0(
    is_min: bool,
    window: tuple[int, int | None],
    acc: float,
    seen: bool,
    child_count: int,
    m: int,
    pending: tuple[np.ndarray, np.ndarray, int] | None,
    child_range: Interval,
) -> Interval:
    """Bounds of a cone G (is_min) or F at index 0 after m samples: `acc` folds the child's
    finalised values in the window (`seen`: any), the child's values at indices
    child_count .. m-1 are pending (bounded by `pending`, or by the child's static range
    before its start), and indices from m on may or may not come."""
    a, b = window
    c_lo, c_hi = child_range
    first, last = max(child_count, a), m - 1 if b is None else min(b, m - 1)
    p_lo, p_hi = (INF, INF) if is_min else (-INF, -INF)
    any_pending = first <= last
    if any_pending:
        agg = min if is_min else max
        start = m if pending is None else pending[2]
        if first < start:  # before the ring: only the static range is known
            p_lo, p_hi = c_lo, c_hi
        s, e = max(first, start) - start, last - start + 1
        if pending is not None and s < e:
            lo_arr, hi_arr = pending[0][s:e], pending[1][s:e]
            if is_min:
                p_lo, p_hi = agg(p_lo, float(lo_arr.min())), agg(p_hi, float(hi_arr.min()))
            else:
                p_lo, p_hi = agg(p_lo, float(lo_arr.max())), agg(p_hi, float(hi_arr.max()))
    may_grow = b is None or b >= m
    known = seen or any_pending
    if is_min:
        lo = min(acc, p_lo, c_lo) if may_grow else min(acc, p_lo)
        hi = min(acc, p_hi) if known else INF
        return lo, hi
    hi = max(acc, p_hi, c_hi) if may_grow else max(acc, p_hi)
    lo = max(acc, p_lo) if known else -INF
    return lo, hi
