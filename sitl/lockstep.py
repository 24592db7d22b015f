"""Lockstep time: an asyncio event loop whose clock jumps to the next timer whenever every
task is idle, so code that sleeps and waits on `loop.time()` (the agent's one clock) runs
unchanged, only as fast as the CPU allows.

Real file descriptors (the loop's self-pipe for `call_soon_threadsafe` and signals) are still
polled, every `POLL_EVERY`-th turn and whenever nothing is scheduled, but nothing waits on the
wall clock. (A thread's `call_soon_threadsafe` callback is ready at once, without the poll;
the pipe only wakes a blocked loop, and this one never blocks.) With `charge_compute`, the
wall time each step of callbacks took is added to simulated time, so a slow segmenter or
planner still shows its latency.
"""

from __future__ import annotations

import asyncio
import selectors
import time
from collections.abc import Coroutine
from typing import Any, TypeVar

T = TypeVar("T")
POLL_EVERY = 32  # turns of the loop between two polls of its real fds (a syscall each)


class _JumpSelector(selectors.DefaultSelector):
    """select() never blocks: it polls real fds and moves the loop's clock by the timeout."""

    def __init__(self) -> None:
        super().__init__()
        self.loop: LockstepLoop | None = None
        self._turns = 0

    def select(self, timeout: float | None = None) -> list[tuple[selectors.SelectorKey, int]]:
        self._turns += 1
        events: list[tuple[selectors.SelectorKey, int]] = []
        if timeout is None or self._turns % POLL_EVERY == 0:
            events = super().select(0)
        loop = self.loop
        if loop is not None:
            loop._after_callbacks()
            if not events and timeout is not None and timeout > 0:
                loop.virtual_s += timeout
            elif not events and timeout is None:
                loop.idle_spins += 1
                if loop.idle_spins > 1000:  # nothing scheduled, nothing ready: a deadlock
                    raise RuntimeError("lockstep loop is idle with nothing scheduled")
        return events


class LockstepLoop(asyncio.SelectorEventLoop):
    def __init__(self, start_s: float = 0.0, charge_compute: bool = False) -> None:
        sel = _JumpSelector()
        super().__init__(sel)
        sel.loop = self
        self.virtual_s = start_s
        self.charge_compute = charge_compute
        self.idle_spins = 0
        self._wall_mark = time.perf_counter()
        self.compute_charged_s = 0.0

    def time(self) -> float:
        return self.virtual_s

    def _after_callbacks(self) -> None:
        now = time.perf_counter()
        if self.charge_compute:
            spent = now - self._wall_mark
            self.virtual_s += spent
            self.compute_charged_s += spent
        self._wall_mark = now
        self.idle_spins = 0 if self._ready else self.idle_spins  # type: ignore[attr-defined]


def run_lockstep(
    coro: Coroutine[Any, Any, T], charge_compute: bool = False
) -> tuple[T, float, float, float]:
    """Run `coro` on a lockstep loop: (result, simulated s, wall s, compute charged s)."""
    loop = LockstepLoop(charge_compute=charge_compute)
    wall0 = time.perf_counter()
    try:
        asyncio.set_event_loop(loop)
        result = loop.run_until_complete(coro)
        return result, loop.virtual_s, time.perf_counter() - wall0, loop.compute_charged_s
    finally:
        loop.run_until_complete(loop.shutdown_asyncgens())
        asyncio.set_event_loop(None)
        loop.close()
