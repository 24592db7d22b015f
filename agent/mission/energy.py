"""Energy: will the battery reach the goal before PX4's critical level? Pure.

The drain rate is the least-squares slope of the recent battery samples; the time left is
the charge above the critical level over that rate, less a reserve. The time needed is the
rest of the route at the speed it is flown.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def drain_percent_per_s(samples: Sequence[tuple[float, float]], min_span_s: float = 5.0) -> float:
    """Least-squares drain rate (positive while draining) of (t_s, percent) samples; NaN when
    they span less than `min_span_s` (too little to tell)."""
    if len(samples) < 3:
        return math.nan
    t = np.array([s[0] for s in samples], float)
    p = np.array([s[1] for s in samples], float)
    if t[-1] - t[0] < min_span_s:
        return math.nan
    slope = float(np.polyfit(t - t[0], p, 1)[0])
    return -slope


def seconds_left(percent: float, drain_per_s: float, critical_percent: float) -> float:
    """Seconds until `critical_percent` at the current rate (inf when not draining)."""
    if not math.isfinite(drain_per_s) or drain_per_s <= 1e-9:
        return math.inf
    return max(0.0, (percent - critical_percent) / drain_per_s)


def seconds_to_goal(route_left_s: float | None, dist_m: float, speed_m_s: float) -> float:
    """The rest of the route when one is flown, else the straight line at `speed_m_s` (a
    lower bound: any route is at least that long)."""
    if route_left_s is not None:
        return max(0.0, route_left_s)
    return dist_m / speed_m_s if speed_m_s > 0 else math.inf


def landing_spot_problem(signals: dict[str, float], pause_left_s: float = 0.0) -> str | None:
    """Why landing right here would break a hard rule, from the belief's signals (None when
    it would not): on the sidewalk the vehicle must leave within its exit time; at a stop
    sign it must stop and wait, and a vehicle descending in PX4's LAND drifts with the wind
    instead, also in the pause after arriving (seeds 173 and 175 of the paper campaign
    broke R3 and R4.1/R4.2 that way).
    The route being flown was screened against those rules, so the mission flies on until
    this clears, then lands."""
    if signals.get("sidewalk", 0.0) > 0.5:
        return "on the sidewalk"
    if signals.get("stop_obs", 0.0) > 0.5 or signals.get("at_stop", 0.0) > 0.5:
        return "at a stop sign"
    if pause_left_s > 0:
        return "in the pause at a stop sign"
    return None


def land_now(need_s: float, have_s: float, spot_problem: str | None, descent_s: float) -> bool:
    """Land when the goal is out of reach on the battery and the spot is fit, or at once when
    there is no time to fly on (only the descent is left before the reserve)."""
    if need_s <= have_s:
        return False
    return spot_problem is None or have_s <= descent_s
