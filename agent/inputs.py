"""The agent's input tasks: each turns one source into mission events (`Agent.post`) and
does nothing else. Perception (frames -> segmenter -> world model off the loop -> PerceptionOk
/ PerceptionFailed, CameraLost / CameraBack; re-screening -> RouteBlocked), the monitor
(signals -> online STL monitors -> the record row; RuleViolated / RulePredicted), the battery
(mode manager -> ModeSwitchRequested; energy -> EnergyShort), attitude, the ticker and the
systemd heartbeat.
"""

from __future__ import annotations

import asyncio
import math
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from . import mission as M
from .estimation import camera_down_m
from .link import RangeSample
from .logs import get_logger
from .mapping.camera_model import Pose
from .mission import energy
from .modes import NORMAL
from .sdnotify import watchdog_period_s

if TYPE_CHECKING:
    from .runtime import Agent

log = get_logger("inputs")
LAND_SPEED_M_S = 0.7  # PX4's MPC_LAND_SPEED default


class Inputs:
    """The input tasks of one agent (`Agent.run` starts them, supervised)."""

    def __init__(self, agent: Agent) -> None:
        self.a = agent
        self._battery: deque[tuple[float, float]] = deque(maxlen=300)
        self._energy_posted = False
        self._energy_waiting: str | None = None
        self.battery_pct = math.nan
        self.yaw_rad = 0.0
        self.range: RangeSample | None = None  # the last distance sensor reading
        self._ranged = False  # the last frame was projected from the distance sensor

    def _monitor_step(self) -> None:
        self.a.flight.battery_pct = self.battery_pct
        self.a.flight.monitor_step(self.a.state)
        if self.a.groundlink is not None:
            est = self.a.pilot.estimate()
            n, e, d = est.pos_ned_m
            mons = self.a.flight.monitors
            verdicts = {rid: m.verdict for rid, m in mons.record.items()} if mons else {}
            self.a.groundlink.publish_state(
                {
                    "t_s": est.t_s,
                    "mode": self.a.flight.mode_name,
                    "phase": self.a.phase,
                    "north_m": n,
                    "east_m": e,
                    "down_m": d,
                    "speed_kph": est.speed_kph,
                },
                {
                    rid: {"lower": v.lower, "upper": v.upper, "status": v.status}
                    for rid, v in verdicts.items()
                },
            )

    async def rescreen(self) -> None:
        """Runtime assurance on the map as it grows: the rest of the route, re-screened on
        snapshots, off the loop; a reason is a `RouteBlocked` for the route still flown."""
        job = self.a.flight.rescreen_job(self.a.state)
        if job is None:
            return
        route = self.a.flight.route
        why = await self._in_world(job)
        if why is not None and self.a.flight.route is route:
            self.a.post(M.RouteBlocked(why))

    # -- input tasks -----------------------------------------------------------------------
    def _airborne(self) -> bool:
        return self.a.state.phase == "flight"

    async def perception(self) -> None:
        if self.a.frames is None:
            return
        period = 1.0 / self.a.cfg.rates.perception_hz
        stale_s = self.a.cfg.camera.stale_after_s
        last_screen = -math.inf
        lost = False
        last_fused = self.a.clock.now()
        while True:
            got = await self.a.frames.next(period, self._airborne)
            now = self.a.clock.now()
            if not self._airborne():
                last_fused = now  # on the ground or landing: the camera is not needed
                continue
            if got is not None:
                ok = await self._fuse(*got)
                if ok:
                    if lost:
                        lost = False
                        self.a.post(M.CameraBack(now - last_fused))
                    last_fused = self.a.clock.now()
                    if now - last_screen >= 1.0 / self.a.cfg.rates.planning_hz:
                        last_screen = now
                        await self.rescreen()
            if not lost and now - last_fused > stale_s:
                lost = True
                self.a.post(M.CameraLost(now - last_fused))

    async def _fuse(self, t_frame: float, image: np.ndarray) -> bool:
        """Segment and fuse one frame; False when skipped. Failures are events, not crashes
        (K of them in a row is perception lost); only a fused frame counts as seen."""
        if self.a.fault_injector is not None:
            self.a.fault_injector("perception")
        if not self.a.pilot.estimator.ready:
            return False
        est = self.a.pilot.estimator.predict_at(t_frame)
        if -est.pos_ned_m[2] < 1.0:
            return False  # on the ground: the camera sees the pad
        n, e, d = est.pos_ned_m
        down, ranged = camera_down_m(d, self.range, t_frame)
        if ranged != self._ranged:
            self._ranged = ranged
            src = "rangefinder" if ranged else "estimate"
            self.a.flight.publish("camera_height", source=src, down_m=round(down, 2))
        pose = Pose(n, e, down, self.yaw_rad)
        labels = self.a.world.labels
        try:
            if self.a.opt.offload:
                probs = await asyncio.to_thread(self.a.segmenter.segment, image, labels)
                await self._in_world(self.a.world.observe, probs, pose, t_frame)
            else:
                probs = self.a.segmenter.segment(image, labels)
                self.a.world.observe(probs, pose, t_frame)
        except (ValueError, RuntimeError, OSError, MemoryError) as e:
            self.a.post(M.PerceptionFailed(f"{type(e).__name__}: {e}"))
            return False
        self.a.flight.deriver.view = self.a.world.view
        self.a.post(M.PerceptionOk())
        return True

    async def _in_world(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Run on the world thread (one thread: updates and snapshots never interleave)."""
        if self.a.world_pool is None:
            return fn(*args)
        return await asyncio.get_running_loop().run_in_executor(self.a.world_pool, fn, *args)

    async def monitor(self) -> None:
        dt = self.a.cfg.rates.monitor_dt_s
        next_t = self.a.clock.now()
        while True:
            next_t += dt
            await self.a.clock.sleep(max(0.0, next_t - self.a.clock.now()))
            if self.a.fault_injector is not None:
                self.a.fault_injector("monitor")
            if self.a.state.phase in ("flight", "land", "px4") and self.a.pilot.estimator.ready:
                self._monitor_step()

    async def battery(self) -> None:
        async for b in self.a.vehicle.batteries():
            if self.a.fault_injector is not None:
                self.a.fault_injector("battery")
            if not math.isfinite(b.remaining_percent):
                log.warning("battery sample rejected", value=b.remaining_percent)
                continue
            self.battery_pct = b.remaining_percent
            self.a.flight.battery_pct = b.remaining_percent
            self._battery.append((b.t_s, b.remaining_percent))
            if not self._airborne() or not self.a.cfg.modes.auto_switch:
                continue  # no switch on the ground, while landing, or when disabled
            # PX4's warning: the charge state it reports (a companion computer's way), or
            # its STATUSTEXT where the link also carries a ground station's
            warning = b.px4_warning or any(_px4_low_battery(t.text) for t in self.a.pilot.texts)
            sw = self.a.modes.battery(b.t_s, b.remaining_percent, warning)
            if sw is not None:
                self.a._trigger(sw)
            self._check_energy(b.remaining_percent)

    def _check_energy(self, percent: float) -> None:
        """In low battery: land before PX4's critical-battery failsafe would have to."""
        if self._energy_posted or self.a.state.mode == NORMAL or self.a.state.goal_ne_m is None:
            return
        r = self.a.cfg.recovery
        rate = energy.drain_percent_per_s(list(self._battery)[-150:])
        have = energy.seconds_left(percent, rate, r.critical_battery_percent) - r.energy_reserve_s
        est = self.a.pilot.estimate()
        left = None
        if self.a.state.route is not None and self.a.pilot.traj is not None:
            left = self.a.pilot.traj.duration_s - (self.a.clock.now() - self.a.pilot.traj_t0)
        speed = self.a.rules.modes[self.a.state.mode].speed_limit_kph / 3.6 * 0.8
        dist = math.dist(est.pos_ned_m[:2], self.a.state.goal_ne_m)
        descent_s = self.a.cfg.vehicle.takeoff_altitude_m / LAND_SPEED_M_S  # PX4 LAND at the goal
        need = energy.seconds_to_goal(left, dist, speed) + descent_s
        pause_left = self.a.flight.pause_left_s(self.a.state.mode)
        problem = energy.landing_spot_problem(self.a.flight.signals, pause_left)
        if energy.land_now(need, have, problem, descent_s):
            self._energy_posted = True
            self.a.post(M.EnergyShort(need, have))
        elif need > have and problem != self._energy_waiting:
            self.a.flight.publish(
                "energy_wait", reason=problem, need_s=round(need, 1), have_s=round(have, 1)
            )
            self._energy_waiting = problem

    async def attitude(self) -> None:
        async for a in self.a.vehicle.attitudes():
            if math.isfinite(a.yaw_deg):
                self.yaw_rad = math.radians(a.yaw_deg)

    async def rangefinder(self) -> None:
        async for r in self.a.vehicle.ranges():
            self.range = r

    async def ticker(self) -> None:
        while True:
            await self.a.clock.sleep(0.1)
            if self.a.events.qsize() < 16:
                self.a.post(M.Tick())

    async def heartbeat(self) -> None:
        """WATCHDOG=1 while the control loop is alive: on the ground every period, in
        offboard only while setpoints flow (a stalled control loop stops the pings and
        systemd restarts the service; PX4's offboard loss failsafe holds the vehicle)."""
        period = watchdog_period_s() or 1.0
        while True:
            await self.a.clock.sleep(period)
            fresh = self.a.clock.now() - self.a.pilot.last_control_t < 1.0
            if not self.a.pilot.commanding or fresh:
                self.a.notifier.watchdog()


def _px4_low_battery(text: str) -> bool:
    """PX4 commander's battery warnings ("Low battery level! ...", "Critical battery level!
    ...", "Emergency battery level! ..."): the phrase "battery level", not any text that
    names a battery (e.g. "Preflight: battery unhealthy" is no low-battery warning)."""
    return "battery level" in text.lower()
