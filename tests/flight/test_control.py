"""Shield, stale guard, tracker and time parameterisation (pure)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from agent.control import Shield, ShieldLimits, StaleGuard, TrackerGains, track
from agent.estimation import Estimate
from agent.link import VelocitySetpoint
from agent.planning.trajectory import Creep, parameterise, stops_at_signs


def test_shield_clamps_over_limit_speed():
    sh = Shield(ShieldLimits(speed_limit_kph=5.0, max_accel_m_s2=100.0))
    out, notes = sh.apply(VelocitySetpoint(3.0, 4.0, 0.0, 0.0), 0.05)
    assert math.hypot(out.north_m_s, out.east_m_s) == pytest.approx(5 / 3.6 * 0.9)
    assert out.north_m_s / out.east_m_s == pytest.approx(0.75)
    assert notes and sh.events["speed"] == 1


def test_shield_replaces_non_finite_by_zero():
    sh = Shield(ShieldLimits(5.0))
    out, notes = sh.apply(VelocitySetpoint(math.nan, 0.0, 0.0, 10.0), 0.05)
    assert (out.north_m_s, out.east_m_s, out.down_m_s) == (0.0, 0.0, 0.0)
    assert "non-finite" in notes[0]


@given(
    st.lists(
        st.tuples(st.floats(-50, 50), st.floats(-50, 50), st.floats(-50, 50)),
        min_size=1,
        max_size=40,
    ),
    st.floats(1.0, 20.0),
)
def test_shield_output_always_within_limits(cmds, limit_kph):
    lim = ShieldLimits(limit_kph)
    sh = Shield(lim)
    prev = sh.last
    for vn, ve, vd in cmds:
        out, _ = sh.apply(VelocitySetpoint(vn, ve, vd, 0.0), 0.05)
        assert math.hypot(out.north_m_s, out.east_m_s) <= lim.max_horizontal_m_s + 1e-9
        assert abs(out.down_m_s) <= lim.max_vertical_m_s + 1e-9
        dv = math.dist(
            (out.north_m_s, out.east_m_s, out.down_m_s),
            (prev.north_m_s, prev.east_m_s, prev.down_m_s),
        )
        assert dv <= lim.max_accel_m_s2 * 0.05 + 1e-9
        prev = out


def test_stale_guard():
    g = StaleGuard(estimate_s=0.5)
    assert not g.stale(0.5) and g.stale(0.51)


def test_trajectory_obeys_speed_and_acceleration():
    path = np.array([[0, 0], [10, 0], [10, 10], [0, 10]])
    tr = parameterise(path, speed_m_s=1.2, accel_m_s2=0.5, down_m=-5.0, dt_s=0.05)
    assert tr.speed_m_s.max() <= 1.2 + 1e-9
    acc = np.abs(np.diff(tr.speed_m_s)) / 0.05
    assert acc.max() <= 0.5 * 1.05
    assert tr.speed_m_s[0] == 0 and tr.speed_m_s[-1] == pytest.approx(0, abs=1e-9)
    np.testing.assert_allclose(tr.end_ne_m, [0, 10], atol=1e-6)
    steps = np.linalg.norm(np.diff(tr.pos_ne_m, axis=0), axis=1)
    assert steps.max() <= 1.2 * 0.05 + 1e-6  # no jumps


def test_trajectory_full_stop_of_the_rule_duration():
    path = np.array([[0, 0], [8, 0], [16, 0]])
    tr = parameterise(path, 1.0, 0.5, -5.0, dt_s=0.1, stops=((1, 3.0),))
    ((a, b),) = tr.stops
    assert b - a == pytest.approx(3.0)
    inside = (tr.t_s >= a) & (tr.t_s <= b)
    assert inside.sum() >= 30
    assert np.all(tr.speed_m_s[inside] == 0)
    np.testing.assert_allclose(tr.pos_ne_m[inside], [[8, 0]] * inside.sum(), atol=1e-6)
    # decelerates into the stop: within 5 s before it the speed drops to zero
    before = (tr.t_s > a - 5) & (tr.t_s < a)
    assert tr.speed_m_s[before].min() < 0.3


def test_tracker_feed_forward_and_altitude_hold():
    tr = parameterise(np.array([[0, 0], [20, 0]]), 1.0, 0.5, -5.0)
    est = Estimate(0.0, (5.0, 0.5, -4.0), (1.0, 0.0, 0.0), np.eye(6))
    t = float(tr.t_s[np.argmin(np.abs(tr.pos_ne_m[:, 0] - 5.0))])
    sp = track(tr, t, est, TrackerGains(), 0.0)
    assert sp.north_m_s == pytest.approx(1.0, abs=0.05)
    assert sp.east_m_s < 0  # back towards the path
    assert sp.down_m_s < 0  # climb back to 5 m
    assert sp.yaw_deg == pytest.approx(0.0)


def test_tracker_leads_the_reference_velocity_by_the_response_time():
    """Braking into a stop, the feed-forward is the reference's velocity `lead_s` ahead: at
    rest one response time before the reference is, so the lagging vehicle stops with it."""
    tr = parameterise(np.array([[0, 0], [6, 0]]), 1.0, 0.5, -5.0)
    t_end = tr.duration_s
    for t in (t_end - 1.5, t_end - 0.2):
        ref_pos, _ = tr.sample(t)
        est = Estimate(t, (float(ref_pos[0]), 0.0, -5.0), (0.5, 0.0, 0.0), np.eye(6))
        plain = track(tr, t, est, TrackerGains(), 0.0)
        led = track(tr, t, est, TrackerGains(lead_s=0.35), 0.0)
        assert plain.north_m_s == pytest.approx(float(tr.sample(t)[1][0]), abs=1e-9)
        assert led.north_m_s == pytest.approx(float(tr.sample(t + 0.35)[1][0]), abs=1e-9)
        assert led.north_m_s < plain.north_m_s  # braking: the led command is slower


def test_next_to_a_stop_sign_feedback_never_speeds_the_command_over_the_creep():
    """An overshot stop (PX4 lags) was pulled back at 2.1 km/h after its pause had started;
    within a creep window the whole command is under the reference's speed or the creep."""
    sign, creep = (10.0, 0.5), Creep(((10.0, 0.5),), 2.0, 0.2, 0.6)
    p, stops = stops_at_signs(np.array([[0.0, 0.0], [20.0, 0.0]]), [sign], 3.5)
    tr = parameterise(p, 1.0, 0.5, -5.0, 0.1, stops, creep=creep)
    plain = dataclasses.replace(tr, creep=())  # the same reference without its cap
    ((a, b, cap),) = tr.creep
    assert a < tr.stops[0][0] < b == tr.stops[0][1] and cap == 0.2
    for t in np.arange(a, b, 0.25):
        ref_pos, ref_vel = tr.sample(t)
        for off in ((0.8, 0.0), (-0.8, 0.3), (0.0, -0.7)):  # overshot, behind, beside
            est = Estimate(
                t, (ref_pos[0] + off[0], ref_pos[1] + off[1], -5.0), (0, 0, 0), np.eye(6)
            )
            sp = track(tr, t, est, TrackerGains(), 0.0)
            speed = math.hypot(sp.north_m_s, sp.east_m_s)
            assert speed <= max(0.2, float(np.hypot(*ref_vel))) + 1e-9
            if tr.stops[0][0] <= t:  # the premise: the plain pull-back at the stop
                free = track(plain, t, est, TrackerGains(), 0.0)
                assert math.hypot(free.north_m_s, free.east_m_s) > 0.5  # 0.8 x 0.7 m
    # outside the window the tracker is the plain one
    t = a - 1.0
    ref_pos, _ = tr.sample(t)
    est = Estimate(t, (ref_pos[0] - 0.5, ref_pos[1], -5.0), (0, 0, 0), np.eye(6))
    assert track(tr, t, est, TrackerGains(), 0.0) == track(plain, t, est, TrackerGains(), 0.0)


def test_bad_path_is_refused():
    with pytest.raises(ValueError, match="non-finite"):
        parameterise(np.array([[0, 0], [np.nan, 1]]), 1.0, 0.5, -5)


def test_clearance_guard_removes_only_the_closing_motion() -> None:
    from agent.control import clearance_guard
    from agent.link import VelocitySetpoint

    # obstacle to the north: the distance grows southwards (gradient points south)
    grad = (-1.0, 0.0)
    sp = VelocitySetpoint(1.0, 0.5, 0.1, 30.0)
    out, changed = clearance_guard(sp, 1.05, grad, 1.0)
    assert changed and abs(out.north_m_s) < 1e-12 and out.east_m_s == 0.5
    assert out.down_m_s == 0.1 and out.yaw_deg == 30.0
    away = VelocitySetpoint(-1.0, 0.2, 0.0, 0.0)
    assert clearance_guard(away, 0.8, grad, 1.0) == (away, False)  # leaving is allowed
    assert clearance_guard(sp, 2.0, grad, 1.0) == (sp, False)  # far enough: untouched
    assert clearance_guard(sp, float("inf"), grad, 1.0) == (sp, False)


def test_governor_does_not_wind_up_while_braking_to_a_new_limit():
    """Issue 13, seeds 56/89/121/171/199 of the paper campaign: after the switch to 3 km/h
    the vehicle braking from 4 km/h wound the trim up to the whole cap, commands collapsed
    to zero and the rebound overshot 3 km/h on the truth."""
    sh = Shield(ShieldLimits(5.0))
    sh.set_limits(ShieldLimits(3.0))
    cap = sh.limits.max_horizontal_m_s
    for v in np.linspace(1.1, cap + 0.01, 10):  # braking, still above the new cap
        sh.govern(float(v), 0.05)
    assert sh.trim_m_s == 0.0
    out, _ = sh.apply(VelocitySetpoint(5.0, 0.0, 0.0, 0.0), 0.05)
    assert out.north_m_s > 0  # commands keep flowing at the (accel-limited) cap
    for _ in range(10):  # under the cap now: a real disturbance is compensated again
        sh.govern(cap * 0.99, 0.05)
    assert sh.trim_m_s > 0


def test_measured_speed_error_lowers_the_cap_so_the_true_speed_stays_under() -> None:
    from agent.control import ShieldLimits

    plain = ShieldLimits.for_vehicle(5.0)
    assert plain.max_horizontal_m_s == ShieldLimits(5.0).max_horizontal_m_s
    px4 = ShieldLimits.for_vehicle(5.0, 0.3)  # PX4 flies up to 30 % faster than it says
    assert px4.max_horizontal_m_s * 1.3 == pytest.approx(plain.max_horizontal_m_s)


def _fly_in_wind(wanted_ne: tuple[float, float], compensate: bool, seconds: float = 12.0):
    """Our simulated PX4 vehicle (sitl.dynamics, not agent code) in a steady wind with a gust,
    commanded through the shield at 20 Hz; the true ground speeds over the last 4 s."""
    from agent.control import DisturbanceObserver
    from sitl.dynamics import DynamicsParams, State, step

    p = DynamicsParams(wind_north_m_s=2.0, wind_east_m_s=1.0, gust_m_s=0.2)
    s = State()
    sh = Shield(ShieldLimits(3.0))
    obs = DisturbanceObserver()
    dt, t, speeds = 0.05, 0.0, []
    while t < seconds:
        ground = s.ground_vel_ned_m_s
        dist = (0.0, 0.0)
        if compensate:
            dist = obs.update(t, (ground[0], ground[1]), (sh.last.north_m_s, sh.last.east_m_s))
        out, _ = sh.apply(VelocitySetpoint(*wanted_ne, 0.0, 0.0), dt, dist)
        for _ in range(5):  # the vehicle at 100 Hz
            step(s, p, [out.north_m_s, out.east_m_s, 0.0], t, dt / 5, False, False)
            t += dt / 5
        if t > seconds - 4.0:
            g = s.ground_vel_ned_m_s
            speeds.append(math.hypot(g[0], g[1]))
    return np.array(speeds), sh.limits.max_horizontal_m_s


def test_disturbance_compensation_keeps_the_true_speed_under_the_cap_in_a_tailwind() -> None:
    """Issue 13, seeds 92/127/158: with 2.3 km/h commanded under the 3 km/h low-battery limit
    a tailwind the velocity loop leaves carried the vehicle to 3.09 km/h on the truth."""
    cap = ShieldLimits(3.0).max_horizontal_m_s
    fast, _ = _fly_in_wind((cap * 0.8, cap * 0.6), compensate=False)
    assert fast.max() > 3.0 / 3.6  # without it the limit itself is broken
    speeds, cap = _fly_in_wind((cap * 0.8, cap * 0.6), compensate=True)
    assert speeds.max() < 3.0 / 3.6
    assert abs(np.median(speeds) - cap) < 0.05  # and it flies at the wanted ground speed


def test_disturbance_compensation_lets_a_stop_be_a_stop() -> None:
    """Issue 13, seeds 45/175: a zero-velocity stop drifted with the wind at 0.5-0.8 km/h and
    never read `stopped` (< 0.2 km/h) on the truth."""
    drift, _ = _fly_in_wind((0.0, 0.0), compensate=False)
    assert drift.min() > 0.2 / 3.6
    speeds, _ = _fly_in_wind((0.0, 0.0), compensate=True)
    assert speeds.max() < 0.2 / 3.6


def test_the_setpoint_guard_finds_the_obstacle_on_the_map_and_stops_the_closing_motion() -> None:
    """`assurance.ClearanceGuard` on a real cost map: 1.075 m from a tree under a 1 m buffer
    the northward command is removed, the eastward kept; 4 m away it is left alone (its
    first lookup, `CostMap.dist_o_point`, decides which)."""
    from agent.assurance import ClearanceGuard
    from agent.mapping.costmap import CostParams, build_costmap
    from agent.mapping.grid import GridSpec
    from agent.mapping.semantic import SemanticGrid
    from agent.rules import load_rules

    labels = ("grass", "sidewalk", "tree", "water", "stop_sign")
    rules = load_rules("config/rules.yaml")
    spec = GridSpec(origin_n_m=0.0, origin_e_m=0.0, resolution_m=0.25, rows=80, cols=80)
    truth = np.zeros(spec.shape, int)
    truth[40:, :] = labels.index("tree")  # a wall of tree from north 10 m on
    g = SemanticGrid(spec, labels)
    g.set_truth(truth)
    params = CostParams.from_mode(rules.modes["normal"], labels, rules.obstacle_labels, 2.0)
    guard = ClearanceGuard(build_costmap(spec, g.probs, g.known, params), 1.0)
    sp = VelocitySetpoint(1.0, 0.5, 0.0, 0.0)

    def at(north_m: float) -> Estimate:
        return Estimate(0.0, (north_m, 10.0, -3.0), (0.0, 0.0, 0.0), np.eye(6))

    assert guard.cmap.dist_o_point(9.05, 10.0) == pytest.approx(1.075)  # cell centre to centre
    near = guard(at(9.05), sp)
    assert abs(near.north_m_s) < 0.05 and near.east_m_s == pytest.approx(0.5)
    assert guard(at(6.0), sp) == sp and guard.events == 1
