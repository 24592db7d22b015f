"""Frame sources: OpenCV VideoCapture on a device index, a file, or an RTSP/HTTP (MJPEG) URL.

A reader thread keeps only the newest frame in a one-slot buffer (never a growing queue),
stamps it, counts frames that were replaced before anyone took them, reconnects with
exponential backoff when the source fails, and reports a source that stopped delivering.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np

from ..logs import get_logger

log = get_logger("camera")


@dataclass(frozen=True)
class Frame:
    image_bgr: np.ndarray
    t_s: float  # time.monotonic() at capture: the same clock as the asyncio loop
    seq: int


@dataclass(frozen=True)
class SourceStatus:
    connected: bool
    frames: int
    dropped: int
    reconnects: int
    last_frame_age_s: float
    stalled: bool
    error: str


class FrameSource:
    """`start()`, then `latest()` (non-blocking) or `wait_newer(seq, timeout)` from any thread."""

    def __init__(
        self,
        source: int | str,
        stale_after_s: float = 2.0,
        backoff_s: float = 0.5,
        max_backoff_s: float = 8.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.source = source
        self.stale_after_s = stale_after_s
        self.backoff_s = backoff_s
        self.max_backoff_s = max_backoff_s
        self.clock = clock
        self._cond = threading.Condition()
        self._frame: Frame | None = None
        self._taken_seq = -1
        self._frames = self._dropped = self._reconnects = 0
        self._connected = False
        self._error = ""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._reported_stall = False

    def start(self) -> FrameSource:
        self._thread = threading.Thread(target=self._run, name=f"camera-{self.source}", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        with self._cond:
            self._cond.notify_all()

    def __enter__(self) -> FrameSource:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def _open(self) -> cv2.VideoCapture | None:
        cap = cv2.VideoCapture(self.source)
        if not cap.isOpened():
            cap.release()
            return None
        return cap

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                self._read_until_failure()
            except Exception as e:  # the reader thread must not die silently
                self._error, self._connected = f"reader failed: {e!r}", False
                self._stop.wait(self.backoff_s)

    def _read_until_failure(self) -> None:
        backoff = self.backoff_s
        while not self._stop.is_set():
            cap = self._open()
            if cap is None:
                self._set_disconnected(f"cannot open {self.source!r}")
                self._stop.wait(backoff)
                backoff = min(backoff * 2, self.max_backoff_s)
                self._reconnects += 1
                continue
            self._connected, self._error = True, ""
            log.info("camera connected", source=str(self.source))
            backoff = self.backoff_s
            try:
                while not self._stop.is_set():
                    ok, img = cap.read()
                    if not ok or img is None:
                        self._set_disconnected(f"{self.source!r} stopped delivering frames")
                        break
                    self._put(img)
            finally:
                cap.release()
            if not self._stop.is_set():
                self._reconnects += 1
                self._stop.wait(backoff)
                backoff = min(backoff * 2, self.max_backoff_s)

    def _set_disconnected(self, error: str) -> None:
        if self._connected or self._error != error:
            log.warning("camera source failed", error=error)
        self._connected, self._error = False, error

    def _put(self, img: np.ndarray) -> None:
        with self._cond:
            if self._frame is not None and self._frame.seq != self._taken_seq:
                self._dropped += 1  # replaced before anyone took it
            self._frames += 1
            self._frame = Frame(img, self.clock(), self._frames)
            self._reported_stall = False
            self._cond.notify_all()

    def latest(self) -> Frame | None:
        with self._cond:
            f = self._frame
            if f is not None:
                self._taken_seq = f.seq
            return f

    def wait_newer(self, seq: int, timeout_s: float) -> Frame | None:
        """The newest frame with a sequence number above `seq`, or None after the timeout."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while (self._frame is None or self._frame.seq <= seq) and not self._stop.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(left)
            f = self._frame
            if f is None or f.seq <= seq:
                return None
            self._taken_seq = f.seq
            return f

    def status(self) -> SourceStatus:
        with self._cond:
            age = self.clock() - self._frame.t_s if self._frame else float("inf")
            stalled = age > self.stale_after_s
            if stalled and not self._reported_stall:
                self._reported_stall = True
                log.error("camera stalled: no frame", age_s=round(age, 2), source=str(self.source))
            return SourceStatus(
                self._connected,
                self._frames,
                self._dropped,
                self._reconnects,
                age,
                stalled,
                self._error,
            )
