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
from collections.abc import Mapping, Sequence

import numpy as np

from . import pending_kernel as K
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

INF = math.inf


class PendingBounds:
    """Pending intervals of given sub-formulas over the last samples, computed at most once
    per sample count and only when asked.

    The samples come from the monitor's ring (a deque of tuples, signals in `names` order);
    they are copied into a numpy ring written twice (slots p and p + L), so the last L
    samples are always one contiguous view, at O(1) per sample. The evaluation plan (node
    kinds, windows, child slots) is built once as flat arrays and run by one compiled loop
    (`pending_kernel.evaluate`): hashing formulas per sample, then a numpy call per node,
    cost more than the arithmetic."""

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
        self._lo = self._hi = np.zeros((0, 0))
        nodes: list[Formula] = []
        for t in targets:
            for f in subformulas(t):
                if f not in nodes:
                    nodes.append(f)
        slot = {f: i for i, f in enumerate(nodes)}
        self._slot = {t: slot[t] for t in targets}
        self._slot_id = {id(t): slot[t] for t in targets}  # hashing a formula walks it
        self._plan = _plan(nodes, slot, rng, list(names), dt)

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
            nodes = self._plan.nodes_i.shape[1]
            self._lo, self._hi = np.empty((nodes, len(rows))), np.empty((nodes, len(rows)))
            K.run(rows, self._plan, self._lo, self._hi)
            self._m = m
        i = self._slot_id.get(id(f))
        if i is None:
            i = self._slot[f]
        lo, hi = self._lo[i], self._hi[i]
        return lo, hi, m - len(lo)


def _plan(
    nodes: Sequence[Formula],
    slot: Mapping[Formula, int],
    rng: Mapping[Formula, Interval],
    names: list[str],
    dt: float,
) -> K.Plan:
    """The flat plan `pending_kernel.evaluate` runs (its docstring lists the arrays)."""
    n = len(nodes)
    kind, arg_a, arg_b = (np.zeros(n, np.int64) for _ in range(3))
    value_lo, value_hi, threshold = np.zeros(n), np.zeros(n), np.zeros(n)
    op, w0, w1 = np.zeros(n, np.int64), np.zeros(n, np.int64), np.full(n, -1, np.int64)
    term_ptr, term_col, term_coef = [0], [], []
    for i, f in enumerate(nodes):
        if isinstance(f, Const):
            kind[i] = K.K_CONST
            value_lo[i] = value_hi[i] = INF if f.value else -INF
        elif isinstance(f, Pred):
            kind[i], threshold[i] = K.K_PRED, f.threshold
            op[i] = (
                K.OP_BELOW
                if f.op in ("<", "<=")
                else K.OP_ABOVE
                if f.op in (">", ">=")
                else K.OP_EQUAL
            )
            term_col += [names.index(name) for name, _ in f.terms]
            term_coef += [float(coef) for _, coef in f.terms]
        elif isinstance(f, Not):
            kind[i], arg_a[i] = K.K_NOT, slot[f.arg]
        elif isinstance(f, (And, Or, Implies)):
            kind[i] = (
                K.K_AND if isinstance(f, And) else K.K_OR if isinstance(f, Or) else K.K_IMPLIES
            )
            arg_a[i], arg_b[i] = slot[f.left], slot[f.right]
        elif isinstance(f, (Always, Eventually)):
            kind[i] = K.K_MIN if isinstance(f, Always) else K.K_MAX
            arg_a[i] = slot[f.arg]
            lo_k, hi_k = window_samples(f.lo, f.hi, dt)
            w0[i], w1[i] = lo_k, -1 if hi_k is None else hi_k
            value_lo[i], value_hi[i] = rng[f.arg]  # the child's static range
        else:  # U: its static range (sound; U runs on the reference operators)
            kind[i] = K.K_STATIC
            value_lo[i], value_hi[i] = rng[f]
        term_ptr.append(len(term_col))
    return K.Plan(np.stack([kind, arg_a, arg_b, op, w0, w1]),
                  np.stack([value_lo, value_hi, threshold]),
                  np.array(term_ptr, np.int64), np.array(term_col, np.int64),
                  np.array(term_coef, float))  # fmt: skip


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
            lo_e = K.span_extreme(pending[0], s, e, is_min)
            p_lo, p_hi = agg(p_lo, lo_e), agg(p_hi, K.span_extreme(pending[1], s, e, is_min))
    may_grow = b is None or b >= m
    known = seen or any_pending
    if is_min:
        lo = min(acc, p_lo, c_lo) if may_grow else min(acc, p_lo)
        hi = min(acc, p_hi) if known else INF
        return lo, hi
    hi = max(acc, p_hi, c_hi) if may_grow else max(acc, p_hi)
    lo = max(acc, p_lo) if known else -INF
    return lo, hi
