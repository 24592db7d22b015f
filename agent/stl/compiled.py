"""Compiled online monitor: one formula becomes one straight-line Python function.

The semantics are those of the reference operators (`operators.py`): every sub-formula under
a temporal operator is a *stream* that finalises its exact value at index `m-1-H` when sample
m arrives (H = its horizon in samples, so in the steady state each stream emits exactly one
value per sample); bounded windows use monotone deques; the formulas reached from the root
through Boolean connectives only (the *cone*) need their value at index 0 alone, so a cone
`G`/`F` keeps a running min/max of its child's stream. Generating the code removes the
per-operator call overhead, which dominates in Python.

`finish()` needs the values the streams have not finalised yet; they depend only on the last
H samples, so the monitor keeps a ring buffer of the last `H_max + 1` samples and evaluates
the offline semantics on it once, at the end. Memory is bounded by the windows.

Applies to every formula without `U` and without an unbounded `G`/`F` under a temporal
operator; the monitor uses the reference operators for those.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping
from functools import lru_cache
from types import CodeType
from typing import Any

import numpy as np

from .offline import SignalError, evaluate_all
from .operators import index0_cone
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
    subformulas,
    window_samples,
)

INF = math.inf


def supports(phi: Formula) -> bool:
    cone = index0_cone(phi)
    for f in subformulas(phi):
        if isinstance(f, Until):
            return False
        if isinstance(f, (Always, Eventually)) and math.isinf(f.hi) and f not in cone:
            return False
    return True


class _Gen:
    """Source generator; node i of `subformulas(phi)` owns the variables `v{i}`, `dv{i}`..."""

    def __init__(self, phi: Formula, dt: float, ranges: Mapping[str, Interval]) -> None:
        self.phi, self.dt = phi, dt
        self.nodes = subformulas(phi)
        self.idx = {f: i for i, f in enumerate(self.nodes)}
        self.cone = index0_cone(phi)
        self.rng = static_ranges(phi, ranges, dt)
        self.names = sorted({n for f in self.nodes if isinstance(f, Pred) for n, _ in f.terms})
        self.ranges = ranges
        # stream nodes: under a temporal operator, or a predicate/constant (cheap, exact)
        self.stream = [f for f in self.nodes if f not in self.cone or isinstance(f, (Pred, Const))]
        self.H: dict[Formula, int] = {}
        for f in self.stream:
            self.H[f] = self._horizon(f)
        self.h_max = max(self.H.values(), default=0)
        self.state: list[tuple[str, str]] = []  # (name, initial value expression)
        self.folded: list[Always | Eventually] = []  # cone windows with a pending child
        self.body: list[str] = []

    def _horizon(self, f: Formula) -> int:
        if isinstance(f, (Pred, Const)):
            return 0
        if isinstance(f, (Always, Eventually)):
            _, hi = window_samples(f.lo, f.hi, self.dt)
            assert hi is not None
            return self.H[f.arg] + hi
        return max(self.H[c] for c in children(f))

    def v(self, f: Formula) -> str:
        return f"v{self.idx[f]}"

    def emit(self, line: str, depth: int) -> None:
        self.body.append("    " * depth + line)

    # -- streams ---------------------------------------------------------------------------
    def stream_code(self, f: Formula) -> None:
        i, h = self.idx[f], self.H[f]
        if isinstance(f, Const):
            self.emit(f"v{i} = {'INF' if f.value else '-INF'}", 2)
        elif isinstance(f, Pred):
            self.emit(f"v{i} = {_pred_expr(f, self.names)}", 2)
        elif isinstance(f, Not):
            self._guarded(h, [f"v{i} = -{self.v(f.arg)}"])
        elif isinstance(f, (And, Or, Implies)):
            self._binary(f, i, h)
        elif isinstance(f, (Always, Eventually)):
            self._window(f, i, h)
        needs_first = f in self.cone or any(
            p in self.cone and not isinstance(p, (Always, Eventually))
            for p in self.nodes
            if f in children(p)
        )
        if needs_first:
            self.state.append((f"first{i}", "NAN"))
            self.emit(f"if m == {h + 1}:", 2)
            self.emit(f"first{i} = v{i}", 3)

    def _guarded(self, h: int, lines: list[str], depth: int = 2) -> None:
        if h == 0:
            for line in lines:
                self.emit(line, depth)
            return
        self.emit(f"if m > {h}:", depth)
        for line in lines:
            self.emit(line, depth + 1)

    def _binary(self, f: And | Or | Implies, i: int, h: int) -> None:
        a, b = self.v(f.left), self.v(f.right)
        ha, hb = self.H[f.left], self.H[f.right]
        neg = "-" if isinstance(f, Implies) else ""
        cmp = "<" if isinstance(f, And) else ">"
        if ha != hb:  # delay the faster child by the difference
            fast, fast_h = (a, ha) if ha < hb else (b, hb)
            self.state.append((f"q{i}", "deque()"))
            self._guarded(fast_h, [f"q{i}.append({fast})"])
            if ha < hb:
                a = f"q{i}.popleft()"
            else:
                b = f"q{i}.popleft()"
        self._guarded(h, [f"_a = {neg}{a}", f"_b = {b}", f"v{i} = _a if _a {cmp} _b else _b"])

    def _window(self, f: Always | Eventually, i: int, h: int) -> None:
        lo, hi = window_samples(f.lo, f.hi, self.dt)
        assert hi is not None
        c, hc = self.v(f.arg), self.H[f.arg]
        worse = ">=" if isinstance(f, Always) else "<="
        self.state += [(f"dv{i}", "deque()"), (f"dj{i}", "deque()")]
        lines = [
            f"_j = m - {hc + 1}",
            f"while dv{i} and dv{i}[-1] {worse} {c}:",
            f"    dv{i}.pop()",
            f"    dj{i}.pop()",
            f"dv{i}.append({c})",
            f"dj{i}.append(_j)",
            f"if m > {h}:",
            f"    _t = _j - {hi - lo}",
            f"    while dj{i}[0] < _t:",
            f"        dj{i}.popleft()",
            f"        dv{i}.popleft()",
            f"    v{i} = dv{i}[0]",
        ]
        self._guarded(hc, lines)

    # -- cone: running aggregates and bounds at index 0 -------------------------------------
    def cone_acc(self, f: Always | Eventually) -> None:
        i = self.idx[f]
        lo, hi = window_samples(f.lo, f.hi, self.dt)
        c, hc = self.v(f.arg), self.H[f.arg]
        is_min = isinstance(f, Always)
        self.state += [(f"acc{i}", "INF" if is_min else "-INF"), (f"seen{i}", "False")]
        cond = [f"m > {hc}"] if hc else []
        if hi is not None:
            self.state.append((f"done{i}", "False"))
            cond.insert(0, f"not done{i}")
        if cond:
            self.emit(f"if {' and '.join(cond)}:", 2)
        d = 3 if cond else 2
        if lo > 0 or hi is not None:
            self.emit(f"_j = m - {hc + 1}", d)
        inner = d
        if lo > 0:
            self.emit(f"if _j >= {lo}:", d)
            inner = d + 1
        op = "<" if is_min else ">"
        self.emit(f"if {c} {op} acc{i}:", inner)
        self.emit(f"acc{i} = {c}", inner + 1)
        self.emit(f"seen{i} = True", inner)
        if hi is not None:
            self.emit(f"if _j >= {hi}:", d)
            self.emit(f"done{i} = True", d + 1)

    def bounds_code(self, f: Formula) -> tuple[str, str]:
        """Emit code computing the bounds of f at index 0; return their variable names."""
        i = self.idx[f]
        if f not in self.cone:  # a stream child of a cone connective
            lo_s, hi_s = self.rng[f]
            h = self.H[f]
            self.emit(f"if m > {h}:", 2)
            self.emit(f"lo{i} = hi{i} = first{i}", 3)
            self.emit("else:", 2)
            self.emit(f"lo{i}, hi{i} = {_f(lo_s)}, {_f(hi_s)}", 3)
            return f"lo{i}", f"hi{i}"
        if isinstance(f, (Pred, Const)):
            return f"first{i}", f"first{i}"
        if isinstance(f, Not):
            lo, hi = self.bounds_code(f.arg)
            self.emit(f"lo{i}, hi{i} = -{hi}, -{lo}", 2)
            return f"lo{i}", f"hi{i}"
        if isinstance(f, (And, Or, Implies)):
            alo, ahi = self.bounds_code(f.left)
            if isinstance(f, Implies):
                alo, ahi = f"-{ahi}", f"-{alo}"
            blo, bhi = self.bounds_code(f.right)
            agg = "min" if isinstance(f, And) else "max"
            self.emit(f"lo{i} = {agg}({alo}, {blo})", 2)
            self.emit(f"hi{i} = {agg}({ahi}, {bhi})", 2)
            return f"lo{i}", f"hi{i}"
        assert isinstance(f, (Always, Eventually))
        self._window_bounds(f, i)
        return f"lo{i}", f"hi{i}"

    def _window_bounds(self, f: Always | Eventually, i: int) -> None:
        """Bounds at index 0 from the accumulator: inline when the child is a predicate-level
        stream (never pending), else through `pending.fold_window0` (`folds[i]`)."""
        lo_k, hi_k = window_samples(f.lo, f.hi, self.dt)
        c_lo, c_hi = self.rng[f.arg]
        d = 2
        if hi_k is not None:
            self.emit(f"if done{i}:", 2)
            self.emit(f"lo{i} = hi{i} = acc{i}", 3)
            self.emit("else:", 2)
            d = 3
        if self.H[f.arg] > 0:
            self.folded.append(f)
            self.emit(f"lo{i}, hi{i} = fold{i}(acc{i}, seen{i}, m)", d)
            return
        if isinstance(f, Always):
            unseen = "INF" if c_hi == INF else f"({_f(c_hi)} if {lo_k} < m else INF)"
            self.emit(f"hi{i} = acc{i} if seen{i} else {unseen}", d)
            low = "-INF" if c_lo == -INF else f"(acc{i} if acc{i} < {_f(c_lo)} else {_f(c_lo)})"
            self.emit(f"lo{i} = {low}", d)
        else:
            unseen = "-INF" if c_lo == -INF else f"({_f(c_lo)} if {lo_k} < m else -INF)"
            self.emit(f"lo{i} = acc{i} if seen{i} else {unseen}", d)
            high = "INF" if c_hi == INF else f"(acc{i} if acc{i} > {_f(c_hi)} else {_f(c_hi)})"
            self.emit(f"hi{i} = {high}", d)

    def source(self) -> str:
        for f in self.stream:
            self.stream_code(f)
        for f in self.nodes:
            if f in self.cone and isinstance(f, (Always, Eventually)):
                self.cone_acc(f)
        lo, hi = self.bounds_code(self.phi)
        checks = []
        for k, n in enumerate(self.names):
            a, b = self.ranges.get(n, (-INF, INF))
            msg = f"signal {n!r} is {{}}: not finite or outside its declared range [{a}, {b}]"
            test = f"x{k} - x{k} != 0.0"  # NaN and inf
            if (a, b) != (-INF, INF):
                test = f"not ({_f(a)} <= x{k} <= {_f(b)}) or " + test
            checks.append(
                f"        if {test}:\n            raise SignalError({msg!r}.format(x{k}))"
            )
        loads = "\n".join(f"            x{k} = s[{n!r}]" for k, n in enumerate(self.names))
        ring = ", ".join(f"x{k}" for k in range(len(self.names)))
        state_names = [n for n, _ in self.state] + ["m", "vlo", "vhi", "verdict"]
        init = "\n".join(f"    {n} = {e}" for n, e in self.state)
        body = "\n".join(self.body)
        fold_init = "\n".join(f"    fold{self.idx[f]} = folds[{self.idx[f]}]" for f in self.folded)
        return f"""
def factory(INF, NAN, deque, SignalError, Verdict, ring, folds):
{fold_init}
    m = 0
    vlo, vhi = -INF, INF
    verdict = Verdict(-INF, INF, "undecided")
{init}
    def update(s):
        nonlocal {", ".join(state_names)}
        try:
{loads or "            pass"}
        except KeyError as e:
            raise SignalError(f"sample lacks signal {{e}}") from None
{chr(10).join(checks)}
        m += 1
        ring.append(({ring}{"," if len(self.names) == 1 else ""}))
{body}
        _lo, _hi = {lo}, {hi}
        if _lo > vlo or _hi < vhi:
            vlo = _lo if _lo > vlo else vlo
            vhi = _hi if _hi < vhi else vhi
            status = "violated" if vhi < 0 else "satisfied" if vlo > 0 else "undecided"
            verdict = Verdict(vlo, vhi, status)
        return verdict

    def state():
        return {{{", ".join(f"{n!r}: {n}" for n in state_names)}}}

    return update, state
"""


def _f(x: float) -> str:
    return "INF" if x == INF else "-INF" if x == -INF else repr(float(x))


def _pred_expr(f: Pred, names: list[str]) -> str:
    """The predicate's robustness with the same float operations as the offline code."""
    terms = []
    for name, coef in f.terms:
        x = f"x{names.index(name)}"
        terms.append(x if coef == 1.0 else f"({x} * {coef!r})")
    expr = terms[0]
    for t in terms[1:]:
        expr = f"({expr} + {t})"
    c = repr(f.threshold)
    if f.op in ("<", "<="):
        return f"{c} - {expr}"
    if f.op in (">", ">="):
        return f"{expr} - {c}"
    return f"-abs({expr} - {c})"


@lru_cache(maxsize=256)
def _generated(
    phi: Formula, dt: float, ranges: tuple[tuple[str, Interval], ...]
) -> tuple[_Gen, str, CodeType]:
    """The generator, source and code object of a formula's monitor, made once per (formula,
    dt, ranges): a new route re-arms its rules' monitors, and generating and compiling the
    source each time was most of a re-arm. The generator is only read after `source()`."""
    gen = _Gen(phi, dt, dict(ranges))
    source = gen.source()
    return gen, source, compile(source, f"<stl monitor {phi}>", "exec")


class CompiledMonitor:
    """The compiled form of one formula; `update(sample) -> Verdict`."""

    def __init__(
        self, phi: Formula, dt: float, ranges: Mapping[str, Interval], verdict_type: type
    ) -> None:
        key = tuple(sorted((n, (float(a), float(b))) for n, (a, b) in ranges.items()))
        gen, self.source, code = _generated(phi, dt, key)
        self._gen = gen
        namespace: dict[str, Any] = {}
        exec(code, namespace)
        self._ring: deque[tuple[float, ...]] = deque(maxlen=gen.h_max + 1)
        update, state = namespace["factory"](
            INF, math.nan, deque, SignalError, verdict_type, self._ring, self._folds(gen)
        )
        self.update: Callable[[Mapping[str, float]], Any] = update
        self._state: Callable[[], dict[str, Any]] = state

    def _folds(self, gen: _Gen) -> dict[int, Callable[[float, bool, int], Interval]]:
        """Per cone window with a pending child: its index-0 bounds (`fold_window0`)."""
        pend = PendingBounds([f.arg for f in gen.folded], gen.rng, gen.names, self._ring, gen.dt)

        def make(f: Always | Eventually) -> Callable[[float, bool, int], Interval]:
            is_min, window = isinstance(f, Always), window_samples(f.lo, f.hi, gen.dt)
            child, h, c_rng = f.arg, gen.H[f.arg], gen.rng[f.arg]

            def fold(acc: float, seen: bool, m: int) -> Interval:
                count = m - h if m > h else 0
                pending = pend.get(child, m) if count < m else None
                return fold_window0(is_min, window, acc, seen, count, m, pending, c_rng)

            return fold

        return {gen.idx[f]: make(f) for f in gen.folded}

    @property
    def samples(self) -> int:
        m: int = self._state()["m"]
        return m

    def stored_values(self) -> int:
        """Values held in the deques and queues of the generated code and the ring."""
        held = sum(len(v) for v in self._state().values() if isinstance(v, deque))
        return held + len(self._ring) * max(len(self._gen.names), 1)

    def finish(self) -> float:
        """Exact final robustness: cone accumulators plus the offline values of the last
        `H_max + 1` samples for what the streams have not finalised."""
        gen, st = self._gen, self._state()
        total: int = st["m"]
        ring = np.asarray(self._ring, dtype=float).reshape(len(self._ring), len(gen.names))
        arrays = {n: ring[:, k] for k, n in enumerate(gen.names)}
        memo = evaluate_all(gen.phi, arrays, len(ring), gen.dt)
        if total <= len(ring):  # the whole trace is in the ring
            return float(memo[gen.phi][0])
        start = total - len(ring)  # trace index of ring[0]

        def exact(f: Formula) -> float:
            i = gen.idx[f]
            if f not in gen.cone or isinstance(f, (Pred, Const)):
                return float(st[f"first{i}"])
            if isinstance(f, Not):
                return -exact(f.arg)
            if isinstance(f, (And, Or, Implies)):
                a, b = exact(f.left), exact(f.right)
                a = -a if isinstance(f, Implies) else a
                return min(a, b) if isinstance(f, And) else max(a, b)
            assert isinstance(f, (Always, Eventually))
            lo, hi = window_samples(f.lo, f.hi, gen.dt)
            acc = float(st[f"acc{i}"])
            # the window's child indices that the stream has not finalised yet: from
            # `first` to its last index inside the trace; empty once the window closed
            # (an empty range must not become a negative, wrapping slice of the ring)
            first = max(lo, total - gen.H[f.arg])
            last = total - 1 if hi is None else min(hi, total - 1)
            if first <= last:
                vals = memo[f.arg][first - start : last - start + 1]
                agg = float(vals.min() if isinstance(f, Always) else vals.max())
                acc = min(acc, agg) if isinstance(f, Always) else max(acc, agg)
            return acc

        return exact(gen.phi)
