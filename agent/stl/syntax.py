"""STL syntax tree: small frozen dataclasses, one per operator kind.

Formulas print in the same text syntax the parser reads, so `parse(str(phi)) == phi`.
Interval bounds are seconds; `math.inf` is an unbounded upper bound.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

CMP_OPS = ("<", "<=", ">", ">=", "==")


def _num(x: float) -> str:
    """Shortest text that parses back to the same float."""
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    x = float(x)
    return str(int(x)) if x.is_integer() and abs(x) < 1e15 else repr(x)


@dataclass(frozen=True)
class Const:
    """Boolean constant: robustness +inf (true) or -inf (false)."""

    value: bool

    def __str__(self) -> str:
        return "true" if self.value else "false"


@dataclass(frozen=True)
class Pred:
    """`sum(coef * signal) op threshold`, terms sorted by signal name, no zero coefficients."""

    terms: tuple[tuple[str, float], ...]
    op: str
    threshold: float

    def __str__(self) -> str:
        parts: list[str] = []
        for i, (name, coef) in enumerate(self.terms):
            sign = "-" if coef < 0 else "+"
            mag = abs(coef)
            body = name if mag == 1.0 else f"{_num(mag)}*{name}"
            if i == 0:
                parts.append(body if sign == "+" else f"-{body}")
            else:
                parts.append(f"{sign} {body}")
        return f"{' '.join(parts)} {self.op} {_num(self.threshold)}"

    @property
    def signals(self) -> frozenset[str]:
        return frozenset(n for n, _ in self.terms)


@dataclass(frozen=True)
class Not:
    arg: Formula

    def __str__(self) -> str:
        return f"!{_wrap(self.arg)}"


@dataclass(frozen=True)
class And:
    left: Formula
    right: Formula

    def __str__(self) -> str:
        return f"({self.left} & {self.right})"


@dataclass(frozen=True)
class Or:
    left: Formula
    right: Formula

    def __str__(self) -> str:
        return f"({self.left} | {self.right})"


@dataclass(frozen=True)
class Implies:
    left: Formula
    right: Formula

    def __str__(self) -> str:
        return f"({self.left} -> {self.right})"


@dataclass(frozen=True)
class Always:
    arg: Formula
    lo: float
    hi: float

    def __str__(self) -> str:
        return f"G[{_num(self.lo)},{_num(self.hi)}]{_wrap(self.arg)}"


@dataclass(frozen=True)
class Eventually:
    arg: Formula
    lo: float
    hi: float

    def __str__(self) -> str:
        return f"F[{_num(self.lo)},{_num(self.hi)}]{_wrap(self.arg)}"


@dataclass(frozen=True)
class Until:
    left: Formula
    right: Formula
    lo: float
    hi: float

    def __str__(self) -> str:
        return f"({self.left} U[{_num(self.lo)},{_num(self.hi)}] {self.right})"


Formula = Const | Pred | Not | And | Or | Implies | Always | Eventually | Until


def _wrap(f: Formula) -> str:
    """Parenthesise unless the text is already atomic for a prefix operator."""
    if isinstance(f, (Const, Not, Always, Eventually)):
        return str(f)
    text = str(f)
    return (
        text if text.startswith("(") and isinstance(f, (And, Or, Implies, Until)) else f"({text})"
    )


def children(f: Formula) -> tuple[Formula, ...]:
    if isinstance(f, (Not, Always, Eventually)):
        return (f.arg,)
    if isinstance(f, (And, Or, Implies, Until)):
        return (f.left, f.right)
    return ()


def signals_of(f: Formula) -> frozenset[str]:
    """Every signal name the formula reads."""
    if isinstance(f, Pred):
        return f.signals
    out: frozenset[str] = frozenset()
    for c in children(f):
        out |= signals_of(c)
    return out


def subformulas(f: Formula) -> list[Formula]:
    """Distinct sub-formulas, children before parents (evaluation order)."""
    seen: dict[Formula, None] = {}

    def visit(g: Formula) -> None:
        if g in seen:
            return
        for c in children(g):
            visit(c)
        seen[g] = None

    visit(f)
    return list(seen)


def window_samples(lo: float, hi: float, dt: float) -> tuple[int, int | None]:
    """Sample offsets [lo_k, hi_k] whose times k*dt lie in [lo, hi] (hi_k None when unbounded)."""
    eps = 1e-9
    lo_k = math.ceil(lo / dt - eps)
    hi_k = None if math.isinf(hi) else math.floor(hi / dt + eps)
    return lo_k, hi_k


def horizon_samples(f: Formula, dt: float) -> float:
    """How many samples past k the value at k depends on (inf for unbounded operators)."""
    if isinstance(f, (Const, Pred)):
        return 0
    sub = max(horizon_samples(c, dt) for c in children(f))
    if isinstance(f, (Always, Eventually, Until)):
        _, hi_k = window_samples(f.lo, f.hi, dt)
        return math.inf if hi_k is None else hi_k + sub
    return sub


def unbounded_memory(f: Formula) -> Formula | None:
    """The first sub-formula whose online monitoring would keep every sample (None if none).

    An online monitor's memory is bounded by the windows except for an unbounded `U`
    (whose value at each index depends on the whole future of both sides) and an unbounded
    `G`/`F` nested under another temporal operator (needed at every index, each depending on
    the whole rest of the trace). An unbounded `G`/`F` reached from the root through Boolean
    connectives only keeps a running min/max and is fine.
    """

    def visit(g: Formula, under_temporal: bool) -> Formula | None:
        temporal = isinstance(g, (Always, Eventually, Until))
        unbounded = isinstance(g, (Always, Eventually, Until)) and math.isinf(g.hi)
        if unbounded and (isinstance(g, Until) or under_temporal):
            return g
        for c in children(g):
            hit = visit(c, under_temporal or temporal)
            if hit is not None:
                return hit
        return None

    return visit(f, False)
