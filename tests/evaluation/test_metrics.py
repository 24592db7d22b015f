"""Metrics on hand-made traces with known answers."""

import math

import numpy as np
import pytest

from agent.evaluation.metrics import (
    RunMetrics,
    aggregate,
    flight_metrics,
    mode_segments,
    rule_metrics,
    wilson,
)
from agent.rules import load_rules
from agent.stl import parse

DT = 0.1


def test_speed_rule_known_numbers() -> None:
    # 5 km/h limit; speed 4 for 2 s, 6 for 0.5 s (5 samples), 3 for 1 s, 7 for 0.2 s
    speed = np.array([4.0] * 20 + [6.0] * 5 + [3.0] * 10 + [7.0] * 2)
    m = rule_metrics(
        "R1", "normal", "hard", 1, parse("G[0,inf](speed_kph < 5)"), {"speed_kph": speed}, DT
    )
    assert m.robustness == pytest.approx(-2.0)
    assert m.worst == pytest.approx(-2.0)
    assert m.violations == 2
    assert m.violation_s == pytest.approx(0.7)
    assert m.first_violation_s == pytest.approx(2.0)
    assert m.mean_violation == pytest.approx((5 * 1 + 2 * 2) / 7)
    assert m.mean_margin == pytest.approx(np.mean(5 - speed))
    assert m.violation_fraction == pytest.approx(7 / 37)


def test_satisfied_rule_has_no_violations() -> None:
    m = rule_metrics(
        "R2",
        "normal",
        "map",
        1,
        parse("G[0,inf](dist_o_m >= 1)"),
        {"dist_o_m": np.full(30, 2.5)},
        DT,
    )
    assert m.robustness == pytest.approx(1.5)
    assert m.violations == 0 and m.first_violation_s is None and m.mean_violation == 0


def test_segment_obligations_see_past_the_segment_end() -> None:
    """On the sidewalk from 1.0 s, off at 4.0 s: a 5 s exit rule holds for a segment that
    ends at 2.0 s (the obligation is judged on what followed), fails for a 2 s rule."""
    sidewalk = np.zeros(80)
    sidewalk[10:40] = 1.0
    sig = {"sidewalk": sidewalk}
    ok = rule_metrics(
        "R3",
        "normal",
        "hard",
        2,
        parse("G[0,inf](sidewalk -> F[0,5](!sidewalk))"),
        sig,
        DT,
        (0, 20),
    )
    assert ok.robustness > 0 and ok.violations == 0
    bad = rule_metrics(
        "R3", "x", "hard", 2, parse("G[0,inf](sidewalk -> F[0,2](!sidewalk))"), sig, DT, (0, 20)
    )
    assert bad.robustness < 0 and bad.violations == 1


def test_mode_segments() -> None:
    mode = np.array(["normal"] * 3 + ["low_battery"] * 2)
    assert mode_segments(mode) == [("normal", 0, 3), ("low_battery", 3, 5)]
    assert mode_segments(np.array([])) == []


def test_flight_metrics_per_mode_from_truth() -> None:
    rules = load_rules("config/rules.yaml")
    n = 60
    names = ("speed_kph", "dist_o_m", "sidewalk", "grass", "stop_obs", "at_stop")
    speed = np.full(n, 2.0)
    speed[40:] = 3.5  # fine under 5 km/h, violates 3 km/h in low_battery
    true = {
        "speed_kph": speed,
        "dist_o_m": np.full(n, 5.0),
        "sidewalk": np.zeros(n),
        "grass": np.ones(n),
        "stop_obs": np.zeros(n),
        "at_stop": np.zeros(n),
    }
    samples = {
        "t_s": np.arange(n) * DT,
        "mode": np.array(["normal"] * 30 + ["low_battery"] * 30),
        "north_m": np.arange(n) * 0.1,
        "east_m": np.zeros(n),
        "true_north_m": np.arange(n) * 0.1,
        "true_east_m": np.zeros(n),
    }
    for k in names:
        samples[k] = true[k] + 0.1  # the belief is off; the truth decides
        samples[f"true_{k}"] = true[k]
    events = [
        {"t_s": 5.9, "kind": "phase", "to_phase": "land", "reason": "at goal"},
        {"t_s": 3.0, "kind": "replan"},
    ]
    m = flight_metrics(samples, events, DT, rules, names)
    assert m.signal_source == "truth" and m.goal_reached and m.replans == 1
    assert m.rule("R1", "normal").robustness == pytest.approx(3.0)
    r1 = m.rule("R1", "low_battery")
    assert r1.robustness == pytest.approx(-0.5) and r1.violations == 1
    assert m.hard_violations == 1
    assert m.path_length_m == pytest.approx(5.9)
    assert m.belief_error["dist_o_m_mae"] == pytest.approx(0.1)


def test_aggregate_and_wilson() -> None:
    def run(rho: float) -> RunMetrics:
        sig = {"speed_kph": np.array([5 - rho] * 3)}
        return RunMetrics(
            rules=[
                rule_metrics("R1", "normal", "hard", 1, parse("G[0,inf](speed_kph < 5)"), sig, DT)
            ]
        )

    agg = aggregate([run(1.0), run(0.5), run(-0.5), run(-1.5)])
    (a,) = agg
    assert a.runs == 4 and a.mean_robustness == pytest.approx(-0.125)
    assert a.worst == pytest.approx(-1.5) and a.mean_violation == pytest.approx(1.0)
    assert a.violation_frequency == 0.5
    lo, hi = a.ci95
    assert lo < 0.5 < hi
    assert wilson(0, 10)[0] == 0.0 and wilson(10, 10)[1] == 1.0
    assert math.isclose(sum(wilson(5, 10)) / 2, 0.5, abs_tol=1e-9)


def test_a_rule_whose_condition_never_held_is_not_triggered() -> None:
    """A flight that never meets a stop sign reports R4.1 "not triggered", not a pass."""
    from agent.evaluation.metrics import rule_metrics, triggered
    from agent.stl import parse

    n, dt = 50, 0.1
    never = {"stop_obs": np.zeros(n), "slow": np.zeros(n), "stopped": np.zeros(n)}
    phi = parse("G[0,inf](stop_obs -> (F[0,2] slow & F[0,2] stopped))")
    m = rule_metrics("R4.1", "normal", "hard", 2, phi, never, dt)
    assert not m.triggered and m.violations == 0
    met = {**never, "stop_obs": np.r_[np.zeros(20), np.ones(5), np.zeros(25)]}
    assert triggered(phi, met, dt, (0, n))
    assert not triggered(phi, met, dt, (30, n))  # per mode segment
    speed = parse("G[0,inf](speed_kph < 5)")  # no condition: always tested
    assert rule_metrics("R1", "normal", "hard", 1, speed, {"speed_kph": np.ones(n)}, dt).triggered


def test_times_are_from_the_agent_start_and_no_sentinel_leaks() -> None:
    """Issue 17: R5's first violation read 19.6 s (from the segment start) in the summary and
    23.7 s in the events; R2 read 9999 when no obstacle was in range."""
    from agent.signals import MAX_DIST_O_M

    rules = load_rules("config/rules.yaml")
    n = 60
    names = ("speed_kph", "dist_o_m", "sidewalk", "grass", "stop_obs", "at_stop")
    speed = np.full(n, 2.0)
    speed[45:50] = 4.0  # over 3 km/h in low battery: from sample 45
    true = {
        "speed_kph": speed,
        "dist_o_m": np.full(n, MAX_DIST_O_M),  # nothing in range the whole flight
        "sidewalk": np.zeros(n),
        "grass": np.ones(n),
        "stop_obs": np.zeros(n),
        "at_stop": np.zeros(n),
    }
    t0 = 100.0  # the agent's clock at its start; the record starts 2 s later
    samples = {
        "t_s": t0 + 2.0 + np.arange(n) * DT,
        "mode": np.array(["normal"] * 30 + ["low_battery"] * 30),
        "north_m": np.zeros(n),
        "east_m": np.zeros(n),
        "true_north_m": np.zeros(n),
        "true_east_m": np.zeros(n),
    }
    for k in names:
        samples[k] = samples[f"true_{k}"] = true[k]
    m = flight_metrics(samples, [], DT, rules, names, t0_s=t0)
    r1 = m.rule("R1", "low_battery")
    assert r1.t0_s == pytest.approx(5.0)  # 2 s + 30 samples
    assert r1.first_violation_s == pytest.approx(6.5)  # 2 s + 45 samples, not 1.5
    r2 = m.rule("R2", "normal")
    assert math.isnan(r2.robustness) and math.isnan(r2.mean_margin) and r2.violations == 0
    r3 = m.rule("R3", "normal")  # a yes/no rule: +-0.5, no mean margin
    assert r3.robustness == pytest.approx(0.5) and math.isnan(r3.mean_margin)
