"""O(n) sliding-window min/max over numpy arrays (van Herk / Gil-Werman), cut at the trace end.

`window_max(x, lo, hi)[k] = max(x[k+lo .. k+hi])` over the indices inside the trace, `-inf`
where that window is empty; `hi=None` is an unbounded (suffix) window. The cost is a few
vectorised passes over the array whatever the window length.
"""

from __future__ import annotations

import numpy as np

NEG_INF = -np.inf


def _blocked(z: np.ndarray, w: int, ufunc: np.ufunc, identity: float) -> np.ndarray:
    """ufunc-reduce of z[s:s+w] for every s in 0..len(z)-w (van Herk / Gil-Werman)."""
    m = len(z)
    nb = -(-m // w)
    padded = np.full(nb * w, identity)
    padded[:m] = z
    blocks = padded.reshape(nb, w)
    prefix = ufunc.accumulate(blocks, axis=1).ravel()
    suffix = ufunc.accumulate(blocks[:, ::-1], axis=1)[:, ::-1].ravel()
    out: np.ndarray = ufunc(suffix[: m - w + 1], prefix[w - 1 : m])
    return out


def _window(x: np.ndarray, lo: int, hi: int | None, ufunc: np.ufunc, identity: float) -> np.ndarray:
    n = len(x)
    out = np.full(n, identity)
    if lo >= n:
        return out
    shifted = x[lo:]
    ns = len(shifted)
    if hi is None or hi - lo + 1 >= ns:  # every window reaches the trace end: a suffix scan
        out[:ns] = ufunc.accumulate(shifted[::-1])[::-1]
        return out
    w = hi - lo + 1
    if w == 1:
        out[:ns] = shifted
        return out
    z = np.concatenate([shifted, np.full(w - 1, identity)])
    out[:ns] = _blocked(z, w, ufunc, identity)
    return out


def window_max(x: np.ndarray, lo: int, hi: int | None) -> np.ndarray:
    return _window(x, lo, hi, np.maximum, NEG_INF)


def window_min(x: np.ndarray, lo: int, hi: int | None) -> np.ndarray:
    return _window(x, lo, hi, np.minimum, np.inf)


def until_unbounded(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """u[k] = max over j >= k of min(b[j], min(a[k..j-1])): backward recursion
    u[k] = max(b[k], min(a[k], u[k+1])), u[n] = -inf."""
    n = len(a)
    out = np.empty(n)
    u = NEG_INF
    al = a.tolist()
    bl = b.tolist()
    for k in range(n - 1, -1, -1):
        ak = al[k]
        bk = bl[k]
        inner = ak if ak < u else u
        u = bk if bk > inner else inner
        out[k] = u
    return out


def shift(x: np.ndarray, d: int, fill: float) -> np.ndarray:
    """y[k] = x[k+d], `fill` past the end."""
    n = len(x)
    out = np.full(n, fill)
    if d < n:
        out[: n - d] = x[d:]
    return out
