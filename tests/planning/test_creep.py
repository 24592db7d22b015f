"""A stop next to a stop sign is approached so that rule 4.2 cannot start its pause early:
within the sign's zone the planned speed never rises again once it fell, and once slow it
is a creep under `stopped` (`trajectory.Creep`, PX4's rules only). Pure: the planned
profiles; the tracker's cap is in tests/flight/test_control.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hypothesis import example, given, settings
from hypothesis import strategies as st

from agent.planning.route import Route, RouteSettings, creep_for, plan_route
from agent.planning.trajectory import (
    Creep,
    Trajectory,
    missed_offsets,
    parameterise,
    stops_at_signs,
)
from agent.rules import ModeRules, load_rules
from sitl.scenario import load_scenario
from sitl.world import Scene, TruthView

CONFIG = Path(__file__).resolve().parents[2] / "config"
PX4 = load_rules(CONFIG / "rules-px4-sih.yaml")
SIGN = (17.2, 1.0)
PAUSE_S = 3.5


def _creep(mode: str = "normal") -> Creep:
    c = creep_for(PX4.modes[mode], [SIGN], RouteSettings(speed_m_s=1.0, down_m=-5).creep_zone_m)
    assert c is not None
    return c


def _route(path: list[list[float]], speed: float, v0: float, creep: Creep | None) -> Trajectory:
    p, stops = stops_at_signs(np.array(path, float), [SIGN], PAUSE_S, 4.0)
    return parameterise(p, speed, 0.5, -5.0, 0.1, stops, initial_speed_m_s=v0, creep=creep)


def _before_stop(tr: Trajectory) -> np.ndarray:
    return tr.speed_m_s[tr.t_s < tr.stops[0][0]]


def test_the_creep_is_half_of_px4s_stopped_and_absent_for_our_vehicles_rules() -> None:
    c = _creep()
    assert PX4.modes["normal"].stopped_kph == 1.5
    assert abs(c.speed_m_s * 3.6 - 0.5) < 1e-9
    assert c.slow_m_s > PX4.modes["normal"].stopped_kph / 3.6
    ours = load_rules(CONFIG / "rules.yaml")
    assert ours.modes["normal"].stopped_kph == 0.2
    assert creep_for(ours.modes["normal"], [SIGN], 2.0) is None  # 0.1 km/h: too slow to fly
    assert creep_for(PX4.modes["normal"], [], 2.0) is None


def test_a_hop_from_rest_next_to_a_sign_is_a_creep_under_stopped() -> None:
    """The CI flight's replan: 1.2 m from the sign, its stop 0.5 m from it. Planned as a
    0.7 m hop it peaked at 1.76 km/h, over `stopped`, after the ring."""
    path = [[17.59, 0.08], [29.62, 1.88], [40.0, 0.0]]
    hop = _route(path, 0.81, 0.0, None)
    assert _before_stop(hop).max() * 3.6 > 1.5  # the premise
    tr = _route(path, 0.81, 0.0, _creep())
    assert _before_stop(tr).max() <= _creep().speed_m_s + 1e-9
    # the departure creeps for the rule's 3 s too (PX4's estimate drifts in a pause: the
    # truth may reach the ring only at its end)
    c = _creep()
    assert abs(c.depart_m - 3.0 * c.speed_m_s) < 1e-9
    leave = (tr.t_s > tr.stops[0][1]) & (tr.t_s < tr.stops[0][1] + 3.0)
    assert tr.speed_m_s[leave].max() <= c.speed_m_s + 1e-9
    # the tracker's cap runs from the route's start to the end of the departure's creep
    assert len(tr.creep) == 1
    a, b, cap = tr.creep[0]
    # this departure runs past the sign (0.5 m from it at the stop): where the truth may
    # first reach the ring after the stop, it creeps longer (`Creep.error_m`; the property
    # test below)
    assert a == 0.0 and tr.stops[0][1] + 3.0 <= b < tr.stops[0][1] + 8.0 and cap == c.speed_m_s
    assert tr.creep_m_s(b + 0.2) is None
    assert tr.speed_m_s[tr.t_s > b + 3.0].max() > 0.8  # and then flies on at the route speed


def test_a_slow_cruise_into_the_zone_becomes_a_creep() -> None:
    """Low battery on PX4: 0.49 m/s (1.76 km/h) is too close to `stopped` for the truth to
    stay above it; inside the zone the route creeps, outside it is the plain route."""
    path = [[5.0, 0.0], [29.62, 1.88], [40.0, 0.0]]
    plain = _route(path, 0.49, 0.0, None)
    tr = _route(path, 0.49, 0.0, _creep("low_battery"))
    d = np.hypot(tr.pos_ne_m[:, 0] - SIGN[0], tr.pos_ne_m[:, 1] - SIGN[1])
    before = tr.t_s < tr.stops[0][0]
    zone = before & (d <= 2.0)
    assert tr.speed_m_s[zone][5:].max() <= _creep().speed_m_s + 1e-9
    far = tr.t_s < tr.t_s[zone][0] - 3.0  # before the braking into the creep
    n = int(far.sum())
    assert n > 50
    np.testing.assert_array_equal(tr.speed_m_s[:n], plain.speed_m_s[:n])


def test_a_fast_approach_brakes_as_before_and_creeps_only_at_its_end() -> None:
    path = [[5.0, 0.0], [29.62, 1.88], [40.0, 0.0]]
    plain = _route(path, 0.81, 0.0, None)
    tr = _route(path, 0.81, 0.0, _creep())
    v = _before_stop(tr)
    top = int(np.argmax(v))
    assert v[top] > 0.8  # cruising at the route speed
    slow = top + int(np.flatnonzero(v[top:] < _creep().slow_m_s)[0])
    assert np.all(np.diff(v[slow:]) <= 1e-9)  # braking on through the slow band
    crept = slow + int(np.flatnonzero(v[slow:] <= _creep().speed_m_s + 1e-9)[0])
    assert tr.stops[0][0] - tr.t_s[crept] > 0.5  # then a creep, not a stop from the brake
    # the braking from the route speed starts where it did; the creep adds under 3 s
    assert tr.stops[0][0] - plain.stops[0][0] < 3.0
    assert np.flatnonzero(v < 0.8)[0] == np.flatnonzero(_before_stop(plain) < 0.8)[0]


@example(start_n=14.625, start_e=0.0, via_e=0.0, speed=1.0, v0=0.15625)  # a CI run's
@example(start_n=15.0, start_e=1.0, via_e=0.0, speed=1.125, v0=1.0)  # the zone's edge
@settings(max_examples=80, deadline=None)
@given(
    start_n=st.floats(12.0, 17.9),
    start_e=st.floats(-1.5, 1.5),
    via_e=st.floats(-2.0, 3.0),
    speed=st.floats(0.3, 1.2),
    v0=st.floats(0.0, 1.2),
)
def test_in_the_zone_the_planned_speed_never_rises_except_to_the_creep(
    start_n: float, start_e: float, via_e: float, speed: float, v0: float
) -> None:
    c = _creep()
    tr = _route([[start_n, start_e], [24.0, via_e], [40.0, 0.0]], speed, v0, c)
    # still a trajectory the controller can fly: under the speed, accelerations limited
    assert tr.speed_m_s.max() <= speed + 1e-9
    assert np.abs(np.diff(tr.speed_m_s)).max() <= 0.5 * 0.1 * 1.05 + 1e-9
    if not tr.stops:
        return
    d = np.hypot(tr.pos_ne_m[:, 0] - SIGN[0], tr.pos_ne_m[:, 1] - SIGN[1])
    before = np.flatnonzero(tr.t_s < tr.stops[0][0])
    far = before[d[before] > c.zone_m]
    first = int(far[-1]) + 1 if len(far) else 0
    v = tr.speed_m_s[first : before[-1] + 1] if len(before) else np.zeros(0)
    v = v[1:]  # the first sample in the zone is interpolated across its edge: from the second
    low = np.minimum.accumulate(v) if len(v) else v
    for k in range(1, len(v)):
        assert v[k] <= max(low[k - 1], c.speed_m_s) + 1e-6, (k, v[k], low[k - 1])


def test_a_replan_in_a_pause_at_a_served_sign_still_creeps_off_it() -> None:
    """`plan_route` with PX4's rules: a route that starts by finishing a pause at a served
    sign (hidden from its stops) creeps off it for the rule's 3 s; our vehicle's rules
    plan the same route without a creep."""
    view = TruthView(Scene(load_scenario(str(CONFIG / "scenarios" / "stop.yaml"))))
    sn, se = view.stop_signs[0]
    cost = np.ones((200, 120))  # 0.25 m cells: north -5..45, east -15..15, all free
    settings = RouteSettings(speed_m_s=0.81, down_m=-5.0, initial_pause_s=2.0)
    start, goal = (sn, se - 0.4), (sn + 15.0, se - 0.4)
    served = [(sn, se)]

    def route(mode: ModeRules) -> Route:
        return plan_route(cost, 0.25, (-5.0, -15.0), view, mode, start, goal, settings, served)

    r = route(PX4.modes["normal"])
    tr = r.trajectory
    assert r.stops[0] == (0, 2.0) and len(tr.stops) == 1  # the pause's rest, no second stop
    end = tr.stops[0][1]
    leave = (tr.t_s > end) & (tr.t_s < end + 3.0)
    assert tr.speed_m_s[leave].max() <= _creep().speed_m_s + 1e-9
    assert tr.creep and tr.creep[0][1] >= end + 3.0
    ours = route(load_rules(CONFIG / "rules.yaml").modes["normal"]).trajectory
    assert ours.creep == () and ours.speed_m_s[(ours.t_s > end + 1.0)].max() > 0.5


def _first_inside(tr: Trajectory, after_s: float, sign: np.ndarray, ring_m: float) -> float | None:
    k = np.flatnonzero((tr.t_s >= after_s) & (np.hypot(*(tr.pos_ne_m - sign).T) <= ring_m))
    return float(tr.t_s[k[0]]) if len(k) else None


@example(via_n=24.0, via_e=1.8, off_n=0.0, off_e=0.0)  # the hop's: past the sign at 0.9 m
@example(via_n=18.0, via_e=3.0, off_n=-0.3, off_e=0.4)  # a sharp turn round the sign
@settings(max_examples=60, deadline=None)
@given(
    via_n=st.floats(17.0, 30.0),
    via_e=st.floats(-3.0, 3.0),
    off_n=st.floats(-0.6, 0.6),
    off_e=st.floats(-0.6, 0.6),
)
def test_the_departure_creeps_wherever_the_truth_could_first_reach_the_ring(
    via_n: float, via_e: float, off_n: float, off_e: float
) -> None:
    """A real-PX4 flight paused 1.08 m from the true sign (outside rule 4.2's ring), crept on
    past it to 0.86 m after its 3 s departure creep and sped up: R4.2 broken. For every
    true sign position within `error_m` of the mapped one that the stop point misses, the
    planned departure must stay under the creep for the rule's pause after its first
    sample inside that position's ring."""
    c = _creep()
    assert c.error_m == 1.0  # the zone (2 m) less the ring (1 m)
    mapped = (SIGN[0] + off_n, SIGN[1] + off_e)
    p, stops = stops_at_signs(
        np.array([[12.0, -2.0], [via_n, via_e], [40.0, 0.0]]), [mapped], PAUSE_S, 4.0
    )
    creep = creep_for(PX4.modes["normal"], [mapped], 2.0)
    assert creep is not None
    tr = parameterise(p, 0.81, 0.5, -5.0, 0.1, stops, creep=creep)
    if not tr.stops:
        return
    end = tr.stops[0][1]
    stop_ne = tr.sample(end)[0]
    offsets = missed_offsets(np.array(mapped), stop_ne, creep.ring_m, creep.error_m)
    pause = 3.0
    for sign in offsets:
        t_in = _first_inside(tr, end, sign, creep.ring_m)
        if t_in is None:
            continue
        window = (tr.t_s >= t_in) & (tr.t_s <= t_in + pause)
        assert tr.speed_m_s[window].max() <= creep.speed_m_s + 1e-9, (sign, t_in)
