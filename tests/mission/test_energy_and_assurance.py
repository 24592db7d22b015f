"""Pure pieces around the mission: the energy estimate, trigger monitors that re-arm with
each route, stop signs by identity."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent.assurance import MonitorParams, RuleMonitors, new_signs
from agent.mission import RulePredicted, RuleViolated, energy
from agent.rules import load_rules

RULES = load_rules("config/rules.yaml")


def test_drain_rate_is_the_least_squares_slope_of_whole_percent_readings():
    t = np.arange(0, 60, 0.5)
    pct = np.floor(40 - 0.4 * t)  # PX4 reports whole percent
    rate = energy.drain_percent_per_s(list(zip(t, pct, strict=True)))
    assert rate == pytest.approx(0.4, rel=0.03)
    assert math.isnan(energy.drain_percent_per_s([(0, 40), (1, 39.6), (2, 39.2)]))  # < 5 s
    assert energy.seconds_left(27.0, 0.4, 7.0) == pytest.approx(50.0)
    assert energy.seconds_left(27.0, 0.0, 7.0) == math.inf
    assert energy.seconds_to_goal(None, 20.0, 0.5) == 40.0
    assert energy.seconds_to_goal(12.0, 20.0, 0.5) == 12.0


def test_trigger_monitors_fire_once_per_route_and_again_after_rearm():
    mode = RULES.modes["low_battery"]
    mons = RuleMonitors(mode, MonitorParams(0.1, 0.1, RULES.signal_ranges))
    mons.rearm()
    ok = {"speed_kph": 1.0, "dist_o_m": 5.0, "sidewalk": 0.0, "grass": 1.0, "stop_obs": 0.0}
    ok["at_stop"] = 0.0
    close = {**ok, "dist_o_m": 1.0}  # under the 2 m buffer
    _, ev = mons.update(ok)
    assert ev == []
    _, ev = mons.update(close)
    assert [type(e) for e in ev] == [RuleViolated] and ev[0].rule_id == "R2"
    _, ev = mons.update(close)
    assert ev == []  # fired for this route; the record's monitor stays violated
    assert mons.record["R2"].verdict.status == "violated"
    mons.rearm()  # a new route: judged from here on
    _, ev = mons.update(ok)
    assert ev == []
    _, ev = mons.update({**ok, "dist_o_m": 2.05})
    assert [type(e) for e in ev] == [RulePredicted]  # bound under the 0.1 margin
    speed = {**ok, "speed_kph": 4.0}
    mons.rearm()
    _, ev = mons.update(speed)
    assert all(e.rule_id != "R1" for e in ev)  # the speed limit is the shield's, not a replan


def test_stop_signs_are_tracked_by_position_not_count():
    planned = ((17.2, 1.0),)
    assert new_signs([(17.3, 1.1), (17.45, 0.75)], planned) == []  # the same sign, jittering
    # one sign left the view and another came in: the count is equal, the identity is not
    assert new_signs([(30.0, -4.0)], planned) == [(30.0, -4.0)]


def test_a_stop_whose_sign_moved_in_the_map_is_stale():
    """A real-PX4 flight: its sign's mapped position moved 0.8 m (17.62, 0.0 -> 17.38, 0.75)
    between the plan and the pause, the vehicle paused 1.2-1.5 m from it, and the belief
    never counted the sign served. A stop still ahead that is more than 0.8 m from its
    sign as mapped now asks for a replan; jitter, another sign and a stop begun do not."""
    from agent.assurance import stale_stops
    from agent.planning.route import stops_at_signs
    from agent.planning.trajectory import parameterise

    path, stops = stops_at_signs(np.array([[9.0, -3.0], [20.0, 0.6]]), [(17.62, 0.0)], 3.5)
    traj = parameterise(path, 1.0, 0.5, -5.0, stops=stops)
    ((a, _b),) = traj.stops
    stop = tuple(traj.sample(a)[0])
    assert math.dist(stop, (17.62, 0.0)) <= 0.5
    assert stale_stops(traj, 0.0, [(17.38, 0.75)]) == [pytest.approx(stop)]
    assert stale_stops(traj, 0.0, [(17.7, 0.1)]) == []  # jitter
    assert stale_stops(traj, 0.0, [(30.0, -4.0)]) == []  # another sign, far from this stop
    assert stale_stops(traj, a + 0.1, [(17.38, 0.75)]) == []  # the pause has begun
    assert stale_stops(traj, 0.0, []) == []
