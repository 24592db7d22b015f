"""The pending-bounds evaluation (`pending.PendingBounds`) as one compiled loop (numba) over a
flat plan of the sub-formulas, instead of a numpy call per node and operation: the arrays
are a few dozen samples long, so numpy's cost per call was nearly all of a monitor update
(60-110 us for the paper's nested rules, now a few us).

Plan arrays, one column per node (children before parents): in `nodes_i`, `kind` (the K_*
codes), `arg_a`, `arg_b` (child slots), `op` (a predicate's robustness form) and the window
`w0`, `w1` (-1: unbounded); in `nodes_f`, `value_lo`/`value_hi` (a constant's or a static
node's bounds; a window's child range) and a predicate's `threshold`; the predicates' terms
as compressed rows (`term_ptr` -> `term_col`, `term_coef`). Min/max are exact, and a
predicate does the same float operations in the same order as `offline.pred_robustness`, so
the bounds equal the numpy version's.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit


class Plan(NamedTuple):
    nodes_i: np.ndarray  # (6, n) int64: kind, arg_a, arg_b, op, w0, w1
    nodes_f: np.ndarray  # (3, n) float64: value_lo, value_hi, threshold
    term_ptr: np.ndarray
    term_col: np.ndarray
    term_coef: np.ndarray


K_CONST, K_PRED, K_NOT, K_AND, K_OR, K_IMPLIES, K_MIN, K_MAX, K_STATIC = range(9)
OP_BELOW, OP_ABOVE, OP_EQUAL = range(3)  # threshold - v, v - threshold, -|v - threshold|


@njit(cache=True)
def _window(x: np.ndarray, w0: int, w1: int, is_min: bool, dq: np.ndarray, out: np.ndarray) -> None:
    """out[k] = min (or max) of x[k + w0 .. k + w1] inside the trace, the empty value where
    none is (w1 < 0: to the end): a monotone queue, O(n) whatever the window."""
    n = x.size
    empty = math.inf if is_min else -math.inf
    for k in range(n):
        out[k] = empty
    if w0 >= n:
        return
    if w1 < 0 or w1 >= n - 1:  # every window reaches the end: a running suffix min/max
        acc = empty
        for k in range(n - w0 - 1, -1, -1):
            v = x[k + w0]
            acc = (v if v < acc else acc) if is_min else (v if v > acc else acc)
            out[k] = acc
        return
    last = w1
    head = tail = 0
    for k in range(n - w0 - 1, -1, -1):
        j = k + w0
        v = x[j]
        if is_min:
            while tail > head and x[dq[tail - 1]] >= v:
                tail -= 1
        else:
            while tail > head and x[dq[tail - 1]] <= v:
                tail -= 1
        dq[tail] = j
        tail += 1
        while dq[head] > k + last:
            head += 1
        out[k] = x[dq[head]]


@njit(cache=True)
def evaluate(
    rows: np.ndarray,
    nodes_i: np.ndarray,
    nodes_f: np.ndarray,
    term_ptr: np.ndarray,
    term_col: np.ndarray,
    term_coef: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
) -> None:
    """Fill lo[i], hi[i] (nodes x n) for every node over the samples `rows` (n x signals)."""
    n = rows.shape[0]
    kind, arg_a, arg_b, op, w0, w1 = (
        nodes_i[0],
        nodes_i[1],
        nodes_i[2],
        nodes_i[3],
        nodes_i[4],
        nodes_i[5],
    )
    value_lo, value_hi, threshold = nodes_f[0], nodes_f[1], nodes_f[2]
    dq = np.empty(max(n, 1), np.int64)
    for i in range(kind.size):
        k = kind[i]
        if k in (K_CONST, K_STATIC):
            for j in range(n):
                lo[i, j] = value_lo[i]
                hi[i, j] = value_hi[i]
        elif k == K_PRED:
            t0, t1, th, o = term_ptr[i], term_ptr[i + 1], threshold[i], op[i]
            col, c0 = term_col[t0], term_coef[t0]
            v = lo[i]
            for j in range(n):  # the first term
                v[j] = rows[j, col] * c0 if c0 != 1.0 else rows[j, col]
            for t in range(t0 + 1, t1):
                col, c = term_col[t], term_coef[t]
                for j in range(n):
                    v[j] = v[j] + (rows[j, col] * c if c != 1.0 else rows[j, col])
            for j in range(n):
                if o == OP_BELOW:
                    v[j] = th - v[j]
                elif o == OP_ABOVE:
                    v[j] = v[j] - th
                else:
                    v[j] = -abs(v[j] - th)
                hi[i, j] = v[j]
        elif k == K_NOT:
            a = arg_a[i]
            for j in range(n):
                lo[i, j] = -hi[a, j]
                hi[i, j] = -lo[a, j]
        elif k in (K_AND, K_OR, K_IMPLIES):
            a, b = arg_a[i], arg_b[i]
            for j in range(n):
                alo, ahi = lo[a, j], hi[a, j]
                if k == K_IMPLIES:
                    alo, ahi = -ahi, -alo
                blo, bhi = lo[b, j], hi[b, j]
                if k == K_AND:
                    lo[i, j] = min(alo, blo)
                    hi[i, j] = min(ahi, bhi)
                else:
                    lo[i, j] = max(alo, blo)
                    hi[i, j] = max(ahi, bhi)
        else:  # K_MIN (G) or K_MAX (F) over the window, the child's range where it may grow
            a, is_min = arg_a[i], k == K_MIN
            _window(lo[a], w0[i], w1[i], is_min, dq, lo[i])
            _window(hi[a], w0[i], w1[i], is_min, dq, hi[i])
            grow = n if w1[i] < 0 else min(w1[i], n)  # the last `grow` may still grow
            if is_min and value_lo[i] < math.inf:
                for j in range(n - grow, n):
                    lo[i, j] = min(lo[i, j], value_lo[i])
            elif not is_min and value_hi[i] > -math.inf:
                for j in range(n - grow, n):
                    hi[i, j] = max(hi[i, j], value_hi[i])


def run(rows: np.ndarray, p: Plan, lo: np.ndarray, hi: np.ndarray) -> None:
    """`evaluate` with the plan's arrays."""
    evaluate(rows, p.nodes_i, p.nodes_f, p.term_ptr, p.term_col, p.term_coef, lo, hi)


@njit(cache=True)
def span_extreme(a: np.ndarray, s: int, e: int, is_min: bool) -> float:
    """min (or max) of a[s:e], e > s: numpy's `.min()` cost more per call than these
    short spans."""
    v = a[s]
    for k in range(s + 1, e):
        v = min(v, a[k]) if is_min else max(v, a[k])
    return v
