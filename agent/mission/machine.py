"""The mission state machine: `step(state, event, now_s) -> (state, actions)`. Pure.

Shape after PX4's failsafe framework: every input is an event, time is an argument, and the
control the vehicle gets is *selected by precedence* from the whole state after each event
(`control_of`), so coinciding events can never leave a weaker action in force:

    PX4 has control / landing  >  PX4 HOLD (state stale)  >  hover (any hold, or planning
    because the route became unsafe)  >  fly the screened route of the mode in force

Holds carry a cause, the time they began and an escalation (nav2-style bounded recovery):
the hold ends when its cause clears (the estimate fresh for `resume_after_s`, the camera
back, a fused frame, the operator's resume, a plan), and lands when it outlasts its timeout.
A mode switch applies in every phase in the step that receives it; the route and any plan
of the old mode are dropped (a late `PlanReady` of the old mode is discarded by id).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from .actions import (
    Action,
    Finish,
    Fly,
    Hover,
    Land,
    Plan,
    Publish,
    PX4Hold,
    ResumeOffboard,
    StartFlight,
    SwitchMode,
    TakeOver,
)
from .events import (
    Airborne,
    AtGoal,
    CameraBack,
    CameraLost,
    Command,
    EnergyShort,
    EstimateFresh,
    EstimateStale,
    Event,
    Landed,
    ModeSwitchRequested,
    PerceptionFailed,
    PerceptionOk,
    PlanFailed,
    PlanReady,
    Preflight,
    PX4TookControl,
    RouteBlocked,
    RouteEnded,
    RulePredicted,
    RuleViolated,
    TakeoffFailed,
    TaskFailed,
    Tick,
)

# phases of the machine (the record shows `phase_name`, which splits "flight")
GROUND, TAKEOFF, FLIGHT, LAND, LANDED, FAILED, PX4 = (
    "ground",
    "takeoff",
    "flight",
    "land",
    "landed",
    "failed",
    "px4",
)


@dataclass(frozen=True)
class MissionParams:
    """Timeouts and thresholds of the mission (built once from `AgentConfig`)."""

    plan_deadline_s: float = 5.0  # a plan not back by then is a PlanFailed
    plan_retry_s: float = 20.0  # failed plans are retried this long, then land
    plan_retry_period_s: float = 0.5
    resume_after_s: float = 1.0  # state fresh this long after a stale hold: resume
    stale_land_after_s: float = 10.0  # state stale this long: land (PX4 LAND, its estimator)
    camera_hold_s: float = 20.0  # camera or perception lost this long: land
    perception_fail_k: int = 5  # consecutive failed frames = perception lost
    task_restarts_land: int = 6  # a task restarted this often: land
    operator_hold_s: float = 600.0
    mission_timeout_s: float = 900.0
    land_timeout_s: float = 120.0  # PX4 not reporting landed by then: finish, not ok

    def hold_timeout_s(self, cause: str) -> float:
        return {
            "estimate": self.stale_land_after_s,
            "camera": self.camera_hold_s,
            "perception": self.camera_hold_s,
            "operator": self.operator_hold_s,
            "no_plan": self.plan_retry_s,
        }[cause]


@dataclass(frozen=True)
class HoldCause:
    cause: str
    since_s: float
    detail: str


@dataclass(frozen=True)
class MissionState:
    phase: str
    mode: str
    goal_ne_m: tuple[float, float] | None
    holds: tuple[HoldCause, ...] = ()
    plan_id: int = 0  # the id of the newest plan request
    planning: bool = False  # plan `plan_id` is outstanding
    plan_deadline_s: float = 0.0
    plan_carry_on: bool = False
    plan_reason: str = "initial"  # the reason the next plan will give
    retry_at_s: float = 0.0
    failing_since_s: float | None = None  # first of a run of failed plans
    route_id: int = 0  # 0: no route to fly
    route: Any = None
    stale: bool = False
    fresh_since_s: float = 0.0
    perception_failures: int = 0
    started_s: float = 0.0
    land_since_s: float = 0.0
    goal_reached: bool = False
    reason: str = ""
    control: tuple[str, int] = ("none", 0)
    params: MissionParams = MissionParams()

    def held(self, cause: str) -> bool:
        return any(h.cause == cause for h in self.holds)


def initial_state(
    mode: str, goal_ne_m: tuple[float, float] | None, params: MissionParams | None = None
) -> MissionState:
    return MissionState(GROUND, mode, goal_ne_m, params=params or MissionParams())


def phase_name(s: MissionState) -> str:
    """The phase as the record and the ground link show it."""
    if s.phase == GROUND:
        return "health"
    if s.phase != FLIGHT:
        return s.phase
    if s.holds:
        return "hold"
    if s.planning or s.route_id == 0:
        return "replan" if s.route_id else "plan"
    return "fly"


def control_of(s: MissionState) -> tuple[str, int]:
    """What the vehicle is commanded, by precedence (see the module docstring)."""
    if s.phase != FLIGHT:
        return ("none", 0)
    if s.stale:
        return ("px4hold", 0)
    if s.held("estimate"):  # fresh again, but not for long enough yet: PX4 keeps holding
        return ("px4hold", 0)
    if s.holds or s.route_id == 0 or (s.planning and not s.plan_carry_on):
        return ("hover", 0)
    return ("fly", s.route_id)


def step(s: MissionState, ev: Event, now_s: float) -> tuple[MissionState, list[Action]]:
    """One event in, the new state and the actions to execute, in order."""
    out: list[Action] = []
    s = _handle(s, ev, now_s, out)
    later: list[Action] = []
    s = _maybe_plan(s, now_s, later)
    s = _select_control(s, out)  # the vehicle's command first, then the slow work
    return s, out + later


# -- handlers ------------------------------------------------------------------------------
def _handle(s: MissionState, ev: Event, now: float, out: list[Action]) -> MissionState:
    r = dataclasses.replace
    if isinstance(ev, Tick):
        return _tick(s, now, out)
    if isinstance(ev, Preflight):
        if s.phase != GROUND:
            return s
        if not ev.armed and not ev.in_air:
            out.append(StartFlight("disarmed on the ground"))
            return r(s, phase=TAKEOFF, started_s=now)
        if ev.in_air and ev.resume_airborne:
            out.append(TakeOver("airborne vehicle, --resume-airborne given"))
            return r(s, phase=TAKEOFF, started_s=now)
        why = (
            "vehicle is airborne" if ev.in_air else "vehicle is armed on the ground"
        ) + ": refusing to arm, take off or enter offboard (see --resume-airborne)"
        out.append(Publish("refused", {"reason": why}))
        out.append(Finish(False, why, False))
        return r(s, phase=FAILED, reason=why)
    if isinstance(ev, Airborne):
        if s.phase != TAKEOFF:
            return s
        # holds raised before take-off count their timeouts from now, in the air
        holds = tuple(dataclasses.replace(h, since_s=now) for h in s.holds)
        return r(s, phase=FLIGHT, plan_reason="initial", started_s=now, holds=holds)
    if isinstance(ev, TakeoffFailed):
        if s.phase != TAKEOFF:
            return s
        return _land(s, f"take-off failed: {ev.error}", now, out)
    if isinstance(ev, ModeSwitchRequested):
        return _switch(s, ev, out)
    if isinstance(ev, EstimateStale):
        if s.stale:
            return s
        out.append(Publish("estimate_stale", {"age_s": ev.age_s}))
        return _hold(r(s, stale=True), "estimate", now, f"state {ev.age_s:.2f} s old", out)
    if isinstance(ev, EstimateFresh):
        if not s.stale:
            return s
        out.append(Publish("estimate_fresh", {}))
        return r(s, stale=False, fresh_since_s=now)
    if isinstance(ev, CameraLost):
        out.append(Publish("camera_lost", {"age_s": ev.age_s}))
        return _hold(s, "camera", now, "camera lost", out)
    if isinstance(ev, CameraBack):
        out.append(Publish("camera_back", {"gap_s": ev.gap_s}))
        return _release(s, "camera", "camera back", out)
    if isinstance(ev, PerceptionFailed):
        n = s.perception_failures + 1
        s = r(s, perception_failures=n)
        if n == s.params.perception_fail_k:
            out.append(Publish("perception_lost", {"failures": n, "error": ev.error}))
            return _hold(s, "perception", now, f"{n} frames failed: {ev.error}", out)
        return s
    if isinstance(ev, PerceptionOk):
        s = r(s, perception_failures=0)
        return _release(s, "perception", "frames fused again", out)
    if isinstance(ev, (RuleViolated, RulePredicted, RouteBlocked)):
        return _unsafe(s, ev, now, out)
    if isinstance(ev, PlanReady):
        return _plan_ready(s, ev, out)
    if isinstance(ev, PlanFailed):
        if ev.plan_id != s.plan_id or not s.planning:
            return s
        return _plan_failed(s, ev.error, now, out)
    if isinstance(ev, Command):
        return _command(s, ev, now, out)
    if isinstance(ev, PX4TookControl):
        if s.phase not in (TAKEOFF, FLIGHT):
            return s
        why = f"PX4 took control ({ev.flight_mode}): {ev.reason}"
        out.append(Publish("px4_took_control", {"mode": ev.flight_mode, "reason": ev.reason}))
        return r(s, phase=PX4, reason=why, planning=False, route_id=0, route=None)
    if isinstance(ev, AtGoal):
        if s.phase != FLIGHT or s.route_id == 0:
            return s
        return _land(r(s, goal_reached=True), "at goal", now, out)
    if isinstance(ev, RouteEnded):
        if s.phase != FLIGHT or s.route_id == 0:
            return s
        return r(s, route_id=0, route=None, plan_reason=f"route ended {ev.off_m:.1f} m from goal")
    if isinstance(ev, Landed):
        if s.phase in (GROUND, TAKEOFF, LANDED, FAILED):
            return s
        ok = s.goal_reached and s.phase == LAND
        why = s.reason if s.phase in (LAND, PX4) else f"landed unexpectedly: {ev.detail}"
        out.append(Publish("landed", {"detail": ev.detail}))
        out.append(Finish(s.goal_reached, why, ok))
        return r(s, phase=LANDED, reason=why, planning=False, route_id=0, route=None)
    if isinstance(ev, TaskFailed):
        if ev.restarts >= s.params.task_restarts_land and s.phase == FLIGHT:
            return _land(s, f"task {ev.task} restarted {ev.restarts} times: {ev.error}", now, out)
        return s
    if isinstance(ev, EnergyShort):
        if s.phase != FLIGHT:
            return s
        why = f"energy: {ev.need_s:.0f} s to the goal, {ev.have_s:.0f} s of battery left"
        return _land(s, why, now, out)
    raise TypeError(f"not a mission event: {ev!r}")


def _tick(s: MissionState, now: float, out: list[Action]) -> MissionState:
    p = s.params
    if s.phase == LAND and now - s.land_since_s > p.land_timeout_s:
        why = f"PX4 did not report landed or disarmed within {p.land_timeout_s:g} s of LAND"
        out.append(Publish("land_timeout", {"reason": why}))
        out.append(Finish(s.goal_reached, why, False))
        return dataclasses.replace(s, phase=FAILED, reason=why)
    if s.phase != FLIGHT:
        return s
    if now - s.started_s > p.mission_timeout_s:
        return _land(s, "mission timeout", now, out)
    if s.planning and now > s.plan_deadline_s:
        out.append(Publish("plan_timeout", {"plan_id": s.plan_id}))
        s = _plan_failed(s, f"no plan within {p.plan_deadline_s:g} s", now, out)
        if s.phase != FLIGHT:
            return s
    if s.held("estimate") and not s.stale and now - s.fresh_since_s >= p.resume_after_s:
        s = _release(s, "estimate", "state fresh again", out)
    for h in s.holds:
        limit = p.hold_timeout_s(h.cause)
        if now - h.since_s > limit:
            return _land(s, f"hold ({h.detail}) longer than {limit:g} s", now, out)
    return s


def _hold(s: MissionState, cause: str, now: float, detail: str, out: list[Action]) -> MissionState:
    """Add a hold cause: the route and any outstanding plan are dropped (the vehicle stops
    where it is; after the hold a new route starts from rest)."""
    if s.held(cause):
        return s
    if s.phase == FLIGHT:
        out.append(Publish("hold", {"cause": cause, "detail": detail}))
    return dataclasses.replace(
        s,
        holds=(*s.holds, HoldCause(cause, now, detail)),
        route_id=0,
        route=None,
        planning=False,
        plan_reason=f"after hold: {detail}",
    )


def _release(s: MissionState, cause: str, detail: str, out: list[Action]) -> MissionState:
    if not s.held(cause):
        return s
    if s.phase == FLIGHT:
        out.append(Publish("hold_cleared", {"cause": cause, "detail": detail}))
    return dataclasses.replace(s, holds=tuple(h for h in s.holds if h.cause != cause))


def _switch(s: MissionState, ev: ModeSwitchRequested, out: list[Action]) -> MissionState:
    if ev.to_mode == s.mode:
        return s
    crossing = ev.trigger_t_s if ev.crossing_t_s is None else ev.crossing_t_s
    out.append(SwitchMode(s.mode, ev.to_mode, ev.reason, ev.trigger_t_s, crossing))
    s = dataclasses.replace(s, mode=ev.to_mode)
    if s.phase != FLIGHT:
        return s  # on the ground, taking off or landing: the next plan (if any) uses it
    # nothing planned under the old mode is flown again: drop the route and the plan
    return dataclasses.replace(
        s, route_id=0, route=None, planning=False, plan_reason=f"mode switch to {ev.to_mode}"
    )


def _unsafe(
    s: MissionState,
    ev: RuleViolated | RulePredicted | RouteBlocked,
    now: float,
    out: list[Action],
) -> MissionState:
    """The route in flight is unsafe: hover while a new one is planned."""
    if isinstance(ev, RouteBlocked):
        why = ev.reason
    elif isinstance(ev, RuleViolated):
        why = f"rule {ev.rule_id} violated (robustness {ev.value:.2f})"
    else:  # not violated: its best still possible robustness is under the margin
        why = (
            f"rule {ev.rule_id} close to a violation (its robustness can be at most "
            f"{ev.value:.2f}, under the assurance margin)"
        )
    if s.phase != FLIGHT or s.route_id == 0:
        return s  # hovering or planning already: the next plan sees the same map
    out.append(Publish("route_unsafe", {"reason": why}))
    if s.planning:  # a carry-on replan is running: stop flying, let it finish
        return dataclasses.replace(s, route_id=0, route=None, plan_carry_on=False)
    return dataclasses.replace(s, route_id=0, route=None, plan_reason=why)


def _plan_ready(s: MissionState, ev: PlanReady, out: list[Action]) -> MissionState:
    if ev.plan_id != s.plan_id or not s.planning or ev.mode != s.mode or s.phase != FLIGHT:
        out.append(Publish("plan_discarded", {"plan_id": ev.plan_id, "mode": ev.mode}))
        return s
    return dataclasses.replace(
        s, planning=False, route_id=ev.plan_id, route=ev.route, failing_since_s=None
    )


def _plan_failed(s: MissionState, error: str, now: float, out: list[Action]) -> MissionState:
    out.append(Publish("plan_failed", {"plan_id": s.plan_id, "error": error}))
    first = s.failing_since_s if s.failing_since_s is not None else now
    s = dataclasses.replace(
        s,
        planning=False,
        failing_since_s=first,
        retry_at_s=now + s.params.plan_retry_period_s,
        route_id=0 if not s.plan_carry_on else s.route_id,
        route=None if not s.plan_carry_on else s.route,
    )
    if now - first >= s.params.plan_retry_s:
        return _land(s, f"no safe plan for {now - first:.0f} s: {error}", now, out)
    return s


def _command(s: MissionState, ev: Command, now: float, out: list[Action]) -> MissionState:
    if ev.cmd == "hold":
        return _hold(s, "operator", now, "operator hold", out)
    if ev.cmd == "resume":
        return _release(s, "operator", "operator resume", out)
    if ev.cmd == "land":
        if s.phase in (FLIGHT, TAKEOFF):
            return _land(s, "operator: land", now, out)
        return s
    if ev.cmd == "goal" and ev.goal_ne_m is not None:
        s = dataclasses.replace(s, goal_ne_m=ev.goal_ne_m, goal_reached=False)
        if s.phase == FLIGHT and s.route_id:
            # the current route is still safe: keep flying it while the new one is planned
            out.append(Publish("new_goal", {"goal_ne_m": list(ev.goal_ne_m)}))
            return _request(s, now, f"new goal {ev.goal_ne_m}", True, out)
        return dataclasses.replace(s, plan_reason=f"new goal {ev.goal_ne_m}")
    return s


def _land(s: MissionState, why: str, now: float, out: list[Action]) -> MissionState:
    out.append(Land(why))
    return dataclasses.replace(
        s, phase=LAND, reason=why, land_since_s=now, planning=False, route_id=0, route=None
    )


def _request(
    s: MissionState, now: float, reason: str, carry_on: bool, out: list[Action]
) -> MissionState:
    pid = s.plan_id + 1
    out.append(Plan(pid, reason, s.mode, now + s.params.plan_deadline_s, carry_on))
    return dataclasses.replace(
        s,
        plan_id=pid,
        planning=True,
        plan_deadline_s=now + s.params.plan_deadline_s,
        plan_carry_on=carry_on,
        plan_reason=reason,
    )


def _maybe_plan(s: MissionState, now: float, out: list[Action]) -> MissionState:
    """Request a plan when the mission needs a route and nothing stops it planning."""
    if (
        s.phase != FLIGHT
        or s.planning
        or s.route_id
        or s.holds
        or s.stale
        or s.goal_ne_m is None
        or now < s.retry_at_s
    ):
        return s
    return _request(s, now, s.plan_reason, False, out)


def _select_control(s: MissionState, out: list[Action]) -> MissionState:
    new = control_of(s)
    if new == s.control:
        return s
    old = s.control
    why = phase_name(s) if not s.holds else "; ".join(h.detail for h in s.holds)
    if new[0] == "px4hold":
        out.append(PX4Hold(why))
    elif new[0] in ("hover", "fly"):
        if old[0] == "px4hold":
            out.append(ResumeOffboard("state fresh again"))
        if new[0] == "hover":
            out.append(Hover(why))
        else:
            out.append(Fly(s.route_id, s.route))
    return dataclasses.replace(s, control=new)
