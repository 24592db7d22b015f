"""The agent: one asyncio TaskGroup joining the flight link, perception, mapping, planning,
online STL monitoring, modes, the ground link and the service watchdog.

Tasks (named as below in logs):
  mission     phases connect -> health -> arm/takeoff -> plan -> fly -> (replan | mode
              switch | hold) -> land, through the `Pilot` (control loop >= 20 Hz, shield,
              stale guards); safety-critical: if it fails the agent holds and stops
  perception  frame -> segmenter (worker thread when `offload`) -> world model update ->
              re-screen the remaining route on the new belief (runtime assurance)
  monitor     every `monitor_dt_s`: state estimate -> STL signals -> online monitors of the
              active mode -> flight record; violations and predicted violations -> replan
  battery     battery telemetry and PX4's warning -> mode manager (debounce, hysteresis)
  attitude    latest yaw for the camera pose
  groundlink  MQTT (optional); broker loss never reaches flight; its validated commands
              (mode, goal, hold, resume, land) arrive through `apply_command`
  heartbeat   systemd WATCHDOG=1 while the control loop is alive
Non-critical tasks are restarted with backoff when they fail. Stages pass frozen values
(estimates, routes, mode switches) through attributes that hold only the latest value.
Every exit path, including SIGTERM and a crashed task, ends in `Pilot.safe_hold`, unless
PX4 has taken control or is landing. The monitor task, the re-screening and the clearance
guard are in `agent/assurance.py`.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import time
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from .assurance import Assurance
from .clock import Clock, LoopClock
from .config import AgentConfig
from .control import Shield, ShieldLimits
from .evaluation.record import STATUS_CODES, Recorder
from .link import Vehicle, VehicleError
from .logs import get_logger
from .mapping.camera_model import Pose
from .modes import NORMAL, ModeManager, ModePolicy, ModeSwitch
from .perception.segmenter import Segmenter
from .pilot import Pilot, PilotConfig
from .planning.problem import PlanningError
from .planning.route import HiddenSigns, Route, RouteSettings, plan_route
from .rules import RuleSet
from .sdnotify import Notifier, watchdog_period_s
from .signals import SIGNAL_NAMES as SIGNALS
from .signals import MapView, SignalDeriver
from .stl import OnlineMonitor
from .world_model import WorldModel, plan_margin_m

log = get_logger("runtime")

PHASES = (
    "connect",
    "health",
    "takeoff",
    "plan",
    "fly",
    "replan",
    "hold",
    "land",
    "landed",
    "failed",
)
STATE = ("north_m", "east_m", "down_m", "north_m_s", "east_m_s", "down_m_s")


class FrameFeed(Protocol):
    """Camera frames for the agent: the next image and its capture time on the agent's
    clock, or None when no frame came within `timeout_s` (a dropout)."""

    async def next(self, timeout_s: float) -> tuple[float, np.ndarray] | None: ...


TrueState = Callable[[], tuple[float, float, float, float, float, float]]


@dataclass(frozen=True)
class RuntimeOptions:
    offload: bool = True  # model inference and planning in worker threads (real time)
    mission_timeout_s: float = 900.0
    assurance_margin: float = 0.1  # an online upper bound below this is a predicted violation
    plan_retry_s: float = 20.0  # hold and retry a failed plan this long, then land
    replan_lead_s: float = 0.15  # a replan in motion starts this far ahead of the vehicle
    arrive_m: float = 1.0
    restart_backoff_s: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)


@dataclass
class Outcome:
    goal_reached: bool = False
    phase: str = "connect"
    reason: str = ""
    t_start_s: float = 0.0
    t_end_s: float = 0.0
    mode_switches: list[dict[str, Any]] = field(default_factory=list)


class Agent(Assurance):
    """`async with Agent(...) as a: outcome = await a.run()`"""

    def __init__(
        self,
        cfg: AgentConfig,
        rules: RuleSet,
        vehicle: Vehicle,
        frames: FrameFeed | None,
        segmenter: Segmenter,
        goal_ne_m: tuple[float, float] | None,
        record_dir: Path | None = None,
        options: RuntimeOptions | None = None,
        truth: MapView | None = None,
        true_state: TrueState | None = None,
        notifier: Notifier | None = None,
        groundlink: Any = None,
        clock: Clock | None = None,
        meta: dict[str, Any] | None = None,
    ) -> None:
        self.cfg = cfg
        self.rules = rules
        self.vehicle = vehicle
        self.frames = frames
        self.segmenter = segmenter
        self.goal_ne_m = goal_ne_m
        self.opt = options or RuntimeOptions()
        self.truth = truth
        self.true_state = true_state
        self.notifier = notifier or Notifier(address="")
        self.groundlink = groundlink
        self.clock = clock or LoopClock()
        self.world = WorldModel(cfg, rules, NORMAL)
        m = cfg.modes
        self.modes = ModeManager(
            tuple(rules.modes),
            ModePolicy(m.low_battery_percent, m.dwell_s, m.hysteresis_percent, m.use_px4_warning),
        )
        self.mode_name = NORMAL  # the mode whose rules the vehicle flies under now
        self.shield = Shield(ShieldLimits(rules.modes[NORMAL].speed_limit_kph))
        self.pilot = Pilot(
            vehicle,
            self.clock,
            self.shield,
            PilotConfig(
                rate_hz=cfg.rates.control_hz, health_timeout_s=cfg.vehicle.health_timeout_s
            ),
        )
        self.pilot.setpoint_guard = self._clearance_guard
        self.guard_events = 0
        self.outcome = Outcome()
        self.phase = "connect"
        self.route: Route | None = None
        self.interrupt = asyncio.Event()
        self.reasons: list[str] = []
        self.pending_switch: ModeSwitch | None = None
        self.hold_requested = False
        self.land_requested = False
        self.camera_ok = frames is not None
        self.last_frame_t = -math.inf
        self.yaw_rad = 0.0
        self.deriver = SignalDeriver(self.world.view)
        self.true_deriver = SignalDeriver(truth) if truth is not None else None
        self.monitors: dict[str, OnlineMonitor] = {}
        self._statuses: dict[str, str] = {}
        self.monitoring = False
        self.recorder: Recorder | None = None
        self.record_dir = record_dir
        self.meta = meta or {}
        self._crashes: dict[str, int] = {}
        self._battery_pct = math.nan
        self._signs_planned = 0
        self._rule_ids: list[str] = []
        self._hard: set[str] = set()
        self._predicted: set[str] = set()
        self._deferred_mode: str | None = None
        self.fault_injector: Callable[[str], None] | None = None  # tests: raise inside a task

    # -- lifecycle -------------------------------------------------------------------------
    async def __aenter__(self) -> Agent:
        if self.record_dir is not None:
            self.recorder = self._open_recorder(self.record_dir)
        return self

    async def __aexit__(self, *exc: object) -> None:
        with contextlib.suppress(Exception):
            await self.pilot.safe_hold("agent exit")
        self.notifier.stopping("agent stopping")
        if self.recorder is not None:
            self._finish_monitors()
            self.recorder.costmap("end", **self.world.snapshot())
            self.recorder.event(
                self.clock.now(),
                "shield",
                changes=dict(self.shield.events),
                clearance_guard=self.guard_events,
            )
            self.recorder.event(self.clock.now(), "end", phase=self.phase)
            self.recorder.close()
        with contextlib.suppress(Exception):
            await self.vehicle.close()

    def _open_recorder(self, path: Path) -> Recorder:
        ids = sorted({s.rule_id for m in self.rules.modes.values() for s in (*m.specs, *m.soft)})
        cols = ["t_s", "mode", "phase", *STATE, *SIGNALS]
        if self.true_state is not None:
            cols += [f"true_{c}" for c in STATE]
        if self.truth is not None:
            cols += [f"true_{s}" for s in SIGNALS]
        cols += ["battery_percent", "setpoint_north_m_s", "setpoint_east_m_s", "setpoint_down_m_s"]
        for r in ids:
            cols += [f"rho_lo:{r}", f"rho_hi:{r}", f"status:{r}"]
        codes: dict[str, tuple[str, ...]] = {"mode": tuple(self.rules.modes), "phase": PHASES}
        codes.update({f"status:{r}": STATUS_CODES for r in ids})
        meta = {
            "rules_file": str(self.rules.path),
            "goal_ne_m": self.goal_ne_m,
            "vehicle_id": self.cfg.vehicle.vehicle_id,
            "rules": {
                name: {
                    s.rule_id: {"formula": s.formula_text, "kind": s.kind, "priority": s.priority}
                    for s in (*m.specs, *m.soft)
                }
                for name, m in self.rules.modes.items()
            },
            "started_unix_s": time.time(),
            "clock_t0_s": self.clock.now(),
            **self.meta,
        }
        self._rule_ids = ids
        self._cols = cols
        return Recorder(path, cols, codes, self.cfg.rates.monitor_dt_s, meta)

    def event(self, kind: str, **fields: Any) -> None:
        t = self.clock.now()
        log.info(kind.replace("_", " "), **{k: v for k, v in fields.items() if k != "path"})
        if self.recorder is not None:
            self.recorder.event(t, kind, **fields)
        if self.groundlink is not None:
            self.groundlink.publish_event({"t_s": t, "kind": kind, **fields})

    def set_phase(self, phase: str, reason: str) -> None:
        if phase == self.phase:
            return
        self.event("phase", from_phase=self.phase, to_phase=phase, reason=reason)
        self.phase = phase
        self.outcome.phase = phase
        self.notifier.status(f"{phase}: {reason}")

    # -- run -------------------------------------------------------------------------------
    async def run(self) -> Outcome:
        self.outcome.t_start_s = self.clock.now()
        mission: asyncio.Task[None] | None = None
        try:
            async with asyncio.TaskGroup() as tg:
                mission = tg.create_task(self._mission(), name="mission")
                background = [
                    ("perception", self._perception, True),
                    ("monitor", self._monitor, True),
                    ("battery", self._battery, True),
                    ("attitude", self._attitude, True),
                    ("heartbeat", self._heartbeat, True),
                ]
                if self.groundlink is not None:
                    background.append(("groundlink", self.groundlink.run, True))
                tasks = [
                    tg.create_task(self._supervised(name, fn), name=name)
                    for name, fn, _ in background
                ]
                await mission
                for t in tasks:
                    t.cancel()
        except* (VehicleError, PlanningError, RuntimeError, ValueError) as eg:
            err = eg.exceptions[0]
            self.outcome.reason = f"{type(err).__name__}: {err}"
            self.set_phase("failed", self.outcome.reason)
            log.error("mission failed", error=self.outcome.reason)
            await self.pilot.safe_hold(self.outcome.reason)
        self.outcome.t_end_s = self.clock.now()
        return self.outcome

    async def _supervised(self, name: str, fn: Callable[[], Awaitable[None]]) -> None:
        """Restart a non-critical task with backoff when it fails (logged, recorded)."""
        backoff = self.opt.restart_backoff_s
        while True:
            try:
                await fn()
                return
            except asyncio.CancelledError:
                raise
            except Exception as e:
                n = self._crashes.get(name, 0)
                self._crashes[name] = n + 1
                delay = backoff[min(n, len(backoff) - 1)]
                self.event(
                    "task_failed", task=name, error=f"{type(e).__name__}: {e}", restart_s=delay
                )
                await self.clock.sleep(delay)

    # -- mission ---------------------------------------------------------------------------
    async def _mission(self) -> None:
        async with self.pilot:
            self.set_phase("health", "connected")
            await self.vehicle.wait_healthy(self.cfg.vehicle.health_timeout_s)
            self.notifier.ready("connected and healthy")
            while self.goal_ne_m is None:
                await self.clock.sleep(0.2)  # a goal may come from the ground link
            self.set_phase("takeoff", f"goal {self.goal_ne_m}")
            await self.pilot.start(self.cfg.vehicle.takeoff_altitude_m)
            self.monitoring = True
            self._start_monitors()
            await self._wait_for_camera(3.0)
            route = await self._plan("initial")
            await self._fly(route)
            self.monitoring = False
            self._finish_monitors()
            self.set_phase("land", "at goal" if self.outcome.goal_reached else self.outcome.reason)
            await self.pilot.land()
            t_end = self.clock.now() + 60.0
            while self.clock.now() < t_end:
                st = self.pilot.status
                if st is not None and st.landed_state == "ON_GROUND" and not st.armed:
                    break
                await self.clock.sleep(0.2)
            self.set_phase("landed", "disarmed on the ground")

    async def _fly(self, route: Route | None) -> None:
        """Fly routes until the goal is reached, the operator lands, or planning gives up."""
        t_end = self.clock.now() + self.opt.mission_timeout_s
        while route is not None:
            if self.clock.now() > t_end:
                self.outcome.reason = "mission timeout"
                return
            self.route = route
            self.set_phase("fly", "route screened")
            sw = self.outcome.mode_switches[-1] if self.outcome.mode_switches else None
            if sw is not None and sw["latency_s"] is None:
                now = self.clock.now()  # the new mode's plan starts flying now
                sw["latency_s"] = now - sw["t_s"]
                sw["since_crossing_s"] = now - sw["crossing_t_s"]
                self.event(
                    "mode_switched",
                    **{("trigger_t_s" if k == "t_s" else k): v for k, v in sw.items()},
                )
            done = await self.pilot.fly(route.trajectory, self.interrupt)
            est = self.pilot.estimate()
            if done:
                assert self.goal_ne_m is not None
                off = math.dist(est.pos_ned_m[:2], self.goal_ne_m)
                if off <= self.opt.arrive_m:
                    self.outcome.goal_reached = True
                    self.outcome.reason = "at goal"
                    return
                self.reasons.append(f"route ended {off:.1f} m from the goal")
            reason = "; ".join(dict.fromkeys(self.reasons)) or "interrupted"
            self.reasons.clear()
            self.interrupt.clear()
            moving = None if done else route
            if self.land_requested:
                self.outcome.reason = "operator: land"
                return
            if self.pending_switch is not None:
                to = self.pending_switch.to_mode
                moving = None
                await self._apply_switch(self.pending_switch)
                reason = f"mode switch to {to}"
            if self.hold_requested or not self.camera_ok:
                moving = None
                await self._hold_until_clear()
                if self.land_requested:
                    self.outcome.reason = "operator: land"
                    return
            route = await self._plan(reason, moving)

    async def _hold_until_clear(self) -> None:
        why = "operator hold" if self.hold_requested else "camera lost"
        self.set_phase("hold", why)
        while (self.hold_requested or not self.camera_ok) and not self.land_requested:
            await self.pilot.hover(0.2)
        self.interrupt.clear()
        self.reasons.clear()

    async def _wait_for_camera(self, timeout_s: float) -> None:
        t_end = self.clock.now() + timeout_s
        while self.world.frames == 0 and self.clock.now() < t_end:
            await self.pilot.hover(0.1)

    async def _plan(self, reason: str, moving: Route | None = None) -> Route | None:
        """Plan and screen a route; retry on failure (holding), then give up (None).

        With `moving`, the vehicle keeps flying that route while the new one is computed
        (a replan in flight: no stop), and the new route starts where and at the speed the
        vehicle will be; otherwise it holds position while planning."""
        self.set_phase("plan" if reason == "initial" else "replan", reason)
        t_give_up = self.clock.now() + self.opt.plan_retry_s
        period = 1.0 / self.cfg.rates.control_hz
        while True:
            est = self.pilot.estimate()
            n, e = est.pos_ned_m[0], est.pos_ned_m[1]
            vel = (est.vel_ned_m_s[0], est.vel_ned_m_s[1]) if moving else (0.0, 0.0)
            lead_s = self.opt.replan_lead_s if moving else 0.0
            start = (n + vel[0] * lead_s, e + vel[1] * lead_s)
            assert self.goal_ne_m is not None
            w0 = time.perf_counter()
            job = self._route_job(start, self.goal_ne_m, vel)
            try:
                if self.opt.offload:
                    fut = asyncio.get_running_loop().run_in_executor(None, job)
                    if moving is not None:
                        ready = asyncio.Event()
                        fut.add_done_callback(lambda _, ev=ready: ev.set())  # type: ignore[misc]
                        await self.pilot.fly(moving.trajectory, ready, t0=self.pilot.traj_t0)
                    while not fut.done():
                        await self.pilot.hover(period)
                    route = fut.result()
                else:
                    if moving is None:
                        await self.pilot.hover(period)
                    route = job()  # the loop blocks: PX4 keeps the last setpoint meanwhile
                    self.vehicle.feed_watchdog()
            except PlanningError as e:
                self.event("plan_failed", reason=reason, error=f"{type(e).__name__}: {e}")
                if self.clock.now() > t_give_up:
                    self.outcome.reason = f"no safe plan: {e}"
                    return None
                moving = None  # hold while retrying
                await self.pilot.hover(1.0 / self.cfg.rates.planning_hz)
                continue
            plan_ms = (time.perf_counter() - w0) * 1000
            self._signs_planned = len(
                HiddenSigns(self.world.view, self.deriver.served, 1.5).stop_signs
            )
            self._record_plan(route, reason, plan_ms)
            return route

    def _route_job(
        self,
        start: tuple[float, float],
        goal: tuple[float, float],
        vel: tuple[float, float] = (0.0, 0.0),
    ) -> Callable[[], Route]:
        mode = self.world.mode
        cm = self.world.cmap
        view = self.world.view
        served = list(self.deriver.served)
        limits = ShieldLimits(mode.speed_limit_kph)
        settings = RouteSettings(
            speed_m_s=limits.max_horizontal_m_s * 0.85,
            down_m=-self.cfg.vehicle.takeoff_altitude_m,
            dt_s=self.cfg.rates.monitor_dt_s,
            initial_vel_ne_m_s=vel,
        )
        origin = (cm.spec.origin_n_m, cm.spec.origin_e_m)

        screen = self.cfg.planning.screen

        def job() -> Route:
            return plan_route(
                cm.cost,
                cm.spec.resolution_m,
                origin,
                view,
                mode,
                start,
                goal,
                settings,
                served,
                screen=screen,
            )

        return job

    def _record_plan(self, route: Route, reason: str, plan_ms: float) -> None:
        res = route.screening
        self.event(
            "replan" if reason != "initial" else "plan",
            reason=reason,
            mode=self.mode_name,
            plan_ms=round(plan_ms, 1),
            candidates=len(res.candidates),
            rounds=res.rounds,
            escape=route.escape,
            length_m=float(np.linalg.norm(np.diff(route.path, axis=0), axis=1).sum()),
        )
        if self.recorder is not None:
            self.recorder.plan(
                self.clock.now(),
                reason,
                self.mode_name,
                [
                    {
                        "path": c.path,
                        "classification": c.classification,
                        "cost": c.cost,
                        "note": c.note,
                        "chosen": c is res.best,
                        "robustness": {r.rule_id: r.robustness for r in c.results},
                    }
                    for c in res.candidates
                ],
            )

    # -- modes -----------------------------------------------------------------------------
    def _request_switch(self, sw: ModeSwitch) -> None:
        self.event(
            "mode_trigger",
            from_mode=sw.from_mode,
            to_mode=sw.to_mode,
            reason=sw.reason,
            crossing_t_s=sw.crossing_t_s,
        )
        self.pending_switch = sw
        self.reasons.append(f"mode switch: {sw.reason}")
        self.interrupt.set()

    async def _apply_switch(self, sw: ModeSwitch) -> None:
        """The paper's procedure: hold, discard specs and cost map, rebuild both for the new
        mode from the same semantic grid, replan (the caller), resume.

        The new mode's rules apply from the moment they can be met: once the vehicle is
        below the new speed limit (it slows here) and outside the new, larger obstacle
        buffer (the new route starts by leaving it; until then the old rules are
        monitored)."""
        self.pending_switch = None
        self.set_phase("hold", f"mode switch to {sw.to_mode}")
        if self.recorder is not None:
            self.recorder.costmap(f"before_{sw.to_mode}", **self.world.snapshot())
        self.world.set_mode(sw.to_mode)
        self.deriver.view = self.world.view
        new = self.rules.modes[sw.to_mode]
        self.shield.set_limits(ShieldLimits(new.speed_limit_kph))
        t_end = self.clock.now() + 2.0
        while (
            self.pilot.estimate().speed_kph > 0.8 * new.speed_limit_kph and self.clock.now() < t_end
        ):
            await self.pilot.hover(1.0 / self.cfg.rates.control_hz)
        self._deferred_mode = sw.to_mode
        self._maybe_start_mode(self.world.view.dist_o_m(*self.pilot.estimate().pos_ned_m[:2]))
        self.outcome.mode_switches.append(
            {
                "t_s": sw.t_s,
                "from": sw.from_mode,
                "to": sw.to_mode,
                "reason": sw.reason,
                "crossing_t_s": sw.crossing_t_s,
                "latency_s": None,  # set when the new plan flies
            }
        )
        if self.groundlink is not None:
            self.groundlink.publish_mode(sw.to_mode, sw.reason)

    def _maybe_start_mode(self, dist_o_m: float) -> None:
        """Hand the monitors over to the deferred mode once its buffer is respected."""
        mode = self._deferred_mode
        margin = plan_margin_m(self.world.grid.resolution_m) / 2  # for the belief's error
        if mode is None or dist_o_m < self.rules.modes[mode].clearance_m + margin:
            return
        self._deferred_mode = None
        self._finish_monitors()
        self.mode_name = mode
        self._start_monitors()
        self.event("rules_active", mode=mode)

    # -- perception ------------------------------------------------------------------------
    async def _perception(self) -> None:
        if self.frames is None:
            return
        period = 1.0 / self.cfg.rates.perception_hz
        stale_s = self.cfg.camera.stale_after_s
        last_screen = -math.inf
        while True:
            got = await self.frames.next(period)
            now = self.clock.now()
            if self.fault_injector is not None:
                self.fault_injector("perception")
            if got is None:
                if self.camera_ok and now - self.last_frame_t > stale_s and self.monitoring:
                    self.camera_ok = False
                    self.event("camera_lost", age_s=now - self.last_frame_t)
                    self.reasons.append("camera lost")
                    self.interrupt.set()
                continue
            t_frame, image = got
            if not self.camera_ok:
                self.event("camera_back", gap_s=now - self.last_frame_t)
            self.camera_ok = True
            self.last_frame_t = now
            if not self.pilot.estimator.ready:
                continue
            est = self.pilot.estimator.predict_at(t_frame)
            if -est.pos_ned_m[2] < 1.0:
                continue  # on the ground: the camera sees the pad
            pose = Pose(*est.pos_ned_m, self.yaw_rad)
            labels = self.world.labels
            if self.opt.offload:
                probs = await asyncio.to_thread(self.segmenter.segment, image, labels)
            else:
                probs = self.segmenter.segment(image, labels)
            self.world.observe(probs, pose, t_frame)
            self.deriver.view = self.world.view
            if now - last_screen >= 1.0 / self.cfg.rates.planning_hz:
                last_screen = now
                self._rescreen()

    # -- telemetry side tasks --------------------------------------------------------------
    async def _battery(self) -> None:
        async for b in self.vehicle.batteries():
            if self.fault_injector is not None:
                self.fault_injector("battery")
            if not math.isfinite(b.remaining_percent):
                log.warning("battery sample rejected", value=b.remaining_percent)
                continue
            self._battery_pct = b.remaining_percent
            warning = any("low battery" in t.text.lower() for t in self.pilot.texts)
            if not self.monitoring or not self.cfg.modes.auto_switch:
                continue  # no switch on the ground, while landing, or when disabled
            sw = self.modes.battery(b.t_s, b.remaining_percent, warning)
            if sw is not None:
                self._request_switch(sw)

    async def _attitude(self) -> None:
        async for a in self.vehicle.attitudes():
            if math.isfinite(a.yaw_deg):
                self.yaw_rad = math.radians(a.yaw_deg)

    def apply_command(self, cmd: Any) -> None:
        """A validated, authorised command (`agent.groundlink.Command`)."""
        t = self.clock.now()
        self.event("command", cmd=cmd.cmd, id=cmd.id)
        if cmd.cmd == "switch_mode":
            try:
                sw = self.modes.request(t, cmd.mode, "ground link")
            except ValueError as e:
                self.event("command_rejected", cmd=cmd.cmd, error=str(e))
                return
            if sw is not None:
                self._request_switch(sw)
        elif cmd.cmd == "goal":
            self.goal_ne_m = (cmd.north_m, cmd.east_m)
            self.reasons.append(f"new goal {self.goal_ne_m}")
            self.interrupt.set()
        elif cmd.cmd == "hold":
            self.hold_requested = True
            self.reasons.append("operator hold")
            self.interrupt.set()
        elif cmd.cmd == "resume":
            self.hold_requested = False
        elif cmd.cmd == "land":
            self.land_requested = True
            self.reasons.append("operator land")
            self.interrupt.set()

    async def _heartbeat(self) -> None:
        """WATCHDOG=1 while the control loop is alive: on the ground every period, in
        offboard only while setpoints flow (a stalled control loop stops the pings and
        systemd restarts the service; PX4's offboard loss failsafe holds the vehicle)."""
        period = watchdog_period_s() or 1.0
        while True:
            await self.clock.sleep(period)
            fresh = self.clock.now() - self.pilot.last_control_t < 1.0
            if not self.pilot.commanding or fresh:
                self.notifier.watchdog()
