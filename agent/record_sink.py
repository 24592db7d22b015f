"""The flight record as the running agent writes it: never raising into flight.

`RecordSink` wraps `evaluation.Recorder`: every write runs on one writer thread (real time;
in order) or inline (lockstep, deterministic), and any I/O error (disk full, read-only
folder, a folder that cannot be created) is logged once, counted per kind and the write
dropped; `lost` says what was lost, and the closing `end` event carries it when it can
still be written.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Any

from .evaluation.record import Recorder
from .logs import get_logger

log = get_logger("record")


class RecordSink:
    def __init__(self, open_recorder: Callable[[], Recorder] | None, threaded: bool) -> None:
        """`open_recorder` None: no record is kept (nothing counts as lost)."""
        self.lost: dict[str, int] = {}
        self.rec: Recorder | None = None
        self._enabled = open_recorder is not None
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="recorder") if threaded else None
        if open_recorder is not None:
            try:
                self.rec = open_recorder()
            except (OSError, ValueError) as e:
                self._lose("open", e)

    def code(self, column: str, value: str) -> float:
        return self.rec.code(column, value) if self.rec is not None else float("nan")

    def _lose(self, kind: str, err: BaseException) -> None:
        n = self.lost.get(kind, 0)
        self.lost[kind] = n + 1
        if n == 0:
            log.error("flight record write failed: dropping", kind=kind, error=str(err))

    def _run(self, kind: str, fn: Callable[[], Any]) -> None:
        def guarded() -> None:
            if self.rec is None:
                if self._enabled:
                    self.lost[kind] = self.lost.get(kind, 0) + 1
                return
            try:
                fn()
            except (OSError, ValueError) as e:  # ValueError: a file closed after an error
                self._lose(kind, e)

        if self._pool is None:
            guarded()
        else:
            try:
                self._pool.submit(guarded)
            except RuntimeError as e:  # the pool was shut down
                self._lose(kind, e)

    def sample(self, t_s: float, row: list[float]) -> None:
        self._run("sample", lambda: self.rec.sample(t_s, row))  # type: ignore[union-attr]

    def event(self, t_s: float, kind: str, **fields: Any) -> None:
        self._run("event", lambda: self.rec.event(t_s, kind, **fields))  # type: ignore[union-attr]

    def plan(
        self, t_s: float, reason: str, mode: str, candidates: list[dict[str, Any]], **route: Any
    ) -> None:
        self._run("plan", lambda: self.rec.plan(t_s, reason, mode, candidates, **route))  # type: ignore[union-attr]

    def costmap(self, why: str, arrays: Callable[[], dict[str, Any]]) -> None:
        """`arrays` is called on the writer thread (the snapshot's compression is slow)."""
        self._run("costmap", lambda: self.rec.costmap(why, **arrays()))  # type: ignore[union-attr]

    def close(self, t_s: float, **end: Any) -> None:
        """The `end` event (with what was lost), then close; waits for the writer."""
        self.event(t_s, "end", **end, record_lost=self.lost)
        self._run("close", lambda: self.rec.close())  # type: ignore[union-attr]
        if self._pool is not None:
            self._pool.shutdown(wait=True)
        if self.rec is not None and not self.rec.closed:
            with contextlib.suppress(Exception):
                self.rec.close()
