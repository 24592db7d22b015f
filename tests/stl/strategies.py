"""Hypothesis strategies for random STL formulas and traces, and a translation to rtamt."""

from __future__ import annotations

import math

from hypothesis import strategies as st

from agent.stl import Always, And, Eventually, Formula, Implies, Not, Or, Pred, Until

SIGNALS = ("x", "y", "z")


def _interval(
    unbounded: bool = True, lo_max: int = 4, width_max: int = 5, scale: float = 1.0
) -> st.SearchStrategy[tuple[float, float]]:
    """[lo, hi] in seconds: integer multiples of `scale` (the sample period of the traces)."""
    bounded = st.tuples(st.integers(0, lo_max), st.integers(0, width_max)).map(
        lambda t: (round(t[0] * scale, 9), round((t[0] + t[1]) * scale, 9))
    )
    if not unbounded:
        return bounded
    open_ = st.integers(0, 3).map(lambda a: (round(a * scale, 9), math.inf))
    return st.one_of(bounded, bounded, open_)


preds = st.builds(
    lambda name, op, c: Pred(((name, 1.0),), op, float(c)),
    st.sampled_from(SIGNALS),
    st.sampled_from(["<", "<=", ">", ">=", "=="]),
    st.integers(-3, 3),
)


def formulas(
    max_depth: int = 4,
    *,
    until: bool = True,
    unbounded: bool = True,
    lo_max: int = 4,
    width_max: int = 5,
    scale: float = 1.0,
) -> st.SearchStrategy[Formula]:
    """Random formulas; windows of up to `lo_max + width_max` samples of `scale` seconds."""

    def extend(children: st.SearchStrategy[Formula]) -> st.SearchStrategy[Formula]:
        iv = _interval(unbounded, lo_max, width_max, scale)
        ops = [
            st.builds(Not, children),
            st.builds(And, children, children),
            st.builds(Or, children, children),
            st.builds(Implies, children, children),
            st.builds(lambda a, i: Always(a, *i), children, iv),
            st.builds(lambda a, i: Eventually(a, *i), children, iv),
        ]
        if until:
            ops.append(st.builds(lambda a, b, i: Until(a, b, *i), children, children, iv))
        return st.one_of(*ops)

    return st.recursive(preds, extend, max_leaves=2**max_depth).filter(
        lambda f: _depth(f) <= max_depth
    )


def _depth(f: Formula) -> int:
    from agent.stl.syntax import children

    cs = children(f)
    return 0 if not cs else 1 + max(_depth(c) for c in cs)


def traces(n_min: int = 2, n_max: int = 40) -> st.SearchStrategy[dict[str, list[float]]]:
    value = st.integers(-4, 4).map(float) | st.floats(-5, 5, allow_nan=False)
    return st.integers(n_min, n_max).flatmap(
        lambda n: st.fixed_dictionaries(
            {s: st.lists(value, min_size=n, max_size=n) for s in SIGNALS}
        )
    )


def _iv(lo: float, hi: float) -> str:
    return "" if math.isinf(hi) else f"[{int(lo)},{int(hi)}]"


def to_rtamt(f: Formula) -> str:
    """Our syntax tree as rtamt's specification text (unbounded G/F/U with lo > 0 are shifted)."""
    if isinstance(f, Pred):
        ((name, _),) = f.terms
        return f"({name} {f.op} {f.threshold!r})"
    if isinstance(f, Not):
        return f"(not {to_rtamt(f.arg)})"
    if isinstance(f, And):
        return f"({to_rtamt(f.left)} and {to_rtamt(f.right)})"
    if isinstance(f, Or):
        return f"({to_rtamt(f.left)} or {to_rtamt(f.right)})"
    if isinstance(f, Implies):
        return f"({to_rtamt(f.left)} implies {to_rtamt(f.right)})"
    if isinstance(f, (Always, Eventually)):
        kw = "always" if isinstance(f, Always) else "eventually"
        if math.isinf(f.hi) and f.lo > 0:
            # rtamt has no [a,inf): G[a,inf] p == G[a,a](G p), exact in discrete time.
            return f"({kw}[{int(f.lo)},{int(f.lo)}]({kw}({to_rtamt(f.arg)})))"
        return f"({kw}{_iv(f.lo, f.hi)}({to_rtamt(f.arg)}))"
    if isinstance(f, Until):
        if math.isinf(f.hi):
            if f.lo > 0:
                raise ValueError("unsupported")
            return f"({to_rtamt(f.left)} until {to_rtamt(f.right)})"
        return f"({to_rtamt(f.left)} until{_iv(f.lo, f.hi)} {to_rtamt(f.right)})"
    raise TypeError(f)
