"""The estimator replayed on telemetry recorded from real PX4 SITL (issue 14: "42 telemetry
rejected: outlier NIS" warnings in bursts, then a filter reset, while PX4's own estimate was
smooth, and the agent's position 0.3-0.9 m behind PX4's). The recording is
`tests/data/px4_telemetry.npz`, written by `python -m bench.px4_telemetry` (take-off, four
legs with hard starts and stops at right angles, landing)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent.estimation import PX4_TELEMETRY_STD, StateEstimator
from agent.link import StateSample

DATA = Path(__file__).resolve().parents[1] / "data" / "px4_telemetry.npz"


def _replay(est: StateEstimator) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """(PX4's samples, the estimate right after each, the rejection counts)."""
    with np.load(DATA) as z:
        states = z["states"]
    out = np.zeros((len(states), 6))
    for k, row in enumerate(states):
        est.update(StateSample(*(float(x) for x in row)))
        e = est.estimate
        out[k] = (*e.pos_ned_m, *e.vel_ned_m_s)
    return states, out, dict(est.rejected)


def _lag(est: StateEstimator) -> tuple[np.ndarray, dict[str, int]]:
    states, out, rejected = _replay(est)
    return np.linalg.norm(out[:, :3] - states[:, 1:4], axis=1), rejected


def _px4() -> StateEstimator:
    """The estimator as PX4 flights configure it (`sitl.px4_sih`)."""
    return StateEstimator(pos_std_m=PX4_TELEMETRY_STD[0], vel_std_m_s=PX4_TELEMETRY_STD[1])


def test_px4s_telemetry_is_accepted_and_followed() -> None:
    states, _, _ = _replay(_px4())
    assert len(states) > 1000 and states[-1, 0] - states[0, 0] > 40  # a whole flight
    lag, rejected = _lag(_px4())
    assert rejected == {}, rejected  # PX4's estimate is smooth: nothing to reject
    assert np.percentile(lag, 99) < 0.2 and lag.max() < 0.25, (lag.max(), rejected)


@pytest.mark.parametrize(
    ("old", "kwargs"),
    [
        ("equal weights (our simulator's default)", {}),
        (
            "equal weights, reset after 15",
            {"pos_std_m": 0.1, "vel_std_m_s": 0.1, "reset_after": 15},
        ),
    ],
)
def test_the_old_weighting_gates_px4_and_falls_behind(old: str, kwargs: dict[str, float]) -> None:
    """The simulator's weighting (and the estimator as it was) on the same recording: the
    issue's "outlier NIS" bursts and the position behind PX4's (42 rejections with the reset
    after 15, as the issue saw). PX4 flights must not fly with it."""
    lag, rejected = _lag(StateEstimator(**kwargs))  # type: ignore[arg-type]
    assert rejected.get("outlier", 0) >= 5 and np.percentile(lag, 99) > 0.3, (old, rejected)
