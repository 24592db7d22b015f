"""Bounded channels between tasks: a latest-value slot and a fan-out broadcast.

Neither ever grows without bound: a slow consumer sees the newest values, not a backlog.
"""

from __future__ import annotations

import asyncio
from collections import deque
from collections.abc import AsyncIterator
from typing import Generic, TypeVar

T = TypeVar("T")


class Latest(Generic[T]):
    """Holds the newest value; `wait_newer` waits for a value newer than one already seen."""

    def __init__(self) -> None:
        self._value: T | None = None
        self._version = 0
        self._changed = asyncio.Event()

    def put(self, value: T) -> None:
        self._value = value
        self._version += 1
        self._changed.set()

    def get(self) -> T | None:
        return self._value

    @property
    def version(self) -> int:
        return self._version

    async def wait_newer(self, version: int) -> tuple[int, T]:
        while self._version <= version or self._value is None:
            self._changed.clear()
            await self._changed.wait()
        return self._version, self._value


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

    async def subscribe(self) -> AsyncIterator[T]:
        q: deque[T] = deque(maxlen=self.maxlen)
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
