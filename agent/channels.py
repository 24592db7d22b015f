"""A bounded fan-out channel between tasks: a slow consumer sees the newest values, not
a backlog that grows without bound."""

from __future__ import annotations

import asyncio
from collections import deque
from collections.abc import AsyncIterator
from typing import Generic, TypeVar

T = TypeVar("T")


class Broadcast(Generic[T]):
    """Every subscriber gets every value, through its own queue of at most `maxlen`
    (the oldest is dropped when a subscriber falls behind; `dropped` counts them)."""

    def __init__(self, maxlen: int = 64) -> None:
        self.maxlen = maxlen
        self._subs: list[tuple[deque[T], asyncio.Event]] = []
        self.dropped = 0
        self.last: T | None = None

    def publish(self, value: T) -> None:
        self.last = value
        for q, ev in self._subs:
            if len(q) == self.maxlen:
                self.dropped += 1
            q.append(value)
            ev.set()

    async def subscribe(self, latest: bool = False) -> AsyncIterator[T]:
        """Every value from now on; with `latest`, the last one published first (for
        state-like streams published on change, such as PX4's status)."""
        q: deque[T] = deque(maxlen=self.maxlen)
        if latest and self.last is not None:
            q.append(self.last)
        ev = asyncio.Event()
        entry = (q, ev)
        self._subs.append(entry)
        try:
            while True:
                while not q:
                    ev.clear()
                    await ev.wait()
                yield q.popleft()
        finally:
            self._subs.remove(entry)
