"""The window around a violation, on a hand-made trace with a known answer: what a reader of
a CI failure (whose record is gone) is told about the moment a hard rule broke."""

from __future__ import annotations

import numpy as np
import pytest

from agent.evaluation.metrics import flight_metrics
from agent.evaluation.timeline import markdown_lines, violation_windows
from agent.rules import load_rules

DT = 0.1
NAMES = ("speed_kph", "dist_o_m", "sidewalk", "grass", "stop_obs", "at_stop")


def _trace() -> tuple[dict[str, np.ndarray], list[dict]]:
    """40 s from 1 s after the agent's start; the truth on the sidewalk from 11.0 s to
    19.2 s (8.2 s, the rule allows 5 s) while the belief thinks it left at 13.0 s; the agent
    commands 0.5 km/h there."""
    n, t0 = 400, 50.0
    true_sw = np.zeros(n)
    true_sw[100:182] = 1.0
    believed_sw = np.zeros(n)
    believed_sw[100:120] = 1.0
    cmd = np.full(n, 4.0 / 3.6)
    cmd[100:182] = 0.5 / 3.6
    samples = {
        "t_s": t0 + 1.0 + np.arange(n) * DT,  # the record starts 1 s after the agent
        "mode": np.array(["normal"] * n),
        "phase": np.array(["fly"] * n),
        "north_m": np.arange(n) * 0.1,
        "east_m": np.zeros(n),
        "true_north_m": np.arange(n) * 0.1 + 0.3,
        "true_east_m": np.zeros(n),
        "speed_kph": np.full(n, 2.0),
        "true_speed_kph": np.full(n, 2.0),
        "setpoint_north_m_s": cmd,
        "setpoint_east_m_s": np.zeros(n),
    }
    base = {"dist_o_m": 5.0, "grass": 1.0, "stop_obs": 0.0, "at_stop": 0.0}
    for k in NAMES[1:]:
        samples[k] = samples[f"true_{k}"] = np.full(n, base.get(k, 0.0))
    samples["sidewalk"], samples["true_sidewalk"] = believed_sw, true_sw
    events = [
        {"t_s": t0 + 12.0, "kind": "shield", "departure_guard": 40},
        {"t_s": t0 + 2.0, "kind": "replan", "reason": "long before"},
        {"t_s": t0 + 15.0, "kind": "rules_active", "mode": "normal"},  # says nothing here
    ]
    return samples, events


def test_the_window_shows_the_truth_the_belief_the_command_and_the_events() -> None:
    rules = load_rules("config/rules.yaml")
    samples, events = _trace()
    (w,) = violation_windows(samples, events, DT, rules, NAMES, t0_s=50.0, step_s=1.0)
    # R3 in normal mode: `sidewalk -> F[0,5] !sidewalk` fails from entry (11.0 s from the
    # agent's start) until 5 s before the exit (19.2 - 5.0 = 14.2 s); summary.json agrees
    m = flight_metrics(samples, events, DT, rules, NAMES, t0_s=50.0)
    r3 = m.rule("R3", "normal")
    assert (w.rule_id, w.mode) == ("R3", "normal")
    assert w.first_s == pytest.approx(r3.first_violation_s) == pytest.approx(11.0)
    assert w.last_s == pytest.approx(14.1)
    assert w.worst == pytest.approx(-0.5)
    times = [r["t_s"] for r in w.rows]
    # from 3 s before the first violating sample to the run's end plus the rule's 5 s
    assert times[0] == pytest.approx(8.0) and times[-1] == pytest.approx(19.1, abs=0.11)
    assert pytest.approx(11.0) in times and pytest.approx(14.1) in times
    at = {round(r["t_s"], 1): r for r in w.rows}
    assert at[14.0]["true_sidewalk"] == 1.0 and at[14.0]["sidewalk"] == 0.0
    assert at[14.0]["command_kph"] == pytest.approx(0.5)
    assert at[14.0]["true_ne_m"] == pytest.approx((13.3, 0.0))
    assert at[14.0]["body"] == pytest.approx(-0.5) and at[16.0]["body"] == pytest.approx(0.5)
    assert [e["kind"] for e in w.events] == ["shield"]  # in the window and not quiet
    assert w.events[0]["t_s"] == pytest.approx(12.0)
    text = "\n".join(markdown_lines([w]))
    assert "### R3 (normal): violated from 11.0 s to 14.1 s, worst -0.50" in text
    assert "- 12.0 s shield: departure_guard=40" in text


def test_no_violation_no_window() -> None:
    rules = load_rules("config/rules.yaml")
    samples, events = _trace()
    samples["true_sidewalk"] = samples["sidewalk"]  # off within 2 s
    assert violation_windows(samples, events, DT, rules, NAMES, t0_s=50.0) == []
    assert markdown_lines([]) == []


def test_the_report_has_the_window_only_when_a_hard_rule_broke(tmp_path) -> None:
    from agent.evaluation.record import Record
    from agent.evaluation.report import markdown

    rules = load_rules("config/rules.yaml")
    samples, events = _trace()
    rec = Record(tmp_path, DT, samples, events, [], {"clock_t0_s": 50.0, "scenario": "t"})
    md = markdown(rec, flight_metrics(samples, events, DT, rules, NAMES, 50.0), [], rules)
    assert "## Violations" in md and "### R3 (normal): violated from 11.0 s" in md
    samples["true_sidewalk"] = samples["sidewalk"]
    md = markdown(rec, flight_metrics(samples, events, DT, rules, NAMES, 50.0), [], rules)
    assert "## Violations" not in md


def test_a_report_rewritten_from_a_px4_record_keeps_its_battery_case(tmp_path) -> None:
    """`safenav report` on a `sim --px4` record wrote a summary without `px4_battery` (the
    CLI added it after the report): now the report reads it from the record's meta."""
    from agent.evaluation.record import Record
    from agent.evaluation.report import write_report

    rules = load_rules("config/rules.yaml")
    samples, events = _trace()
    px4 = {"launcher": "/x/run-px4-sih", "low_battery_case": True}
    rec = Record(tmp_path, DT, samples, events, [], {"clock_t0_s": 50.0, "px4": px4})
    summ = write_report(rec, rules, tmp_path, figures=False)
    assert (summ["px4"], summ["px4_battery"]) == ("/x/run-px4-sih", "low")
    rec.meta["px4"]["low_battery_case"] = False
    assert write_report(rec, rules, tmp_path, figures=False)["px4_battery"] == "normal"
    rec.meta.pop("px4")
    assert "px4_battery" not in write_report(rec, rules, tmp_path, figures=False)
