"""Online robustness monitor: bounds on the final robustness after every sample.

`OnlineMonitor(phi, dt).update(sample)` returns a `Verdict(lower, upper, status)` with
`lower <= final offline robustness <= upper` for every possible continuation of the trace
(including its ending now); bounds only tighten, so statuses are monotone: `violated` from
the first sample where `upper < 0`, `satisfied` from the first where `lower > 0`.

Every operator finalises its exact value at index k as soon as its window has been seen
(k + horizon samples), with monotone deques: O(1) amortised per sample per operator whatever
the window length, memory bounded by the windows, and no fixed output delay: a `G` at the
top reports a violation at the sample that makes it certain. Values not seen yet are bounded
by the static ranges of the signals (`ranges=`, default unbounded).

Two implementations with the same semantics: a compiled straight-line function per formula
(`compiled.py`, the fast path) and reference operator objects (`operators.py`), used for
`U` and for unbounded `G`/`F` nested under a temporal operator (documented exceptions: `U`
finalises with O(window) work; such nested unbounded operators keep their child's values).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .compiled import CompiledMonitor, supports
from .extrema import INF
from .offline import SignalError
from .operators import build
from .syntax import Formula, signals_of

Interval = tuple[float, float]


@dataclass(frozen=True)
class Verdict:
    """Bounds on the final robustness of the whole trace, given the samples so far."""

    lower: float
    upper: float
    status: str  # "violated" | "satisfied" | "undecided"


class _ReferenceMonitor:
    """The reference operators (`operators.py`) behind the same interface as the compiled one."""

    def __init__(self, phi: Formula, dt: float, ranges: Mapping[str, Interval]) -> None:
        self._ops, self._root, self._ring = build(phi, ranges, dt)
        self._ranges = ranges
        self._signals = tuple(sorted(signals_of(phi)))
        self.samples = 0
        self._verdict = Verdict(-INF, INF, "undecided")

    def update(self, sample: Mapping[str, float]) -> Verdict:
        for name in self._signals:
            v = sample.get(name)
            if v is None:
                raise SignalError(f"sample lacks signal '{name}'")
            lo, hi = self._ranges.get(name, (-INF, INF))
            if not (math.isfinite(v) and lo <= v <= hi):
                raise SignalError(
                    f"signal '{name}' is {v}: not finite or outside its declared range "
                    f"[{lo}, {hi}] at sample {self.samples}"
                )
        self.samples += 1
        m = self.samples
        if self._ring is not None:
            self._ring.append(tuple(sample[n] for n in self._signals))
        for op in self._ops:
            op.step(sample, m)
        lo, hi = self._root.bounds0(m)
        old = self._verdict
        if lo > old.lower or hi < old.upper:
            lo, hi = max(lo, old.lower), min(hi, old.upper)
            status = "violated" if hi < 0 else "satisfied" if lo > 0 else "undecided"
            self._verdict = Verdict(lo, hi, status)
        return self._verdict

    def finish(self) -> float:
        for op in self._ops:
            op.flush(self.samples)
        return float(self._root.first)

    def stored_values(self) -> int:
        ring = len(self._ring) * len(self._signals) if self._ring is not None else 0
        return sum(op.stored_values() for op in self._ops) + ring


class OnlineMonitor:
    """Monitor one formula over a growing trace, one sample at a time.

    `ranges` optionally bounds signals (e.g. probabilities in [0, 1]): tighter bounds, and a
    sample outside its range is rejected. `compiled=False` forces the reference operators.
    """

    def __init__(
        self,
        phi: Formula,
        dt: float,
        ranges: Mapping[str, Interval] | None = None,
        *,
        compiled: bool = True,
    ) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        self.formula = phi
        self.dt = dt
        self.signals = tuple(sorted(signals_of(phi)))
        rng = dict(ranges or {})
        self._impl: Any = (
            CompiledMonitor(phi, dt, rng, Verdict)
            if compiled and supports(phi)
            else _ReferenceMonitor(phi, dt, rng)
        )
        self.compiled = isinstance(self._impl, CompiledMonitor)
        # bound directly: no delegation cost on the hot path
        self.update = self._impl.update  # type: ignore[method-assign,assignment]
        self._final: float | None = None

    def update(self, sample: Mapping[str, float]) -> Verdict:  # replaced per instance
        """Feed one sample (signal name -> value); the bounds on the final robustness."""
        raise NotImplementedError

    @property
    def samples(self) -> int:
        n: int = self._impl.samples
        return n

    @property
    def verdict(self) -> Verdict:
        if self._final is not None:
            return Verdict(self._final, self._final, _status(self._final, self._final))
        if self.samples == 0:
            return Verdict(-INF, INF, "undecided")
        return self._peek()

    def _peek(self) -> Verdict:
        state = getattr(self._impl, "_state", None)
        if state is not None:
            v: Verdict = state()["verdict"]
            return v
        ref: Verdict = self._impl._verdict
        return ref

    def stored_values(self) -> int:
        """How many values the monitor keeps (deques, queues, ring buffer): bounded by the
        windows unless `unbounded_memory(formula)` names a sub-formula."""
        n: int = self._impl.stored_values()
        return n

    @property
    def so_far(self) -> float:
        """Robustness so far, for logging: the nearest finite bound (the worst value seen,
        for a top-level `G`); the exact value once finished."""
        v = self.verdict
        return v.upper if math.isfinite(v.upper) else v.lower

    def finish(self) -> float:
        """End the trace: the exact robustness, equal to the offline value at sample 0."""
        if self._final is not None:
            return self._final
        if self.samples == 0:
            raise SignalError("cannot finish a monitor that received no samples")
        self._final = self._impl.finish()

        def closed(sample: Mapping[str, float]) -> Verdict:
            raise RuntimeError("monitor already finished")

        self.update = closed  # type: ignore[method-assign]
        return self._final


def _status(lo: float, hi: float) -> str:
    return "violated" if hi < 0 else "satisfied" if lo > 0 else "undecided"
