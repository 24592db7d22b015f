"""STL text syntax -> syntax tree (lark, LALR).

Precedence, tightest first: `!`, `G[a,b]`, `F[a,b]` (prefix, apply to the next unary or
parenthesised formula), then `U[a,b]`, `&`, `|`, and `->` last (right-associative).
Comparisons are `linear expression  op  linear expression` with at least one signal; a bare
name is `name > 0.5` unless it names a definition, which is substituted in place.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

from lark import Lark, Token, Transformer, v_args
from lark.exceptions import LarkError, UnexpectedCharacters, UnexpectedEOF, UnexpectedInput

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
)

GRAMMAR = r"""
?start: implies
?implies: disj | disj "->" implies        -> implies
?disj: conj | disj "|" conj               -> or_
?conj: until | conj "&" until             -> and_
?until: unary | until UNTIL interval unary -> until
?unary: "!" unary                         -> not_
      | ALWAYS interval unary             -> always
      | EVENTUALLY interval unary         -> eventually
      | atom
?atom: "(" implies ")"
     | TRUE                               -> true
     | FALSE                              -> false
     | sum CMP sum                        -> compare
     | NAME                               -> bare
interval: "[" bound "," bound "]"
bound: NUMBER | INF
sum: sterm (ADDOP term)*
sterm: term | "-" term                    -> neg
term: NUMBER "*" NAME                     -> scaled
    | NUMBER                              -> number
    | NAME                                -> signal
ALWAYS: "G"
EVENTUALLY: "F"
UNTIL: "U"
TRUE: "true"
FALSE: "false"
INF: "inf"
ADDOP: "+" | "-"
CMP: "<=" | ">=" | "==" | "<" | ">"
NAME: /[A-Za-z_][A-Za-z0-9_]*/
NUMBER: /(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?/
%ignore /\s+/
"""

RESERVED = frozenset({"G", "F", "U", "true", "false", "inf"})

_PARSER = Lark(GRAMMAR, parser="lalr", propagate_positions=True, maybe_placeholders=False)


class STLSyntaxError(ValueError):
    """A formula that does not parse or does not make sense; `column` is 1-based."""

    def __init__(self, message: str, text: str, column: int) -> None:
        self.message = message
        self.text = text
        self.column = column
        caret = " " * (max(column, 1) - 1) + "^"
        super().__init__(f"{message} (column {column})\n  {text}\n  {caret}")


class _Linear:
    """A linear expression while parsing: {signal: coef} plus a constant."""

    def __init__(self, coefs: dict[str, float], const: float, column: int) -> None:
        self.coefs = coefs
        self.const = const
        self.column = column

    def scaled(self, k: float) -> _Linear:
        return _Linear({n: k * c for n, c in self.coefs.items()}, k * self.const, self.column)

    def plus(self, other: _Linear) -> _Linear:
        coefs = dict(self.coefs)
        for n, c in other.coefs.items():
            coefs[n] = coefs.get(n, 0.0) + c
        return _Linear(coefs, self.const + other.const, self.column)


_FLIP = {"<": ">", "<=": ">=", ">": "<", ">=": "<=", "==": "=="}


@v_args(meta=True)
class _ToFormula(Transformer[Any, Formula]):
    def __init__(self, text: str, definitions: Mapping[str, Formula]) -> None:
        super().__init__()
        self.text = text
        self.defs = definitions

    def _err(self, msg: str, meta: Any) -> STLSyntaxError:
        return STLSyntaxError(msg, self.text, getattr(meta, "column", 1))

    def implies(self, meta: Any, c: list[Any]) -> Formula:
        return Implies(c[0], c[1])

    def or_(self, meta: Any, c: list[Any]) -> Formula:
        return Or(c[0], c[1])

    def and_(self, meta: Any, c: list[Any]) -> Formula:
        return And(c[0], c[1])

    def not_(self, meta: Any, c: list[Any]) -> Formula:
        return Not(c[0])

    def until(self, meta: Any, c: list[Any]) -> Formula:
        lo, hi = c[2]
        return Until(c[0], c[3], lo, hi)

    def always(self, meta: Any, c: list[Any]) -> Formula:
        lo, hi = c[1]
        return Always(c[2], lo, hi)

    def eventually(self, meta: Any, c: list[Any]) -> Formula:
        lo, hi = c[1]
        return Eventually(c[2], lo, hi)

    def true(self, meta: Any, c: list[Any]) -> Formula:
        return Const(True)

    def false(self, meta: Any, c: list[Any]) -> Formula:
        return Const(False)

    def interval(self, meta: Any, c: list[Any]) -> tuple[float, float]:
        lo, hi = c
        if math.isinf(lo):
            raise self._err("an interval's lower bound must be finite", meta)
        if hi < lo:
            raise self._err(
                f"empty interval [{lo:g},{hi:g}]: the upper bound is below the lower", meta
            )
        return (lo, hi)

    def bound(self, meta: Any, c: list[Token]) -> float:
        return math.inf if c[0].type == "INF" else float(c[0])

    def bare(self, meta: Any, c: list[Token]) -> Formula:
        name = str(c[0])
        if name in self.defs:
            return self.defs[name]
        return Pred(((name, 1.0),), ">", 0.5)

    def compare(self, meta: Any, c: list[Any]) -> Formula:
        lhs, op, rhs = c[0], str(c[1]), c[2]
        diff = lhs.plus(rhs.scaled(-1.0))
        terms = tuple(sorted((n, k) for n, k in diff.coefs.items() if k != 0.0))
        if not terms:
            raise self._err("a comparison needs at least one signal", meta)
        threshold = -diff.const
        for n, _ in terms:
            if n in self.defs:
                raise self._err(f"'{n}' is a definition (a formula), not a signal", meta)
        # Normalise so the leading coefficient is positive: `-x < 3` reads `x > -3`.
        if terms[0][1] < 0:
            terms = tuple((n, -k) for n, k in terms)
            threshold, op = -threshold, _FLIP[op]
        if not all(math.isfinite(k) for _, k in terms) or not math.isfinite(threshold):
            raise self._err("numbers in a comparison must be finite", meta)
        return Pred(terms, op, threshold + 0.0)

    def sum(self, meta: Any, c: list[Any]) -> _Linear:
        acc: _Linear = c[0]
        for i in range(1, len(c), 2):
            term: _Linear = c[i + 1]
            acc = acc.plus(term if str(c[i]) == "+" else term.scaled(-1.0))
        return acc

    def neg(self, meta: Any, c: list[Any]) -> _Linear:
        out: _Linear = c[0].scaled(-1.0)
        return out

    def sterm(self, meta: Any, c: list[Any]) -> _Linear:
        out: _Linear = c[0]
        return out

    def scaled(self, meta: Any, c: list[Token]) -> _Linear:
        return _Linear({str(c[1]): float(c[0])}, 0.0, meta.column)

    def number(self, meta: Any, c: list[Token]) -> _Linear:
        return _Linear({}, float(c[0]), meta.column)

    def signal(self, meta: Any, c: list[Token]) -> _Linear:
        return _Linear({str(c[0]): 1.0}, 0.0, meta.column)


def _describe(e: UnexpectedInput, text: str) -> str:
    if isinstance(e, UnexpectedEOF):
        return "formula ends too early"
    if isinstance(e, UnexpectedCharacters):
        pos = e.pos_in_stream or 0
        return f"unexpected character {text[pos]!r}"
    tok = getattr(e, "token", None)
    if tok is not None and tok.type == "$END":
        return "formula ends too early"
    return f"unexpected {str(tok)!r}" if tok is not None else "syntax error"


def parse(text: str, definitions: Mapping[str, str | Formula] | None = None) -> Formula:
    """Parse STL text; `definitions` maps names to formulas (or their text) used in place."""
    if not isinstance(text, str):
        raise TypeError(f"formula must be a string, got {type(text).__name__}")
    defs = resolve_definitions(definitions or {})
    return _parse_one(text, defs)


def _parse_one(text: str, defs: Mapping[str, Formula]) -> Formula:
    if not text.strip():
        raise STLSyntaxError("empty formula", text, 1)
    try:
        tree = _PARSER.parse(text)
    except UnexpectedInput as e:
        msg = _describe(e, text)
        col = e.column if isinstance(e.column, int) and e.column > 0 else len(text) + 1
        if msg == "formula ends too early":
            col = len(text.rstrip()) + 1
        raise STLSyntaxError(msg, text, col) from None
    except LarkError as e:  # pragma: no cover - lark's other errors (none expected)
        raise STLSyntaxError(str(e), text, 1) from None
    try:
        result: Formula = _ToFormula(text, defs).transform(tree)
    except LarkError as e:
        inner = getattr(e, "orig_exc", None)
        if isinstance(inner, STLSyntaxError):
            raise inner from None
        raise STLSyntaxError(str(inner or e), text, 1) from None
    return result


def resolve_definitions(definitions: Mapping[str, str | Formula]) -> dict[str, Formula]:
    """Parse named definitions, each may use the others; cycles are an error."""
    out: dict[str, Formula] = {}
    visiting: list[str] = []

    def resolve(name: str) -> Formula:
        if name in out:
            return out[name]
        if name in visiting:
            cycle = " -> ".join([*visiting[visiting.index(name) :], name])
            raise STLSyntaxError(f"definitions refer to each other in a cycle: {cycle}", name, 1)
        body = definitions[name]
        if not isinstance(body, str):
            out[name] = body
            return body
        visiting.append(name)
        used = {n for n in definitions if _mentions(body, n)}
        for dep in sorted(used):
            resolve(dep)
        visiting.pop()
        out[name] = _parse_one(body, {k: v for k, v in out.items()})
        return out[name]

    for name in definitions:
        if name in RESERVED or not name.isidentifier():
            raise STLSyntaxError(f"'{name}' cannot be a definition name", name, 1)
        resolve(name)
    return out


def _mentions(text: str, name: str) -> bool:
    return re.search(rf"(?<![A-Za-z0-9_]){re.escape(name)}(?![A-Za-z0-9_])", text) is not None
