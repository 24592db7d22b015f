"""The agent's asyncio shell around the pure mission (`agent.mission.step`).

Tasks only turn inputs into mission events on one bounded queue (`agent/inputs.py`); one
loop feeds `step` and executes the actions it returns (`agent/flight.py`). Tasks, named as in
the logs:
  mission     the loop: events -> `step` -> actions (safety-critical: if it fails, hold)
  control     the pilot's control loop: every setpoint through the stale-estimate guard
  perception  frame -> segmenter (worker thread) -> world model (world thread) -> events
              PerceptionOk/Failed, CameraLost/Back; re-screening of the route -> RouteBlocked
  monitor     every `monitor_dt_s`: signals -> online monitors -> record row; RuleViolated,
              RulePredicted
  battery     battery telemetry -> mode manager -> ModeSwitchRequested; energy -> EnergyShort
  status      PX4's status -> PX4TookControl, Landed (only what PX4 reports)
  ticker      Tick every 0.1 s (timeouts, deadlines, escalations live in the mission)
  groundlink  MQTT (optional): validated commands -> Command / ModeSwitchRequested
  heartbeat   systemd WATCHDOG=1 while the control loop is alive
Non-critical tasks are restarted with backoff; each failure is a `TaskFailed` event (the
mission escalates repeated restarts). Every exit path, SIGTERM and a crashed task included,
ends in `Pilot.safe_hold` unless PX4 has control or is landing.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Awaitable, Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from . import mission as M
from .clock import Clock, LoopClock
from .command_auth import CommandRejected
from .config import AgentConfig
from .flight import Flight, make_planner, open_recorder, snapshot_later
from .inputs import Inputs
from .link import Vehicle, VehicleError
from .logs import get_logger
from .mission.machine import MissionParams, MissionState, initial_state, phase_name
from .modes import NORMAL, ModeManager, ModePolicy, ModeSwitch
from .perception.segmenter import Segmenter
from .pilot import Pilot
from .planning.problem import PlanningError
from .record_sink import RecordSink
from .rules import RuleSet
from .sdnotify import Notifier
from .signals import MapView
from .warmup import warm_up
from .world_model import WorldModel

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
    "px4",
)
QUEUE_SIZE = 1024
STATUS_SETTLE_S = 1.5  # PX4 heartbeats (armed, mode) come at 1 Hz


class FrameFeed(Protocol):
    """Camera frames for the agent: the next image and its capture time on the agent's
    clock, or None when no frame came within `timeout_s` (a dropout). `wanted`, asked when
    the frame is there, says whether the agent will use it: a feed may skip the work of
    producing one that is not (the simulator's renderer; a real camera's frame is free)."""

    async def next(
        self, timeout_s: float, wanted: Callable[[], bool] = lambda: True
    ) -> tuple[float, np.ndarray] | None: ...


TrueState = Callable[[], tuple[float, float, float, float, float, float]]


@dataclass(frozen=True)
class RuntimeOptions:
    offload: bool = True  # model inference, world model, planning, records off the loop
    assurance_margin: float = 0.1  # an online upper bound below this is a predicted violation
    replan_lead_s: float = 0.15  # a carry-on replan starts this far ahead of the vehicle
    arrive_m: float = 1.0
    restart_backoff_s: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)
    resume_airborne: bool = False  # take over a vehicle already in the air (operator's flag)


@dataclass
class Outcome:
    goal_reached: bool = False
    phase: str = "connect"
    reason: str = ""
    ok: bool = False  # landed (PX4 says so) at the goal: the process may exit 0
    refused: bool = False  # the vehicle was armed or airborne: nothing was commanded
    t_start_s: float = 0.0
    t_end_s: float = 0.0
    mode_switches: list[dict[str, Any]] = field(default_factory=list)
    record_lost: dict[str, int] = field(default_factory=dict)
    setpoint_interval_ms: dict[str, float] = field(default_factory=dict)  # p50, p99, max, n


def mission_params(cfg: AgentConfig, mission_timeout_s: float = 900.0) -> MissionParams:
    r, p = cfg.recovery, cfg.planning
    return MissionParams(
        plan_deadline_s=p.deadline_s,
        plan_retry_s=p.retry_s,
        plan_retry_period_s=1.0 / cfg.rates.planning_hz,
        resume_after_s=r.resume_after_s,
        stale_land_after_s=r.stale_land_after_s,
        camera_hold_s=r.camera_hold_s,
        perception_fail_k=r.perception_fail_k,
        task_restarts_land=r.task_restarts_land,
        operator_hold_s=r.operator_hold_s,
        mission_timeout_s=mission_timeout_s,
        land_timeout_s=r.land_timeout_s,
    )


class Agent:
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
        self.opt = options or RuntimeOptions()
        self.clock = clock or LoopClock()
        self.frames = frames
        self.segmenter = segmenter
        self.notifier = notifier or Notifier(address="")
        self.groundlink = groundlink
        self.state: MissionState = initial_state(NORMAL, goal_ne_m, mission_params(cfg))
        m = cfg.modes
        self.modes = ModeManager(
            tuple(rules.modes),
            ModePolicy(m.low_battery_percent, m.dwell_s, m.hysteresis_percent, m.use_px4_warning),
        )
        self.outcome = Outcome()
        self.events: asyncio.Queue[M.Event] = asyncio.Queue(QUEUE_SIZE)
        self.fault_injector: Callable[[str], None] | None = None  # tests: raise inside a task
        self._crashes: dict[str, int] = {}
        self.cfg, self.rules, self.vehicle = cfg, rules, vehicle
        self.world_pool = ThreadPoolExecutor(1, "world") if self.opt.offload else None
        self.sink = RecordSink(None, False)  # replaced below once the columns are known
        self.flight = Flight(
            cfg, rules, vehicle, self.clock, self.opt, self.post, self.event, self.sink,
            truth, true_state,
        )  # fmt: skip
        # every kernel of the flight compiled (or loaded) now, not at the first frame aloft
        self.notifier.status("warming up: compiling or loading the kernels")
        self.warmup_s = warm_up(
            cfg, rules, segmenter, lambda w: make_planner(cfg.planning.planner, w)
        )
        self._open_record(record_dir, goal_ne_m, meta or {})
        self.inputs = Inputs(self)

    def _open_record(
        self, path: Path | None, goal: tuple[float, float] | None, meta: dict[str, Any]
    ) -> None:
        if path is None:
            return  # no record: the sink drops everything
        cols, codes = self.flight.columns()
        rules = self.rules
        header = {
            "rules_file": str(rules.path),
            "rules_sources": list(rules.sources),  # the file, then the files it extends
            "definitions": dict(rules.definitions),
            "goal_ne_m": goal,
            "vehicle_id": self.cfg.vehicle.vehicle_id,
            "rules": {
                name: {
                    s.rule_id: {"formula": s.formula_text, "kind": s.kind, "priority": s.priority}
                    for s in (*m.specs, *m.soft)
                }
                for name, m in rules.modes.items()
            },
            "clock_t0_s": self.clock.now(),
            **meta,
        }
        opener = open_recorder(path, cols, codes, self.cfg.rates.monitor_dt_s, header)
        self.sink = RecordSink(opener, threaded=self.opt.offload)
        self.flight.sink = self.sink

    def _close_record(self) -> None:
        f = self.flight
        f.finish_monitors()
        self.sink.costmap("end", snapshot_later(f.world))
        self.sink.event(
            self.clock.now(),
            "shield",
            changes=dict(f.shield.events),
            clearance_guard=f.guard.events,
            stale_skips=self.pilot.stale_skips,
            departure_guard=self.pilot.departure_guard_events,
        )
        self.sink.close(self.clock.now(), phase=self.phase)

    @property
    def pilot(self) -> Pilot:
        return self.flight.pilot

    @property
    def world(self) -> WorldModel:
        return self.flight.world

    # -- views for callers and tests -------------------------------------------------------
    @property
    def phase(self) -> str:
        return phase_name(self.state)

    @property
    def goal_ne_m(self) -> tuple[float, float] | None:
        return self.state.goal_ne_m

    def post(self, ev: M.Event) -> None:
        """Queue an event for the mission (from any task on the loop)."""
        try:
            self.events.put_nowait(ev)
        except asyncio.QueueFull:
            if isinstance(ev, M.Tick):
                return  # the next tick comes soon; never drop anything else
            raise RuntimeError(f"mission event queue full ({QUEUE_SIZE}): {ev!r}") from None

    def event(self, kind: str, **fields: Any) -> None:
        t = self.clock.now()
        log.info(kind.replace("_", " "), **{k: v for k, v in fields.items() if k != "path"})
        self.sink.event(t, kind, **fields)
        if self.groundlink is not None:
            self.groundlink.publish_event({"t_s": t, "kind": kind, **fields})

    # -- lifecycle -------------------------------------------------------------------------
    async def __aenter__(self) -> Agent:
        return self

    async def __aexit__(self, *exc: object) -> None:
        with contextlib.suppress(Exception):
            await self.pilot.safe_hold("agent exit")
        self.notifier.stopping("agent stopping")
        self._close_record()
        if self.world_pool is not None:
            self.world_pool.shutdown(wait=False, cancel_futures=True)
        with contextlib.suppress(Exception):
            await self.vehicle.close()

    async def run(self) -> Outcome:
        self.outcome.t_start_s = self.clock.now()
        try:
            async with self.pilot, asyncio.TaskGroup() as tg:
                mission = tg.create_task(self._mission(), name="mission")
                background: list[tuple[str, Callable[[], Awaitable[None]]]] = [
                    ("perception", self.inputs.perception),
                    ("monitor", self.inputs.monitor),
                    ("battery", self.inputs.battery),
                    ("attitude", self.inputs.attitude),
                    ("rangefinder", self.inputs.rangefinder),
                    ("heartbeat", self.inputs.heartbeat),
                    ("ticker", self.inputs.ticker),
                ]
                if self.groundlink is not None:
                    background.append(("groundlink", self.groundlink.run))
                tasks = [
                    tg.create_task(self._supervised(name, fn), name=name) for name, fn in background
                ]
                await mission
                for t in tasks:
                    t.cancel()
        except* (VehicleError, PlanningError, RuntimeError, ValueError) as eg:
            err = eg.exceptions[0]
            self.outcome.reason = f"{type(err).__name__}: {err}"
            self.outcome.phase = "failed"
            self.event(
                "phase", from_phase=self.phase, to_phase="failed", reason=self.outcome.reason
            )
            log.error("mission failed", error=self.outcome.reason)
            await self.pilot.safe_hold(self.outcome.reason)
        self.outcome.t_end_s = self.clock.now()
        self.outcome.record_lost = dict(self.sink.lost)
        iv = np.array(self.pilot.intervals_s) * 1000.0
        if len(iv):
            self.outcome.setpoint_interval_ms = {
                "p50": float(np.median(iv)),
                "p99": float(np.percentile(iv, 99)),
                "max": float(iv.max()),
                "n": float(len(iv)),
            }
        return self.outcome

    async def _supervised(self, name: str, fn: Callable[[], Awaitable[None]]) -> None:
        """Restart a non-critical task with backoff when it fails (a `TaskFailed` event)."""
        backoff = self.opt.restart_backoff_s
        while True:
            try:
                await fn()
                return
            except asyncio.CancelledError:
                raise
            except Exception as e:
                n = self._crashes.get(name, 0) + 1
                self._crashes[name] = n
                delay = backoff[min(n - 1, len(backoff) - 1)]
                error = f"{type(e).__name__}: {e}"
                self.event("task_failed", task=name, error=error, restart_s=delay)
                self.post(M.TaskFailed(name, n, error))
                if name == "perception":
                    self.post(M.PerceptionFailed(error))
                await self.clock.sleep(delay)

    # -- the mission loop ------------------------------------------------------------------
    async def _mission(self) -> None:
        self.notifier.status("health")
        await self.vehicle.wait_healthy(self.cfg.vehicle.health_timeout_s)
        self.notifier.ready("connected and healthy")
        st = await self._first_status()
        while self.state.goal_ne_m is None:
            await self.clock.sleep(0.2)  # a goal may come from the ground link
            while not self.events.empty():  # a goal command, meanwhile
                self._step(self.events.get_nowait())
        self.post(M.Preflight(st.armed, st.landed_state != "ON_GROUND", self.opt.resume_airborne))
        while True:
            ev = await self.events.get()
            if await self._step_and_act(ev):
                return

    async def _first_status(self) -> Any:
        """PX4's armed and landed state as of now: statuses arrive on change, so wait one
        heartbeat period (and a half) after health for the last word before deciding."""
        t_end = self.clock.now() + self.cfg.vehicle.health_timeout_s
        settle = self.clock.now() + STATUS_SETTLE_S
        while self.pilot.status is None or self.clock.now() < settle:
            if self.clock.now() > t_end:
                raise VehicleError("PX4 reports no status (armed, landed state)")
            await self.clock.sleep(0.05)
        return self.pilot.status

    def _step(self, ev: M.Event) -> list[M.Action]:
        before = phase_name(self.state)
        self.state, actions = M.step(self.state, ev, self.clock.now())
        after = phase_name(self.state)
        if after != before:
            reason = self.state.plan_reason
            if after in ("land", "landed", "failed", "px4"):
                reason = self.state.reason
            elif self.state.holds:
                reason = "; ".join(h.detail for h in self.state.holds)
            self.event("phase", from_phase=before, to_phase=after, reason=reason)
            self.outcome.phase = after
            self.notifier.status(f"{after}: {reason}")
        return actions

    async def _step_and_act(self, ev: M.Event) -> bool:
        """One event through the machine and its actions executed; True when finished."""
        for a in self._step(ev):
            if await self.execute(a):
                return True
        return False

    async def execute(self, a: M.Action) -> bool:
        """Carry out one action; True when the mission is finished."""
        if isinstance(a, M.Publish):
            self.event(a.kind, **a.fields)
            if a.kind == "refused":
                self.outcome.refused = True
            return False
        if isinstance(a, M.Finish):
            self.outcome.goal_reached = a.goal_reached
            self.outcome.reason = a.reason
            self.outcome.ok = a.ok
            self.outcome.phase = self.phase
            self.outcome.mode_switches = self.flight.mode_switches
            return True
        if isinstance(a, M.SwitchMode) and self.groundlink is not None:
            self.groundlink.publish_mode(a.to_mode, a.reason)
        await self.flight.execute(a, self.state)
        return False

    def _trigger(self, sw: ModeSwitch) -> None:
        self.event(
            "mode_trigger",
            from_mode=sw.from_mode,
            to_mode=sw.to_mode,
            reason=sw.reason,
            crossing_t_s=sw.crossing_t_s,
        )
        self.post(M.ModeSwitchRequested(sw.to_mode, sw.reason, sw.t_s, sw.crossing_t_s))

    def apply_command(self, cmd: Any) -> None:
        """An authenticated command (`agent.groundlink.Command`); raises `CommandRejected`
        (answered on `cmd/result`) for one it refuses."""
        t = self.clock.now()
        self.event("command", cmd=cmd.cmd, id=cmd.id)
        if cmd.cmd == "switch_mode":
            override = bool(cmd.override)
            try:
                sw = self.modes.request(
                    t, cmd.mode, "ground link", override, self.cfg.mqtt.allow_override
                )
            except ValueError as e:
                self.event("command_rejected", cmd=cmd.cmd, id=cmd.id, error=str(e))
                raise CommandRejected(str(e)) from None
            if sw is not None:
                if sw.override:
                    self.event("mode_override", id=cmd.id, **self.modes.battery_state())
                self._trigger(sw)
        elif cmd.cmd == "goal":
            self.post(M.Command("goal", (cmd.north_m, cmd.east_m)))
        elif cmd.cmd in ("hold", "resume", "land"):
            self.post(M.Command(cmd.cmd))
