"""Estimator: NaN, late and outlier samples rejected; bounded error on a noisy flight."""

from __future__ import annotations

import math

import numpy as np

from agent.estimation import StateEstimator
from agent.link import StateSample


def sample(t, n, e=0.0, d=-5.0, vn=0.0, ve=0.0, vd=0.0):
    return StateSample(t, n, e, d, vn, ve, vd)


def test_nan_and_late_samples_are_rejected():
    est = StateEstimator()
    assert est.update(sample(0.0, 0.0)).accepted
    assert not est.update(sample(0.1, math.nan)).accepted
    assert not est.update(StateSample(0.2, 0, 0, 0, math.inf, 0, 0)).accepted
    assert est.update(sample(0.3, 0.0)).accepted
    late = est.update(sample(0.25, 0.0))
    assert not late.accepted and "late" in late.reason
    assert est.rejected == {"non-finite sample": 2, "late sample": 1}
    assert est.estimate.t_s == 0.3


def test_outlier_is_gated_then_a_persistent_jump_resets():
    est = StateEstimator(reset_after=5)
    for k in range(20):
        est.update(sample(k * 0.05, 0.0))
    jump = est.update(sample(1.0, 25.0))
    assert not jump.accepted and jump.nis > est.gate
    assert abs(est.estimate.pos_ned_m[0]) < 0.1
    for k in range(1, 5):
        est.update(sample(1.0 + k * 0.05, 25.0))
    assert est.rejected.get("reset") == 1
    assert abs(est.estimate.pos_ned_m[0] - 25.0) < 0.5


def test_error_bounded_on_a_noisy_straight_flight():
    """Straight line at 1.2 m/s, 30 Hz telemetry with 0.3 m / 0.15 m/s noise: the estimate's
    RMS position error stays under 0.15 m (half the measurement noise) and its velocity
    error under 0.1 m/s."""
    rng = np.random.default_rng(3)
    est = StateEstimator(pos_std_m=0.3, vel_std_m_s=0.15, accel_noise_m_s2=0.5)
    pos_err, vel_err = [], []
    for k in range(900):
        t = k / 30
        n_true = 1.2 * t
        s = sample(
            t,
            n_true + rng.normal(0, 0.3),
            rng.normal(0, 0.3),
            -5 + rng.normal(0, 0.3),
            1.2 + rng.normal(0, 0.15),
            rng.normal(0, 0.15),
            rng.normal(0, 0.15),
        )
        est.update(s)
        if k > 60:
            e = est.estimate
            pos_err.append(math.dist(e.pos_ned_m, (n_true, 0.0, -5.0)))
            vel_err.append(math.dist(e.vel_ned_m_s, (1.2, 0.0, 0.0)))
    assert math.sqrt(np.mean(np.square(pos_err))) < 0.15 * math.sqrt(3)
    assert math.sqrt(np.mean(np.square(vel_err))) < 0.1 * math.sqrt(3)
    assert sum(est.rejected.values()) < 5  # the gate does not reject honest noise


def test_predict_at_extrapolates():
    est = StateEstimator()
    for k in range(30):
        est.update(sample(k * 0.1, k * 0.1, vn=1.0))
    p = est.predict_at(3.9)
    assert abs(p.pos_ned_m[0] - 3.9) < 0.05
    assert p.speed_kph == p.speed_m_s * 3.6


def test_the_camera_height_comes_from_a_fresh_valid_distance_reading() -> None:
    """The ground projection needs the height above the ground: a valid downward distance
    reading within RANGE_MAX_AGE_S of the frame gives it, anything else falls back on the
    estimate's down (no sensor, stale, out of its span, NaN, zero)."""
    from agent.estimation import RANGE_MAX_AGE_S, camera_down_m
    from agent.link import RangeSample

    good = RangeSample(10.0, 4.3, 0.1, 40.0)
    assert camera_down_m(-4.98, good, 10.1) == (-4.3, True)
    assert camera_down_m(-4.98, None, 10.1) == (-4.98, False)
    assert camera_down_m(-4.98, good, 10.0 + RANGE_MAX_AGE_S + 0.01) == (-4.98, False)
    assert camera_down_m(-4.98, good, 10.0 - RANGE_MAX_AGE_S - 0.01) == (-4.98, False)
    for bad in (50.0, 0.05, 0.0, float("nan")):
        r = RangeSample(10.0, bad, 0.0 if bad == 0.0 else 0.1, 40.0)
        assert camera_down_m(-4.98, r, 10.0) == (-4.98, False), bad
