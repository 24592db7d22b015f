"""The one clock abstraction: all agent time is the running event loop's time.

In flight the loop is asyncio's default (monotonic wall clock); in lockstep simulation it is
a loop whose clock jumps to the next timer when every task is idle, so the same code runs
unchanged, only faster. Pure modules take times as arguments and never read a clock.
"""

from __future__ import annotations

import asyncio
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float: ...

    async def sleep(self, seconds: float) -> None: ...


class LoopClock:
    """Seconds on the running event loop's clock."""

    def now(self) -> float:
        return asyncio.get_running_loop().time()

    async def sleep(self, seconds: float) -> None:
        await asyncio.sleep(seconds)
