"""Reference online operators: one small stateful object per distinct sub-formula.

Each operator *finalises* its exact value at index k as soon as its window has been seen,
using monotone deques (O(1) amortised per sample); `bounds0` gives sound bounds on its value
at index 0 before that, using the static ranges (`ranges.py`) for values not seen yet. This
implementation covers every formula; the monitor uses it where the compiled fast path
(`compiled.py`) does not apply: `U`, and unbounded `G`/`F` nested under a temporal operator
(which store their child's values until the end, as their value depends on all of it).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping

import numpy as np

from .extrema import INF, SlidingExtrema
from .offline import pred_robustness, until
from .pending import PendingBounds, fold_window0
from .ranges import Interval, static_ranges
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
    children,
    horizon_samples,
    signals_of,
    subformulas,
    window_samples,
)
from .windows import window_max, window_min


class _Op:
    """One operator: `new` holds the values finalised in the last step, in index order;
    `range` is its static range, which bounds every value not finalised yet."""

    __slots__ = ("new", "count", "first", "index0_only", "range")

    def __init__(self) -> None:
        self.new: list[float] = []
        self.count = 0
        self.first = math.nan
        self.index0_only = False
        self.range: Interval = (-INF, INF)

    def _emit(self, value: float) -> None:
        if self.count == 0:
            self.first = value
        self.count += 1
        self.new.append(value)

    def step(self, sample: Mapping[str, float], m: int) -> None:
        raise NotImplementedError

    def flush(self, total: int) -> None:
        self.step({}, total)

    def bounds0(self, m: int) -> Interval:
        """Bounds on the value at index 0 given m samples (exact once finalised)."""
        return (self.first, self.first) if self.count else self.range

    def stored_values(self) -> int:
        """Values held in this operator's buffers."""
        return sum(len(getattr(self, n)) for n in _BUFFERS if hasattr(self, n)) + (
            len(self.ext._mins) + len(self.ext._maxs) if hasattr(self, "ext") else 0
        )


_BUFFERS = ("qa", "qb", "stored", "va", "vb")


class _Const(_Op):
    __slots__ = ("value",)

    def __init__(self, f: Const) -> None:
        super().__init__()
        self.value = INF if f.value else -INF

    def step(self, sample: Mapping[str, float], m: int) -> None:
        self.new = []
        self._emit(self.value)

    def flush(self, total: int) -> None:
        self.new = []


class _Pred(_Op):
    __slots__ = ("terms", "op", "threshold")

    def __init__(self, f: Pred) -> None:
        super().__init__()
        self.terms = f.terms
        self.op = f.op
        self.threshold = f.threshold

    def step(self, sample: Mapping[str, float], m: int) -> None:
        (name, coef), *rest = self.terms
        acc = sample[name] * coef if coef != 1.0 else sample[name]
        for name, coef in rest:
            acc = acc + (sample[name] * coef if coef != 1.0 else sample[name])
        self.new = []
        self._emit(float(pred_robustness(self.op, acc, self.threshold)))

    def flush(self, total: int) -> None:
        self.new = []


class _Not(_Op):
    __slots__ = ("child",)

    def __init__(self, child: _Op) -> None:
        super().__init__()
        self.child = child

    def step(self, sample: Mapping[str, float], m: int) -> None:
        self.new = []
        for v in self.child.new:
            self._emit(-v)

    def bounds0(self, m: int) -> Interval:
        lo, hi = self.child.bounds0(m)
        return (-hi, -lo)


class _Binary(_Op):
    """min (`&`) or max (`|`, and `->` as `!a | b`) of two children, aligned by index."""

    __slots__ = ("left", "right", "is_and", "neg_left", "qa", "qb")

    def __init__(self, left: _Op, right: _Op, is_and: bool, neg_left: bool = False) -> None:
        super().__init__()
        self.left, self.right, self.is_and, self.neg_left = left, right, is_and, neg_left
        self.qa: deque[float] = deque()
        self.qb: deque[float] = deque()

    def _op(self, a: float, b: float) -> float:
        if self.neg_left:
            a = -a
        if self.is_and:
            return a if a < b else b
        return a if a > b else b

    def step(self, sample: Mapping[str, float], m: int) -> None:
        self.new = []
        if self.index0_only:  # only the value at index 0 is ever needed
            if self.count == 0 and self.left.count and self.right.count:
                self._emit(self._op(self.left.first, self.right.first))
            return
        qa, qb = self.qa, self.qb
        qa.extend(self.left.new)
        qb.extend(self.right.new)
        while qa and qb:
            self._emit(self._op(qa.popleft(), qb.popleft()))

    def bounds0(self, m: int) -> Interval:
        if self.count:
            return (self.first, self.first)
        x = self.left.bounds0(m)
        if self.neg_left:
            x = (-x[1], -x[0])
        y = self.right.bounds0(m)
        if self.is_and:
            return (min(x[0], y[0]), min(x[1], y[1]))
        return (max(x[0], y[0]), max(x[1], y[1]))


class _Window(_Op):
    """G[lo,hi] (min) or F[lo,hi] (max) over the child's finalised values."""

    __slots__ = (
        "child",
        "is_min",
        "lo",
        "hi",
        "ext",
        "j",
        "acc0",
        "seen0",
        "stored",
        "pend",
        "child_f",
    )

    def __init__(self, child: _Op, is_min: bool, lo: int, hi: int | None) -> None:
        super().__init__()
        self.child, self.is_min, self.lo, self.hi = child, is_min, lo, hi
        self.ext = SlidingExtrema()
        self.j = 0  # next child index
        self.acc0 = INF if is_min else -INF
        self.seen0 = 0
        self.stored: list[float] = []
        self.pend: PendingBounds | None = None  # set on cone windows: the child's pending bounds
        self.child_f: Formula | None = None

    def _agg(self) -> float:
        return self.ext.min if self.is_min else self.ext.max

    def _take(self, v: float) -> None:
        j = self.j
        self.j += 1
        lo, hi = self.lo, self.hi
        if j >= lo and (hi is None or j <= hi):
            self.seen0 += 1
            if self.is_min:
                self.acc0 = v if v < self.acc0 else self.acc0
            else:
                self.acc0 = v if v > self.acc0 else self.acc0
        if hi is None:
            if not self.index0_only:
                self.stored.append(v)
            return
        self.ext.push(j, v)
        k = j - hi
        if k >= 0:
            self.ext.expire_below(k + lo)
            self._emit(self._agg())

    def step(self, sample: Mapping[str, float], m: int) -> None:
        self.new = []
        for v in self.child.new:
            self._take(v)

    def flush(self, total: int) -> None:
        self.step({}, total)
        if self.hi is None:
            if self.index0_only:
                self._emit(self.acc0)
            else:
                arr = np.asarray(self.stored, dtype=float)
                fn = window_min if self.is_min else window_max
                for v in fn(arr, self.lo, None).tolist():
                    self._emit(v)
            return
        empty = INF if self.is_min else -INF
        for k in range(self.count, total):
            self.ext.expire_below(k + self.lo)
            self._emit(self._agg() if self.ext else empty)

    def bounds0(self, m: int) -> Interval:
        if self.count:
            return (self.first, self.first)
        c = self.child.count
        pending = None
        if c < m and self.pend is not None and self.child_f is not None:
            pending = self.pend.get(self.child_f, m)
        return fold_window0(
            self.is_min,
            (self.lo, self.hi),
            self.acc0,
            self.seen0 > 0,
            c,
            m,
            pending,
            self.child.range,
        )


class _Until(_Op):
    """a U[lo,hi] b; finalises with O(window) work per sample (documented exception)."""

    __slots__ = ("a", "b", "lo", "hi", "va", "vb", "base", "j0", "best0", "runa0")

    def __init__(self, a: _Op, b: _Op, lo: int, hi: int | None) -> None:
        super().__init__()
        self.a, self.b, self.lo, self.hi = a, b, lo, hi
        self.va: list[float] = []
        self.vb: list[float] = []
        self.base = 0  # index of va[0] / vb[0]
        self.j0, self.best0, self.runa0 = 0, -INF, INF

    def step(self, sample: Mapping[str, float], m: int) -> None:
        self.new = []
        self.va.extend(self.a.new)
        self.vb.extend(self.b.new)
        if self.count == 0:
            self._advance0()
        if self.hi is None:
            return
        known = self.base + min(len(self.va), len(self.vb))
        while self.count + self.hi < known:
            s = self.count - self.base
            seg = until(
                np.asarray(self.va[s : s + self.hi + 1]),
                np.asarray(self.vb[s : s + self.hi + 1]),
                self.lo,
                self.hi,
            )
            self._emit(float(seg[0]))
        drop = self.count - self.base
        if drop > 256:
            del self.va[:drop]
            del self.vb[:drop]
            self.base += drop

    def flush(self, total: int) -> None:
        self.step({}, total)
        s = self.count - self.base
        rest = until(np.asarray(self.va[s:]), np.asarray(self.vb[s:]), self.lo, self.hi)
        for v in rest.tolist():
            self._emit(v)

    def _advance0(self) -> None:
        """Fold in the terms min(b[j], min a[0..j-1]) of index 0 that are now known."""
        va, vb = self.va, self.vb  # base is 0 until index 0 is finalised
        j = self.j0
        while j < len(vb) and j <= len(va) and (self.hi is None or j <= self.hi):
            if j > 0:  # runa0 = min a[0..j-1]
                self.runa0 = min(self.runa0, va[j - 1])
            if j >= self.lo:
                t = vb[j] if vb[j] < self.runa0 else self.runa0
                self.best0 = t if t > self.best0 else self.best0
            j += 1
        self.j0 = j

    def bounds0(self, m: int) -> Interval:
        if self.count:
            return (self.first, self.first)
        best = self.best0
        if self.hi is not None and self.j0 > self.hi:
            return (best, best)
        # later terms are at most min(b_j, min a[0..j0-2]) <= min(range of b, runa0)
        return (best, max(best, min(self.b.range[1], self.runa0)))


def build(
    phi: Formula, ranges: Mapping[str, Interval], dt: float
) -> tuple[list[_Op], _Op, deque[tuple[float, ...]] | None]:
    """Operators for every distinct sub-formula, children first, the root, and the ring of
    last samples (signals in sorted name order) that the cone windows' pending bounds read,
    or None when no cone window has a child that can be pending."""
    ops: dict[Formula, _Op] = {}
    order: list[_Op] = []
    rng = static_ranges(phi, ranges, dt)
    for f in subformulas(phi):
        op: _Op
        if isinstance(f, Const):
            op = _Const(f)
        elif isinstance(f, Pred):
            op = _Pred(f)
        elif isinstance(f, Not):
            op = _Not(ops[f.arg])
        elif isinstance(f, (And, Or, Implies)):
            op = _Binary(ops[f.left], ops[f.right], isinstance(f, And), isinstance(f, Implies))
        elif isinstance(f, (Always, Eventually)):
            lo, hi = window_samples(f.lo, f.hi, dt)
            op = _Window(ops[f.arg], isinstance(f, Always), lo, hi)
        elif isinstance(f, Until):
            lo, hi = window_samples(f.lo, f.hi, dt)
            op = _Until(ops[f.left], ops[f.right], lo, hi)
        else:
            raise TypeError(f"not an STL formula: {f!r}")
        op.range = rng[f]
        ops[f] = op
        order.append(op)
    cone = index0_cone(phi)
    for f, op in ops.items():
        op.index0_only = f in cone
    targets = [
        f.arg
        for f in cone
        if isinstance(f, (Always, Eventually)) and horizon_samples(f.arg, dt) > 0
    ]
    if not targets:
        return order, ops[phi], None
    finite = [h for g in ops if g not in cone and math.isfinite(h := horizon_samples(g, dt))]
    ring: deque[tuple[float, ...]] = deque(maxlen=int(max(finite, default=0)) + 1)
    pend = PendingBounds(targets, rng, sorted(signals_of(phi)), ring, dt)
    for t in targets:
        for f in cone:
            if isinstance(f, (Always, Eventually)) and f.arg == t:
                w = ops[f]
                assert isinstance(w, _Window)
                w.pend, w.child_f = pend, t
    return order, ops[phi], ring


def index0_cone(phi: Formula) -> frozenset[Formula]:
    """Sub-formulas reached from the root through Boolean connectives only: only their value
    at index 0 matters (anything under a temporal operator is needed at every index)."""
    under_temporal: set[Formula] = set()
    for f in subformulas(phi):
        if isinstance(f, (Always, Eventually, Until)):
            for c in children(f):
                under_temporal.update(subformulas(c))
    return frozenset(f for f in subformulas(phi) if f not in under_temporal)
