"""What the mission's actions do to the world: the pilot, the world model, the planner, the
rule monitors and the flight record, behind `execute(action)`.

Owned by the runtime shell (`agent/runtime.py`); it reads the mission state it is given and
reports back only through `post` (mission events), never by setting flags.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import mission as M
from .assurance import ClearanceGuard, MonitorParams, RuleMonitors, rescreen
from .clock import Clock
from .config import AgentConfig
from .control import Shield, ShieldLimits, TrackerGains
from .evaluation.record import STATUS_CODES, Recorder
from .link import Vehicle, VehicleError
from .logs import get_logger
from .mission.machine import MissionState, phase_name
from .modes import NORMAL
from .pilot import Pilot, PilotConfig
from .planning import rrtx
from .planning.grid_planner import GridPlanner
from .planning.problem import Planner, PlanningError
from .planning.route import (
    HiddenSigns,
    Route,
    RouteSettings,
    commit_distance_m,
    pause_s,
    plan_route,
)
from .planning.tree_planner import TreePlanner
from .record_sink import RecordSink
from .rules import RuleSet
from .signals import SIGNAL_NAMES as SIGNALS
from .signals import MapView, SignalDeriver, params_for
from .stl import Always
from .stl.syntax import horizon_samples
from .world_model import WorldModel, plan_margin_m

log = get_logger("flight")
ROUTE_SPEED_OF_CAP = 0.85  # routes are timed at this fraction of the shield's speed cap
# the longest the new mode's rules wait after a switch for the vehicle to meet them (out of
# the new buffer, under the new limit); in the 200-seed paper campaign the median hand-over
# took 0.71 s and 25 of 200 reached this deadline (docs/eval/paper-raycast-200-seeds.md)
HANDOVER_MAX_S = 5.0


def handover_margin_m(resolution_m: float) -> float:
    """How far beyond the new mode's clearance the belief must put the vehicle before the
    new rules start: the route's margin and one cell, for the belief's error (the mapped tree
    edge sits 0.3-0.5 m off the true one, cell quantised). With half the route's margin the
    new rules started at the switch's sample 2.24 / 2.34 m from a tree on the belief,
    1.92 / 1.87 m on the truth (R2 in low battery, campaign seeds 178 and 182); with the
    route's margin alone 182 started at 2.44 m believed, 1.98 m true."""
    return plan_margin_m(resolution_m) + resolution_m


STATE = ("north_m", "east_m", "down_m", "north_m_s", "east_m_s", "down_m_s")
TrueState = Callable[[], tuple[float, float, float, float, float, float]]


def _tracker_gains(response_tau_s: float) -> TrackerGains:
    """The tracker for a vehicle whose velocity loop answers in `response_tau_s` and leaves
    the wind (our simulated PX4; 0 for real PX4, whose loop rejects it): the reference's
    velocity led by that time, holds damped on the estimated velocity."""
    if response_tau_s <= 0:
        return TrackerGains()
    return TrackerGains(lead_s=response_tau_s, kd_hold=1.0)


@dataclass(frozen=True)
class FlightParams:
    """The flight side's own settings, built once from `AgentConfig`."""

    takeoff_altitude_m: float
    monitor_dt_s: float
    planning_hz: float
    screen: bool
    assurance_margin: float
    replan_lead_s: float
    arrive_m: float
    offload: bool
    speed_error_fraction: float = 0.0
    planner: str = "rrtx"

    @staticmethod
    def of(cfg: AgentConfig, opt: Any) -> FlightParams:
        return FlightParams(
            cfg.vehicle.takeoff_altitude_m,
            cfg.rates.monitor_dt_s,
            cfg.rates.planning_hz,
            cfg.planning.screen,
            opt.assurance_margin,
            opt.replan_lead_s,
            opt.arrive_m,
            opt.offload,
            cfg.vehicle.speed_error_fraction,
            cfg.planning.planner,
        )


def make_planner(name: str, world: WorldModel) -> Planner:
    """The planning worker's planner, one for the flight: the persistent RRT-X over the
    world model's map (its kernels compiled here, before take-off, not in the first plan)
    or the grid planner."""
    if name == "grid":
        return GridPlanner(16)
    rrtx.warm_up()
    g = world.grid
    return TreePlanner(((g.rows, g.cols), g.resolution_m, g.origin_n_m, g.origin_e_m))


def _history_len(rules: RuleSet, p: FlightParams) -> int:
    """Samples of the longest body horizon of any mode's G[0,inf] hard rule, plus one."""
    longest = 0.0
    for mode in rules.modes.values():
        for f in (g for spec in mode.specs for g in (spec.formula, spec.screened)):
            body = f.arg if isinstance(f, Always) and math.isinf(f.hi) else f
            h = horizon_samples(body, p.monitor_dt_s)
            if math.isfinite(h):
                longest = max(longest, h)
    return int(longest) + 1


class Flight:
    def __init__(
        self,
        cfg: AgentConfig,
        rules: RuleSet,
        vehicle: Vehicle,
        clock: Clock,
        opt: Any,
        post: Callable[[M.Event], None],
        publish: Callable[..., None],
        sink: RecordSink,
        truth: MapView | None,
        true_state: TrueState | None,
    ) -> None:
        self.p = FlightParams.of(cfg, opt)
        self.rules = rules
        self.vehicle = vehicle
        self.clock = clock
        self.post = post
        self.publish = publish
        self.sink = sink
        self.truth = truth
        self.true_state = true_state
        self.world = WorldModel(cfg, rules, NORMAL)
        self.planner = make_planner(self.p.planner, self.world)
        self.shield = Shield(
            ShieldLimits.for_vehicle(
                rules.modes[NORMAL].speed_limit_kph, self.p.speed_error_fraction
            )
        )
        self.pilot = Pilot(
            vehicle,
            clock,
            self.shield,
            PilotConfig(
                rate_hz=cfg.rates.control_hz,
                health_timeout_s=cfg.vehicle.health_timeout_s,
                response_tau_s=cfg.vehicle.velocity_response_tau_s,
                gains=_tracker_gains(cfg.vehicle.velocity_response_tau_s),
                position_std_m=cfg.vehicle.telemetry_position_std_m,
                velocity_std_m_s=cfg.vehicle.telemetry_velocity_std_m_s,
            ),
        )
        self.guard = ClearanceGuard(self.world.cmap, rules.modes[NORMAL].clearance_m)
        self.pilot.setpoint_guard = self.guard
        self.pilot.on_stale = lambda age: post(M.EstimateStale(age))
        self.pilot.on_fresh = lambda: post(M.EstimateFresh())
        self.pilot.on_route_end = self._route_end
        self.pilot.on_px4_took = lambda mode, why: post(M.PX4TookControl(mode, why))
        self.pilot.on_watchdog = lambda why: publish("watchdog_hold", reason=why)
        self.pilot.on_paused = self._paused
        self.pilot.on_landed = lambda detail: post(M.Landed(detail))
        self.sig_params = params_for(rules.modes[NORMAL].stopped_kph)
        self.deriver = SignalDeriver(self.world.view, self.sig_params)
        self.signals: dict[str, float] = {}  # the belief's STL signals at the last monitor step
        self.stop_served_t = -math.inf  # when the vehicle last stopped at a sign (served it)
        # the belief's signals over the last rule horizon: obligations in progress (4 s on
        # the sidewalk already) are screened with each new route as their continuation
        self.history: deque[dict[str, float]] = deque(maxlen=_history_len(rules, self.p))
        self.true_deriver = SignalDeriver(truth, self.sig_params) if truth is not None else None
        self.mode_name = NORMAL  # whose rules are monitored (the new mode's once they can be met)
        self._deferred: str | None = None
        self.monitors: RuleMonitors | None = None
        self.route: Route | None = None
        self.battery_pct = math.nan
        self.signs_planned: tuple[tuple[float, float], ...] = ()
        self.mode_switches: list[dict[str, Any]] = []
        self._jobs: set[asyncio.Task[None]] = set()
        self.goal_ne_m: tuple[float, float] | None = None  # of the latest plan request
        # route id -> (request time, reason, planner) of the plans ready, not yet flown
        self._requested: dict[int, tuple[float, str, str]] = {}
        self.rule_ids = sorted(
            {s.rule_id for m in rules.modes.values() for s in (*m.specs, *m.soft)}
        )

    # -- actions ---------------------------------------------------------------------------
    async def execute(self, a: M.Action, s: MissionState) -> None:
        if isinstance(a, M.StartFlight):
            self._spawn(self._start(self.pilot.start(self.p.takeoff_altitude_m)), "takeoff")
        elif isinstance(a, M.TakeOver):
            self._spawn(self._start(self.pilot.take_over()), "take-over")
        elif isinstance(a, M.Hover):
            self.route = None
            if self.monitors is not None:
                self.monitors.disarm()
            self.pilot.hover_here()
        elif isinstance(a, M.Fly):
            self._fly(a.route)
        elif isinstance(a, M.PX4Hold):
            self.route = None
            await self.pilot.px4_hold(a.reason)
        elif isinstance(a, M.ResumeOffboard):
            await self.pilot.resume_offboard()
        elif isinstance(a, M.Plan):
            await self._plan(a, s)
        elif isinstance(a, M.SwitchMode):
            await self._switch(a)
        elif isinstance(a, M.Land):
            self.route = None
            self._publish_switch(None)  # a switch whose route never flew: latency none
            await self.pilot.land()

    def _spawn(self, coro: Any, name: str) -> None:
        """A background job (take-off, a plan) whose failure is logged, never lost."""
        task = asyncio.get_running_loop().create_task(coro, name=name)
        self._jobs.add(task)

        def done(t: asyncio.Task[None]) -> None:
            self._jobs.discard(t)
            if not t.cancelled() and t.exception() is not None:
                log.error("job failed", job=name, error=repr(t.exception()))

        task.add_done_callback(done)

    async def _start(self, coro: Any) -> None:
        """Take off (or take over), then `Airborne`; a failure is a `TakeoffFailed`."""
        try:
            await coro
        except VehicleError as e:
            self.post(M.TakeoffFailed(f"{type(e).__name__}: {e}"))
            return
        self.start_monitors()
        self.post(M.Airborne())

    def _paused(self, sign_ne_m: tuple[float, float]) -> None:
        """The pilot held a planned pause for the sign at `sign_ne_m` (as planned): served,
        also where the mapped sign has since moved (`SignalDeriver.serve`)."""
        self.deriver.serve(sign_ne_m)
        self.publish("sign_served", sign_ne_m=[round(v, 3) for v in sign_ne_m])

    def _route_end(self, off_m: float) -> None:
        goal = self.goal_ne_m
        if goal is not None:
            off_m = math.dist(self.pilot.estimate().pos_ned_m[:2], goal)
        self.post(M.AtGoal() if off_m <= self.p.arrive_m else M.RouteEnded(off_m))

    def _fly(self, route: Route) -> None:
        t0 = self.clock.now()
        req = self._requested.pop(id(route), None)
        self._requested.clear()  # routes of requests that never flew
        if req is not None:
            # replan latency: from the request (the trigger) to its route flying
            self.publish("route_flying", reason=req[1], latency_s=t0 - req[0], planner=req[2])
        self.route = route
        self.pilot.follow(route.trajectory, t0)
        if self.monitors is not None:
            self.monitors.rearm()
        self._publish_switch(t0)

    def _publish_switch(self, t_fly: float | None) -> None:
        """The `mode_switched` events of the switches not yet published, once each: when the
        new mode's route flies (`t_fly`: the latency runs to it) or when the mission ends
        without one. A switch followed by another before any route flew is published too,
        as superseded, with no latency (no route of its mode ever flew)."""
        pending = [sw for sw in self.mode_switches if not sw.get("published")]
        for k, sw in enumerate(pending):
            sw["published"] = True
            last = k == len(pending) - 1
            if t_fly is not None and last:
                sw["latency_s"] = t_fly - sw["t_s"]
                sw["since_crossing_s"] = t_fly - sw["crossing_t_s"]
            fields = {("trigger_t_s" if k == "t_s" else k): v for k, v in sw.items()}
            fields.pop("published")
            if not last:
                fields["superseded"] = True
            self.publish("mode_switched", **fields)

    # -- planning --------------------------------------------------------------------------
    async def _plan(self, a: M.Plan, s: MissionState) -> None:
        """Plan on a snapshot of the belief; the result is a `PlanReady`/`PlanFailed` event
        for the request's id (a late result of an old request is discarded by the mission)."""
        self.goal_ne_m = s.goal_ne_m
        t_req = self.clock.now()
        est = self.pilot.estimate()
        # the new route starts where and at the speed the vehicle will be: no stop and
        # restart (e.g. on a sidewalk band)
        vel, start = self._route_start(est)
        assert s.goal_ne_m is not None
        job = self._route_job(start, s.goal_ne_m, vel, a.mode)
        served = list(self.deriver.served)
        view = self.world.view

        def done(route: Route | None, err: str | None, ms: float) -> None:
            if route is None:
                self.publish("plan_failed", reason=a.reason, error=err)
                self.post(M.PlanFailed(a.plan_id, err or "planning failed"))
                return
            self.signs_planned = tuple(HiddenSigns(view, served, 1.5).stop_signs)
            how = self._record_plan(route, a, ms)
            self._requested[id(route)] = (t_req, a.reason, how)
            self.post(M.PlanReady(a.plan_id, a.mode, route))

        if not self.p.offload:
            done(*_timed(job))  # lockstep: the loop blocks, PX4 keeps the last setpoint
            self.vehicle.feed_watchdog()
            await asyncio.sleep(0)  # let the loop turn: a lockstep clock charges the compute
            return

        async def run() -> None:
            done(*(await asyncio.to_thread(_timed, job)))

        self._spawn(run(), f"plan-{a.plan_id}")

    def _route_start(self, est: Any) -> tuple[tuple[float, float], tuple[float, float]]:
        """(initial velocity, start point) of a new route: where the vehicle will be after
        the replan lead, at its speed (the route's profile caps it at the route speed)."""
        n, e = est.pos_ned_m[0], est.pos_ned_m[1]
        vn, ve = est.vel_ned_m_s[0], est.vel_ned_m_s[1]
        if math.hypot(vn, ve) < 0.2:
            return (0.0, 0.0), (n, e)
        lead = self.p.replan_lead_s
        return (vn, ve), (n + vn * lead, e + ve * lead)

    def history_arrays(self) -> dict[str, np.ndarray]:
        """The recent belief signals as arrays (a snapshot: the planner runs off the loop)."""
        rows = list(self.history)
        if not rows:
            return {}
        return {k: np.array([r[k] for r in rows], float) for k in rows[0]}

    def _route_settings(self, mode_name: str, vel: Any, pause_left_s: float) -> RouteSettings:
        mode = self.rules.modes[mode_name]
        return RouteSettings(
            speed_m_s=ShieldLimits.for_vehicle(
                mode.speed_limit_kph, self.p.speed_error_fraction
            ).max_horizontal_m_s
            * ROUTE_SPEED_OF_CAP,
            down_m=-self.p.takeoff_altitude_m,
            dt_s=self.p.monitor_dt_s,
            initial_vel_ne_m_s=tuple(vel),
            initial_pause_s=pause_left_s,
        )

    def pause_left_s(self, mode_name: str) -> float:
        """What is left of the stop-sign pause the vehicle is in (0 when none)."""
        pause = pause_s(self.rules.modes[mode_name])
        if pause <= 0:
            return 0.0
        since = self.clock.now() - self.stop_served_t
        return max(0.0, pause + RouteSettings.pause_margin_s - since)

    def _route_job(
        self, start: tuple[float, float], goal: tuple[float, float], vel: Any, mode_name: str
    ) -> Callable[[], Route]:
        mode = self.rules.modes[mode_name]
        cm, view = self.world.cmap, self.world.view  # immutable snapshots of this moment
        served = list(self.deriver.served)
        history = self.history_arrays()
        settings = self._route_settings(mode_name, vel, self.pause_left_s(mode_name))
        origin = (cm.spec.origin_n_m, cm.spec.origin_e_m)
        screen = self.p.screen
        planner = self.planner

        def job() -> Route:
            return plan_route(
                cm.cost, cm.spec.resolution_m, origin, view, mode, start, goal, settings,
                served, planner=planner, screen=screen, history=history,
            )  # fmt: skip

        return job

    def _record_plan(self, route: Route, a: M.Plan, plan_ms: float) -> str:
        """Publish and record the plan; returns how the planner found its last path."""
        res = route.screening
        how = getattr(self.planner, "last", "") or self.planner.name
        self.publish(
            "replan" if a.reason != "initial" else "plan",
            reason=a.reason,
            mode=a.mode,
            plan_ms=round(plan_ms, 1),
            planner=how,
            candidates=len(res.candidates),
            rounds=res.rounds,
            escape=route.escape,
            length_m=float(np.linalg.norm(np.diff(route.path, axis=0), axis=1).sum()),
        )
        cands = [
            {
                "path": c.path,
                "classification": c.classification,
                "cost": c.cost,
                "note": c.note,
                "chosen": c is res.best,
                "robustness": {r.rule_id: r.robustness for r in c.results},
            }
            for c in res.candidates
        ]
        traj = route.trajectory
        stops = [  # where the route pauses (times from its start) and the sign it pauses for
            {"t_s": [a0, b0], "at_ne_m": traj.sample(a0)[0].tolist(), "sign_ne_m": sign}
            for a0, b0 in traj.stops
            for sign in [
                next((d.sign_ne_m for d in traj.departures if math.isclose(d.t_s, b0)), None)
            ]
        ]
        self.sink.plan(
            self.clock.now(), a.reason, a.mode, cands, signs_ne_m=self.signs_planned, stops=stops
        )
        return how

    # -- modes -----------------------------------------------------------------------------
    async def _switch(self, a: M.SwitchMode) -> None:
        """The paper's procedure: discard the cost map and rebuild it for the new mode from
        the same semantic grid; the mission hovers and replans. The new rules are monitored
        from when they can be met: below the new speed limit (the shield is tightened now)
        and outside the new buffer (the new route leaves it first)."""
        world = self.world
        self.sink.costmap(f"before_{a.to_mode}", snapshot_later(world))
        if self.p.offload:
            await asyncio.to_thread(world.set_mode, a.to_mode)
        else:
            world.set_mode(a.to_mode)
        self.deriver.view = world.view
        new = self.rules.modes[a.to_mode]
        self.shield.set_limits(
            ShieldLimits.for_vehicle(new.speed_limit_kph, self.p.speed_error_fraction)
        )
        self.guard.cmap = world.cmap
        self._deferred = a.to_mode
        self.mode_switches.append(
            {
                "t_s": a.trigger_t_s,
                "from": a.from_mode,
                "to": a.to_mode,
                "reason": a.reason,
                "crossing_t_s": a.crossing_t_s,
                "applied_t_s": self.clock.now(),
                "latency_s": None,  # set when the new mode's route flies
            }
        )

    def maybe_start_mode(self, dist_o_m: float, speed_kph: float) -> None:
        """Hand the monitors over to the deferred mode once its rules can be met, and at the
        latest `HANDOVER_MAX_S` after the switch (then judged wherever the vehicle is: a
        vehicle that cannot leave the new buffer is not spared the new rules)."""
        mode = self._deferred
        if mode is None:
            return
        new = self.rules.modes[mode]
        margin = handover_margin_m(self.world.grid.resolution_m)
        # below the new limit with the shield's margin (the estimate reads low at speed; on
        # a vehicle with a measured speed error, by up to that fraction)
        true_kph = speed_kph * (1.0 + self.p.speed_error_fraction)
        switched_s = self.mode_switches[-1]["applied_t_s"] if self.mode_switches else -math.inf
        overdue = self.clock.now() - switched_s >= HANDOVER_MAX_S
        if not overdue and (
            dist_o_m < new.clearance_m + margin or true_kph >= 0.85 * new.speed_limit_kph
        ):
            return
        self._deferred = None
        self.finish_monitors()
        self.mode_name = mode
        self.start_monitors()
        self.guard.clearance_m = new.clearance_m
        self.publish("rules_active", mode=mode)

    # -- monitors and the record -----------------------------------------------------------
    def start_monitors(self) -> None:
        mode = self.rules.modes[self.mode_name]
        params = MonitorParams(
            self.p.monitor_dt_s, self.p.assurance_margin, self.rules.signal_ranges
        )
        self.monitors = RuleMonitors(mode, params)
        if self.route is not None:
            self.monitors.rearm()

    def finish_monitors(self) -> None:
        if self.monitors is None:
            return
        self.publish("monitors_finished", mode=self.mode_name, robustness=self.monitors.finish())
        self.monitors = None

    def monitor_step(self, s: MissionState) -> None:
        est = self.pilot.estimate()
        n, e, d = est.pos_ned_m
        vn, ve, vd = est.vel_ned_m_s
        self.guard.cmap = self.world.cmap
        sig = self.deriver.step(n, e, vn, ve)
        self.signals = sig
        self.history.append(sig)
        if sig.get("at_stop", 0.0) > 0.5:  # a sign served now: its pause starts
            self.stop_served_t = self.clock.now()
        self.maybe_start_mode(sig["dist_o_m"], sig["speed_kph"])
        verdicts: dict[str, Any] = {}
        if self.monitors is not None:
            verdicts, events = self.monitors.update(sig)
            for rid, value in self.monitors.violations:
                self.publish("violation", rule=rid, mode=self.mode_name, value=value)
            self.monitors.violations.clear()
            if phase_name(s) == "fly":
                for ev in events:
                    self.post(ev)
        self._record_sample(est.t_s, (n, e, d, vn, ve, vd), sig, verdicts, s)

    def _record_sample(
        self, t_s: float, state: tuple[float, ...], sig: dict[str, float], verdicts: Any, s: Any
    ) -> None:
        rec = self.sink
        row: list[float] = [
            t_s,
            rec.code("mode", self.mode_name),
            rec.code("phase", phase_name(s)),
            *state,
            *(sig.get(k, math.nan) for k in SIGNALS),
        ]
        if self.true_state is not None:
            ts = self.true_state()
            row += ts
            if self.true_deriver is not None:
                tsig = self.true_deriver.step(ts[0], ts[1], ts[3], ts[4])
                row += [tsig.get(k, math.nan) for k in SIGNALS]
        elif self.truth is not None:
            row += [math.nan] * len(SIGNALS)
        last = self.shield.last
        row += [self.battery_pct, last.north_m_s, last.east_m_s, last.down_m_s]
        for rid in self.rule_ids:
            v = verdicts.get(rid)
            if v is None:
                row += [math.nan, math.nan, math.nan]
            else:
                row += [v.lower, v.upper, float(STATUS_CODES.index(v.status))]
        rec.sample(t_s, row)

    def rescreen_job(self, s: MissionState) -> Callable[[], str | None] | None:
        """The re-screening of the rest of the route as a job on snapshots (None: nothing
        to screen now)."""
        route = self.route
        if route is None or phase_name(s) != "fly" or self.pilot.traj is None:
            return None
        t_rel = self.clock.now() - self.pilot.traj_t0
        view, cmap, mode = self.world.view, self.world.cmap, self.world.mode
        served, planned, screen = list(self.deriver.served), self.signs_planned, self.p.screen
        history = self.history_arrays()
        commit = commit_distance_m(self._route_settings(mode.name, (0.0, 0.0), 0.0))

        def job() -> str | None:
            return rescreen(
                route, t_rel, view, cmap, mode, served, planned, screen, history, commit
            )

        return job

    def columns(self) -> tuple[list[str], dict[str, tuple[str, ...]]]:
        from .runtime import PHASES

        cols = ["t_s", "mode", "phase", *STATE, *SIGNALS]
        if self.true_state is not None:
            cols += [f"true_{c}" for c in STATE]
        if self.truth is not None:
            cols += [f"true_{k}" for k in SIGNALS]
        cols += ["battery_percent", "setpoint_north_m_s", "setpoint_east_m_s", "setpoint_down_m_s"]
        for r in self.rule_ids:
            cols += [f"rho_lo:{r}", f"rho_hi:{r}", f"status:{r}"]
        codes: dict[str, tuple[str, ...]] = {"mode": tuple(self.rules.modes), "phase": PHASES}
        codes.update({f"status:{r}": STATUS_CODES for r in self.rule_ids})
        return cols, codes


def open_recorder(
    path: Path,
    cols: list[str],
    codes: dict[str, tuple[str, ...]],
    dt_s: float,
    meta: dict[str, Any],
) -> Callable[[], Recorder]:
    return lambda: Recorder(path, cols, codes, dt_s, {**meta, "started_unix_s": time.time()})


def snapshot_later(world: WorldModel) -> Callable[[], dict[str, np.ndarray]]:
    """The arrays of this moment, compressed later on the writer thread."""
    snap = world.snapshot()
    return lambda: snap


def _timed(job: Callable[[], Route]) -> tuple[Route | None, str | None, float]:
    """Run a planning job: (route, None, ms), or (None, the error, ms) when it failed. A bug
    in the planner is a failed plan too (hold, retry, land), never the end of the mission:
    an IndexError in screening once ended a campaign trial's whole agent."""
    w0 = time.perf_counter()
    try:
        route = job()
    except PlanningError as e:
        return None, f"{type(e).__name__}: {e}", (time.perf_counter() - w0) * 1000
    except Exception as e:  # noqa: BLE001 - any planner bug: logged, typed as a failed plan
        log.exception("planner error", error=f"{type(e).__name__}: {e}")
        return None, f"planner error: {type(e).__name__}: {e}", (time.perf_counter() - w0) * 1000
    return route, None, (time.perf_counter() - w0) * 1000
