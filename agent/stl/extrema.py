"""Monotone-deque extrema: O(1) amortised push, expiry by index, min and max."""

from __future__ import annotations

from collections import deque

INF = float("inf")


class SlidingExtrema:
    """Min and max of the values pushed with index >= a moving lower bound."""

    __slots__ = ("_mins", "_maxs")

    def __init__(self) -> None:
        self._mins: deque[tuple[int, float]] = deque()
        self._maxs: deque[tuple[int, float]] = deque()

    def push(self, index: int, value: float) -> None:
        mins = self._mins
        while mins and mins[-1][1] >= value:
            mins.pop()
        mins.append((index, value))
        maxs = self._maxs
        while maxs and maxs[-1][1] <= value:
            maxs.pop()
        maxs.append((index, value))

    def expire_below(self, index: int) -> None:
        mins = self._mins
        while mins and mins[0][0] < index:
            mins.popleft()
        maxs = self._maxs
        while maxs and maxs[0][0] < index:
            maxs.popleft()

    def __bool__(self) -> bool:
        return bool(self._mins)

    @property
    def min(self) -> float:
        return self._mins[0][1] if self._mins else INF

    @property
    def max(self) -> float:
        return self._maxs[0][1] if self._maxs else -INF
