"""The mission state machine under random event sequences and timings (hypothesis stateful).

Each guarantee is an invariant checked after every step, judged on what the machine commands
(its actions), not on its own bookkeeping.
"""

from __future__ import annotations

import math

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from agent.mission import (
    Airborne,
    AtGoal,
    CameraBack,
    CameraLost,
    Command,
    EnergyShort,
    EstimateFresh,
    EstimateStale,
    Finish,
    Fly,
    Hover,
    Land,
    Landed,
    MissionParams,
    ModeSwitchRequested,
    PerceptionFailed,
    PerceptionOk,
    Plan,
    PlanFailed,
    PlanReady,
    Preflight,
    PX4Hold,
    PX4TookControl,
    RouteBlocked,
    RouteEnded,
    RulePredicted,
    RuleViolated,
    StartFlight,
    SwitchMode,
    TaskFailed,
    Tick,
    initial_state,
    step,
)
from agent.mission.machine import FLIGHT, LAND

P = MissionParams(
    plan_deadline_s=3.0,
    plan_retry_s=8.0,
    resume_after_s=1.0,
    stale_land_after_s=6.0,
    camera_hold_s=7.0,
    perception_fail_k=3,
    task_restarts_land=4,
    operator_hold_s=9.0,
    mission_timeout_s=500.0,
    land_timeout_s=30.0,
)
MODES = ("normal", "low_battery")


class Mission(RuleBasedStateMachine):
    def __init__(self) -> None:
        super().__init__()
        self.t = 0.0
        self.s = initial_state("normal", (30.0, 0.0), P)
        self.requests: dict[int, str] = {}  # plan id -> mode it was requested under
        self.control = "none"  # the last control action in force
        self.flown_mode: str | None = None
        self.finished: Finish | None = None
        self.started = False
        self.stale_since: float | None = None
        self.switch_pending: str | None = None
        self.unsafe_at: float | None = None

    # -- driving ---------------------------------------------------------------------------
    def feed(self, ev) -> list:
        before = self.s
        self.s, actions = step(self.s, ev, self.t)
        for a in actions:
            if isinstance(a, Plan):
                assert a.mode == self.s.mode  # plans are requested under the mode in force
                assert a.deadline_s == self.t + P.plan_deadline_s
                self.requests[a.plan_id] = a.mode
            if isinstance(a, StartFlight):
                assert isinstance(ev, Preflight) and not ev.armed and not ev.in_air
                self.started = True
            if isinstance(a, Fly):
                # no route planned under another mode is ever flown
                assert self.requests[a.plan_id] == self.s.mode
                assert not self.s.stale
                self.control, self.flown_mode = "fly", self.s.mode
            if isinstance(a, Hover):
                assert not self.s.stale
                self.control = "hover"
            if isinstance(a, PX4Hold):
                self.control = "px4hold"
            if isinstance(a, Land):
                self.control = "land"
            if isinstance(a, Finish):
                assert self.finished is None
                self.finished = a
                if a.ok:
                    assert isinstance(ev, Landed) and a.goal_reached
        if isinstance(ev, ModeSwitchRequested) and ev.to_mode != before.mode:
            # applied in the step that received it, in every phase
            assert any(isinstance(a, SwitchMode) and a.to_mode == ev.to_mode for a in actions)
            assert self.s.mode == ev.to_mode
        return actions

    def advance(self, dt: float) -> None:
        end = self.t + dt
        while self.t < end:
            self.t = min(end, self.t + 0.1)
            self.feed(Tick())

    # -- rules -----------------------------------------------------------------------------
    @precondition(lambda self: self.s.phase == "ground")
    @rule(armed=st.booleans(), in_air=st.booleans(), resume=st.booleans())
    def preflight(self, armed, in_air, resume):
        self.feed(Preflight(armed, in_air, resume))

    @precondition(lambda self: self.s.phase == "takeoff")
    @rule()
    def airborne(self):
        self.feed(Airborne())

    @rule(dt=st.floats(0.05, 4.0))
    def time_passes(self, dt):
        self.advance(dt)

    @rule(mode=st.sampled_from(MODES))
    def mode_switch(self, mode):
        self.feed(ModeSwitchRequested(mode, "test", self.t))

    @rule(age=st.floats(0.5, 3.0))
    def stale(self, age):
        self.feed(EstimateStale(age))

    @rule()
    def fresh(self):
        self.feed(EstimateFresh())

    @rule()
    def camera_lost(self):
        self.feed(CameraLost(2.0))

    @rule()
    def camera_back(self):
        self.feed(CameraBack(1.0))

    @rule(n=st.integers(1, 5))
    def perception_fails(self, n):
        for _ in range(n):
            self.feed(PerceptionFailed("boom"))

    @rule()
    def perception_ok(self):
        self.feed(PerceptionOk())

    @rule(kind=st.sampled_from(["violated", "predicted", "blocked"]))
    def unsafe(self, kind):
        ev = {
            "violated": RuleViolated("R2", -0.1),
            "predicted": RulePredicted("R3", 0.05),
            "blocked": RouteBlocked("buffer"),
        }[kind]
        flying = self.s.phase == FLIGHT and self.s.route_id != 0
        self.feed(ev)
        if flying:  # a route that became unsafe is not flown on while the new plan computes
            assert self.s.route_id == 0 and self.control in ("hover", "px4hold", "land")

    @precondition(lambda self: bool(self.requests))
    @rule(data=st.data())
    def plan_ready(self, data):
        pid = data.draw(st.sampled_from(sorted(self.requests)))
        self.feed(PlanReady(pid, self.requests[pid], ("route", pid)))

    @precondition(lambda self: self.s.planning)
    @rule()
    def plan_failed(self):
        self.feed(PlanFailed(self.s.plan_id, "no path"))

    @rule(cmd=st.sampled_from(["hold", "resume", "land", "goal"]))
    def command(self, cmd):
        self.feed(Command(cmd, (10.0, 5.0) if cmd == "goal" else None))

    @rule()
    def px4_took_control(self):
        self.feed(PX4TookControl("HOLD", "test"))

    @rule(at_goal=st.booleans())
    def route_done(self, at_goal):
        self.feed(AtGoal() if at_goal else RouteEnded(3.0))

    @rule()
    def landed(self):
        self.feed(Landed("disarmed"))

    @rule(restarts=st.integers(0, 6))
    def task_failed(self, restarts):
        self.feed(TaskFailed("perception", restarts, "boom"))

    @rule()
    def energy_short(self):
        self.feed(EnergyShort(90.0, 60.0))

    # -- invariants ------------------------------------------------------------------------
    @invariant()
    def stale_state_is_never_commanded_on(self):
        if self.s.phase == FLIGHT and (self.s.stale or self.s.held("estimate")):
            assert self.control == "px4hold"

    @invariant()
    def holds_hover(self):
        if self.s.phase == FLIGHT and self.s.holds and not self.s.held("estimate"):
            assert self.control == "hover"

    @invariant()
    def perception_failures_hold(self):
        if self.s.phase == FLIGHT and self.s.perception_failures >= P.perception_fail_k:
            assert self.s.held("perception")

    @invariant()
    def plans_have_deadlines(self):
        if self.s.planning:
            assert self.t <= self.s.plan_deadline_s + 0.1 + 1e-9

    @invariant()
    def holds_end_within_their_timeout(self):
        if self.s.phase == FLIGHT:
            for h in self.s.holds:
                assert self.t - h.since_s <= P.hold_timeout_s(h.cause) + 0.1 + 1e-9

    @invariant()
    def flying_means_mode_in_force(self):
        if self.control == "fly":
            assert self.flown_mode == self.s.mode

    @invariant()
    def land_until_px4_reports(self):
        if self.s.phase == LAND:
            assert self.finished is None
            assert self.t - self.s.land_since_s <= P.land_timeout_s + 0.1 + 1e-9


Mission.TestCase.settings = settings(
    max_examples=300,
    stateful_step_count=60,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow],
)
TestMissionProperties = Mission.TestCase


def _airborne(params: MissionParams = P):
    s = initial_state("normal", (30.0, 0.0), params)
    s, _ = step(s, Preflight(False, False), 0.0)
    s, acts = step(s, Airborne(), 1.0)
    (plan,) = [a for a in acts if isinstance(a, Plan)]
    s, acts = step(s, PlanReady(plan.plan_id, "normal", "r1"), 1.2)
    assert any(isinstance(a, Fly) for a in acts)
    return s


def test_stale_state_resumes_after_fresh_for_resume_after_s():
    s = _airborne()
    s, acts = step(s, EstimateStale(0.6), 5.0)
    assert [type(a) for a in acts if not hasattr(a, "kind")] == [PX4Hold]
    s, acts = step(s, EstimateFresh(), 7.0)
    assert not any(isinstance(a, (Hover, Fly)) for a in acts)
    s, acts = step(s, Tick(), 7.5)
    assert s.held("estimate")  # not fresh for long enough yet
    s, acts = step(s, Tick(), 8.05)
    names = [type(a).__name__ for a in acts]
    assert names.index("ResumeOffboard") < names.index("Hover") < names.index("Plan")
    assert s.phase == FLIGHT and not s.holds


def test_mode_switch_during_a_camera_hold_is_applied_and_the_old_plan_discarded():
    """The bug of issue 13: the switch fired during a camera hold and was lost."""
    s = _airborne()
    s, _ = step(s, CameraLost(2.0), 22.0)
    s, acts = step(s, ModeSwitchRequested("low_battery", "battery 28 %", 28.0), 28.0)
    assert any(isinstance(a, SwitchMode) for a in acts) and s.mode == "low_battery"
    s, acts = step(s, CameraBack(9.0), 31.0)
    (plan,) = [a for a in acts if isinstance(a, Plan)]
    assert plan.mode == "low_battery"
    s, acts = step(s, PlanReady(plan.plan_id - 1, "normal", "old"), 31.5)
    assert not any(isinstance(a, Fly) for a in acts)
    s, acts = step(s, PlanReady(plan.plan_id, "low_battery", "new"), 31.6)
    assert [a.route for a in acts if isinstance(a, Fly)] == ["new"]


def test_airborne_or_armed_vehicle_is_never_taken_over_without_the_flag():
    for armed, in_air in ((True, False), (True, True), (False, True)):
        s = initial_state("normal", (1.0, 1.0), P)
        s, acts = step(s, Preflight(armed, in_air, False), 0.0)
        assert not any(isinstance(a, StartFlight) for a in acts)
        (fin,) = [a for a in acts if isinstance(a, Finish)]
        assert not fin.ok and s.phase == "failed"


def test_landed_is_only_what_px4_reports_and_times_out_not_ok():
    s = _airborne()
    s, acts = step(s, AtGoal(), 40.0)
    assert any(isinstance(a, Land) for a in acts) and s.goal_reached
    s, acts = step(s, Tick(), 40.0 + P.land_timeout_s + 0.5)
    (fin,) = [a for a in acts if isinstance(a, Finish)]
    assert not fin.ok and "did not report landed" in fin.reason
    assert math.isfinite(s.land_since_s)
