"""Signals along planned trajectories, checked with the rules they feed."""

from __future__ import annotations

import numpy as np
import pytest

from agent.planning.trajectory import parameterise
from agent.rules import load_rules
from agent.signals import signals_along
from agent.stl import robustness
from sitl.scenario import load_scenario
from sitl.world import Scene, TruthView

RULES = load_rules("config/rules.yaml").modes["normal"]


def rho(rule_id, sig):
    return float(robustness(RULES.spec(rule_id).formula, sig, 0.1)[0])


@pytest.fixture(scope="module")
def stop_view():
    return TruthView(Scene(load_scenario("config/scenarios/stop.yaml")))


def test_stopping_at_the_sign_satisfies_rules_4(stop_view):
    # the route passes the sign at (15, 1) within 1 m at the waypoint (15, 0.3)
    path = np.array([[0, 0], [15, 0.3], [30, 0]])
    traj = parameterise(path, 1.1, 0.5, -5.0, dt_s=0.1, stops=((1, 3.5),))
    sig = signals_along(traj, stop_view)
    assert sig["stop_obs"].max() == 1 and sig["at_stop"].sum() == 1
    assert rho("R4.1", sig) > 0 and rho("R4.2", sig) > 0
    assert rho("R1", sig) > 0  # 1.1 m/s < 5 km/h


def test_driving_past_the_sign_violates_rule_4_1(stop_view):
    traj = parameterise(np.array([[0, 0], [15, 0.3], [30, 0]]), 1.1, 0.5, -5.0, dt_s=0.1)
    sig = signals_along(traj, stop_view)
    assert sig["stop_obs"].max() == 1
    assert rho("R4.1", sig) < 0


def test_sidewalk_crossing_and_lingering():
    view = TruthView(Scene(load_scenario("config/scenarios/sidewalk.yaml")))
    quick = signals_along(parameterise(np.array([[0, 0], [30, 0]]), 1.2, 0.5, -5.0), view)
    assert quick["sidewalk"].max() == 1
    assert rho("R3", quick) > 0  # 4 m band at 1.2 m/s: about 3.3 s on it
    slow = signals_along(parameterise(np.array([[0, 0], [30, 0]]), 0.5, 0.5, -5.0), view)
    assert rho("R3", slow) < 0  # 8 s on it


def test_buffer_rule_distance():
    view = TruthView(Scene(load_scenario("config/scenarios/buffer.yaml")))
    through_gate = signals_along(parameterise(np.array([[0, 0], [30, 0]]), 1.0, 0.5, -5.0), view)
    assert through_gate["dist_o_m"].min() == pytest.approx(1.5, abs=0.01)
    assert rho("R2", through_gate) > 0  # 1 m buffer in normal mode
    low = load_rules("config/rules.yaml").modes["low_battery"]
    assert float(robustness(low.spec("R2").formula, through_gate, 0.1)[0]) < 0  # 2 m buffer


def test_stops_inserted_at_signs_satisfy_rules_4(stop_view):
    from agent.planning.trajectory import stops_at_signs

    path, stops = stops_at_signs(
        np.array([[0.0, 0.0], [30.0, 0.0]]), stop_view.stop_signs, pause_s=3.5
    )
    # the sign is 1 m beside the line: the stop is pulled to 0.5 m of it (a small detour)
    assert len(path) == 3 and np.allclose(path[1], [15.0, 0.5]) and stops == ((1, 3.5),)
    near, _ = stops_at_signs(np.array([[0.0, 1.2], [30.0, 1.2]]), stop_view.stop_signs, 3.5)
    assert np.allclose(near[1], [15.0, 1.2])  # within 0.5 m already: on the line
    traj = parameterise(path, 1.1, 0.5, -5.0, dt_s=0.1, stops=stops)
    sig = signals_along(traj, stop_view)
    assert rho("R4.1", sig) > 0 and rho("R4.2", sig) > 0


def test_corners_are_taken_slower() -> None:
    """A 90 degree corner at half the route speed, a reversal at a tenth, straight at full."""
    from agent.planning.trajectory import corner_speeds

    path = np.array([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0], [10.0, 5.0], [5.0, 5.0], [10.0, 5.0]])
    v = corner_speeds(path, 1.0)
    assert np.allclose(v, [1.0, 0.5, 0.5, 0.1])
    traj = parameterise(path[:4], 1.0, 0.5, -5.0, dt_s=0.05)
    at_corner = np.argmin(np.linalg.norm(traj.pos_ne_m - [10.0, 0.0], axis=1))
    assert traj.speed_m_s[at_corner] <= 0.5 + 0.02


def test_a_route_stops_at_a_mapped_sign_just_beyond_the_rules_range(stop_view):
    """A route passing 3.5 m from a mapped sign stops at it: the mapped sign sits up to
    ~0.6 m off the true one, and routes through the hedge gap passed 2.7 m from the true
    sign and over 3 m from the mapped one without stopping (R4.1 on the truth, campaign
    seeds 100 and 129). With the rule's bare 3 m the same route does not stop."""
    from dataclasses import replace

    from agent.planning.route import RouteSettings, plan_route

    sn, se = stop_view.stop_signs[0]
    cost = np.ones((200, 120))  # 0.25 m cells: north -5..45, east -15..15, all free
    settings = RouteSettings(speed_m_s=1.1, down_m=-5.0)
    start, goal = (sn - 15.0, se - 3.5), (sn + 15.0, se - 3.5)

    def route(s: RouteSettings):
        return plan_route(cost, 0.25, (-5.0, -15.0), stop_view, RULES, start, goal, s)

    r = route(settings)
    assert settings.stop_approach_m >= 3.5
    assert len(r.stops) == 1
    d = np.hypot(r.trajectory.pos_ne_m[:, 0] - sn, r.trajectory.pos_ne_m[:, 1] - se)
    stopped = np.hypot(*r.trajectory.vel_ne_m_s.T) < 1e-6
    assert d[stopped].min() <= 0.6  # the stop is at the sign
    assert route(replace(settings, stop_approach_m=3.0)).stops == ()


def test_an_obligation_no_route_can_meet_any_more_does_not_ground_the_vehicle() -> None:
    """The vehicle has hovered 6 s on the sidewalk (a hold for a lost camera outlasted the
    5 s exit rule): every route now fails R3 from its first sample, and the agent hovered on
    the sidewalk until it landed there (fault matrix, camera dropout 2 s after the switch).
    What is over cannot be changed: the route is screened from now on, and leaves the band.
    An obligation still open (2 s flown, 3 s left) is judged with the history."""
    from agent.planning.route import RouteSettings, plan_route

    view = TruthView(Scene(load_scenario("config/scenarios/sidewalk.yaml")))
    cost = np.ones((160, 80))  # 0.25 m cells over the scenario's world, all free
    settings = RouteSettings(speed_m_s=1.1, down_m=-5.0)

    def past(seconds: float) -> dict[str, np.ndarray]:
        n = int(round(seconds / 0.1))
        return {
            "speed_kph": np.zeros(n), "dist_o_m": np.full(n, 50.0), "sidewalk": np.ones(n),
            "grass": np.zeros(n), "stop_obs": np.zeros(n), "at_stop": np.zeros(n),
        }  # fmt: skip

    start, goal = (15.0, 0.0), (30.0, 0.0)  # on the band's middle line, 2 m from its edge
    r = plan_route(cost, 0.25, (-5.0, -10.0), view, RULES, start, goal, settings, history=past(6))
    assert "screened from now" in r.screening.best.note
    sig = signals_along(r.trajectory, view)
    assert rho("R3", sig) > 0  # the route itself leaves the band in time
    # and it is re-screened as it was screened: judged with the lost obligation, every
    # re-screening failed R3 and a PX4 flight re-planned the same route on the sidewalk
    # for 36 s (R3 then broken by the whole hover)
    from agent.assurance import rescreen

    class _Free:  # the cost map rescreen reads: all free
        def cost_at(self, north_m: np.ndarray, east_m: np.ndarray) -> np.ndarray:
            return np.ones(np.shape(north_m))

    assert r.history_lost
    args = (view, _Free(), RULES, [], (), True, past(6))
    assert rescreen(r, 0.3, *args) is None  # type: ignore[arg-type]
    # 2 s flown, 3 s left: the history is judged and the route meets it as it is
    open_ = plan_route(
        cost, 0.25, (-5.0, -10.0), view, RULES, start, goal, settings, history=past(2)
    )
    assert "screened from now" not in open_.screening.best.note and not open_.history_lost


def test_a_sign_served_by_a_held_pause_asks_for_no_second_stop(stop_view):
    """The pilot held a planned pause for the sign as planned; the map has since moved the
    sign 0.8 m, out of 1 m of where the vehicle paused: still served, so `stop_obs` stays 0
    and routes hide it (a second stop behind the vehicle crept 8 s on the sidewalk)."""
    from agent.signals import SignalDeriver

    class Moved:
        stop_signs = [(15.8, 1.0)]  # mapped 0.8 m from where the pause was planned

        def __getattr__(self, name):
            return getattr(stop_view, name)

    d = SignalDeriver(Moved())
    assert d.step(14.0, 0.0, 0.5, 0.0)["stop_obs"] == 1.0  # ahead, unserved
    d.serve((15.0, 1.0))
    d.serve((15.1, 1.0))  # the same sign twice: served once
    assert d.served == [(15.0, 1.0)]
    assert d.step(14.0, 0.0, 0.5, 0.0)["stop_obs"] == 0.0
