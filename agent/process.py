"""Process-wide settings for the flight process."""

from __future__ import annotations

import gc
import sys

CONTROL_SWITCH_INTERVAL_S = 0.001


def tune_for_control() -> None:
    """Shorter GIL switch interval (default 5 ms): a CPU-bound worker thread (perception,
    planning) then delays the control loop's wake-up by at most ~1 ms per hand-off instead of
    5 ms. Objects alive at start-up are frozen out of the garbage collector's scans."""
    sys.setswitchinterval(CONTROL_SWITCH_INTERVAL_S)
    gc.freeze()
