"""Our simulated vehicle against real PX4 (issue 14, item 4): the setpoints of the recorded
PX4 SITL flight (tests/data/px4_telemetry.npz) replayed through `sitl.dynamics`, compared
with SIH's true velocity. The numbers are docs/BENCHMARKS.md's ("Simulated vehicle against
PX4"): the simulator is not fitted yet, and this pins how far off it is."""

from __future__ import annotations

from pathlib import Path

import pytest

from sitl.dynamics import DynamicsParams
from sitl.vehicle_fit import Recording, response_error

DATA = Path(__file__).resolve().parents[1] / "data" / "px4_telemetry.npz"


def test_our_vehicle_against_px4s_truth_as_documented() -> None:
    rec = Recording.load(DATA)
    ours = response_error(rec, DynamicsParams())
    assert ours["samples"] > 800
    assert ours["rms_m_s"] == pytest.approx(0.48, abs=0.02)
    # PX4's true velocity answers setpoints far more slowly than our 0.35 s response: a 1 s
    # response explains it better (still 0.37 m/s RMS: PX4 flies on its own estimate)
    slow = response_error(rec, DynamicsParams(tau_s=1.0))
    assert slow["rms_m_s"] < ours["rms_m_s"] - 0.08
