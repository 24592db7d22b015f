"""The pilot: flies trajectories through any `Vehicle` with the estimator, the shield and
the stale guards, and always leaves the vehicle holding.

Order as MAVSDK's examples: healthy -> arm -> take off -> initial zero setpoint -> offboard.
While flying, three tasks share one TaskGroup: the control loop (>= 20 Hz, absolute
schedule), the guard (holds if the control loop or the estimate goes stale), and PX4's
authority watch (if PX4 leaves offboard by itself, the pilot stops commanding at once and
reports why; it never re-arms or re-enters offboard on its own). A thread watchdog in the
vehicle adapter also catches a blocked event loop.
"""

from __future__ import annotations

import asyncio
import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .clock import Clock
from .control import Shield, StaleGuard, TrackerGains, hold_altitude, hold_position, track
from .estimation import Estimate, StateEstimator
from .link import StatusSample, StatusText, Vehicle, VehicleError, VelocitySetpoint
from .logs import get_logger
from .planning.trajectory import Trajectory

log = get_logger("pilot")


class PilotError(VehicleError):
    pass


class StaleHold(PilotError):
    """The pilot commanded hold because something went stale."""


class PX4TookControl(PilotError):
    """PX4 left offboard by itself (failsafe, offboard loss, operator)."""

    def __init__(self, mode: str, reason: str) -> None:
        self.mode = mode
        self.reason = reason
        super().__init__(f"PX4 switched to {mode}: {reason}")


@dataclass
class PilotConfig:
    rate_hz: float = 20.0
    guard: StaleGuard = field(default_factory=StaleGuard)
    gains: TrackerGains = field(default_factory=TrackerGains)
    arrive_tolerance_m: float = 0.6
    settle_timeout_s: float = 10.0
    watchdog_s: float = 0.5
    health_timeout_s: float = 60.0


class Pilot:
    """`async with Pilot(vehicle, clock, shield) as p: await p.start(5.0); await p.fly(traj)`"""

    def __init__(
        self, vehicle: Vehicle, clock: Clock, shield: Shield, config: PilotConfig | None = None
    ) -> None:
        self.vehicle = vehicle
        self.clock = clock
        self.shield = shield
        self.cfg = config or PilotConfig()
        self.estimator = StateEstimator()
        self.status: StatusSample | None = None
        self.texts: deque[StatusText] = deque(maxlen=20)
        self.intervals_s: deque[float] = deque(maxlen=100_000)
        self.commanding = False
        self.yaw_deg = 0.0
        self.hold_down_m = 0.0
        self.last_control_t = -math.inf
        self._took: PX4TookControl | None = None
        self.landing = False
        self.traj: Trajectory | None = None
        self.hold_ne_m: tuple[float, float] | None = None
        self.setpoint_guard: Callable[[Estimate, VelocitySetpoint], VelocitySetpoint] | None = None
        self.traj_t0 = 0.0
        self._interrupted = False
        self._tasks: list[asyncio.Task[Any]] = []

    # -- lifecycle -------------------------------------------------------------------------
    async def __aenter__(self) -> Pilot:
        self._tasks = [
            asyncio.create_task(self._ingest(), name="pilot-ingest"),
            asyncio.create_task(self._watch_status(), name="pilot-status"),
            asyncio.create_task(self._watch_texts(), name="pilot-texts"),
        ]
        return self

    async def __aexit__(self, *exc: object) -> None:
        try:
            await self.safe_hold("pilot exit")
        finally:
            for t in self._tasks:
                t.cancel()
            await asyncio.gather(*self._tasks, return_exceptions=True)

    async def safe_hold(self, reason: str) -> None:
        """Zero velocity then PX4 HOLD, unless PX4 has taken control itself. Never raises."""
        self.vehicle.stop_watchdog()
        was = self.commanding
        self.commanding = False
        if self._took is not None:
            log.warning("not commanding hold: PX4 has control", reason=self._took.reason)
            return
        st = self.status
        if self.landing:
            return  # PX4 is landing the vehicle
        if st is not None and (
            not st.armed
            or st.flight_mode in ("LAND", "RETURN_TO_LAUNCH")
            or (st.landed_state == "ON_GROUND" and not was)
        ):
            return  # disarmed, landing, or on the ground: nothing to hold
        try:
            if was:
                await self.vehicle.set_velocity(VelocitySetpoint.zero(self.yaw_deg))
            await self.vehicle.hold()
            log.info("holding", reason=reason)
        except (VehicleError, OSError) as e:
            log.error("hold failed", reason=reason, error=str(e))

    # -- background ------------------------------------------------------------------------
    async def _ingest(self) -> None:
        async for s in self.vehicle.states():
            u = self.estimator.update(s)
            if not u.accepted:
                log.warning("telemetry rejected", reason=u.reason)

    async def _watch_status(self) -> None:
        async for st in self.vehicle.statuses():
            prev, self.status = self.status, st
            if (
                self.commanding
                and prev is not None
                and prev.flight_mode == "OFFBOARD"
                and st.flight_mode != "OFFBOARD"
            ):
                reason = self.texts[-1].text if self.texts else "no status text"
                self._took = PX4TookControl(st.flight_mode, reason)
                self.commanding = False
                log.error(
                    "PX4 left offboard: the agent stops commanding",
                    mode=st.flight_mode,
                    reason=reason,
                )

    async def _watch_texts(self) -> None:
        async for t in self.vehicle.status_texts():
            self.texts.append(t)
            log.info("px4 status", severity=t.severity, text=t.text)

    # -- phases ----------------------------------------------------------------------------
    def estimate(self) -> Estimate:
        if not self.estimator.ready:
            raise StaleHold("no valid telemetry yet")
        return self.estimator.predict_at(self.clock.now())

    async def start(self, altitude_m: float) -> None:
        """Healthy, armed, at altitude, in offboard with a zero setpoint streaming."""
        await self.vehicle.wait_healthy(self.cfg.health_timeout_s)
        await self.vehicle.arm()
        await self.vehicle.takeoff(altitude_m)
        t_end = self.clock.now() + 30.0
        while True:
            await self.clock.sleep(0.1)
            if self.estimator.ready and self.estimate().pos_ned_m[2] < -(altitude_m - 0.3):
                break
            if self.clock.now() > t_end:
                raise PilotError(f"did not reach {altitude_m} m within 30 s")
        self.hold_down_m = -altitude_m
        self._took = None
        await self.vehicle.start_offboard(VelocitySetpoint.zero(self.yaw_deg))
        self.shield.last = VelocitySetpoint.zero(self.yaw_deg)
        self.commanding = True
        self.last_control_t = self.clock.now()
        self.vehicle.start_watchdog(self.cfg.watchdog_s)
        t_end = self.clock.now() + 3.0
        while self.status is None or self.status.flight_mode != "OFFBOARD":
            if self.clock.now() > t_end:
                raise PilotError("PX4 accepted offboard but does not report it")
            await self.hover(0.05)

    async def fly(
        self, traj: Trajectory, interrupt: asyncio.Event | None = None, t0: float | None = None
    ) -> bool:
        """Track `traj` from now (or on the time base `t0`, to carry on with a trajectory
        already being flown) until it ends and the vehicle is at its end (True), or until
        `interrupt` is set (False: the last setpoint sent is an altitude-holding stop)."""
        if not self.commanding:
            raise PilotError("not in offboard: call start() first")
        t0 = self.clock.now() if t0 is None else t0
        self.traj, self.traj_t0 = traj, t0
        self.hold_ne_m = None
        done = asyncio.Event()
        self._interrupted = False
        try:
            async with asyncio.TaskGroup() as tg:
                tg.create_task(self._control(traj, t0, done, interrupt), name="pilot-control")
                tg.create_task(self._guard(done), name="pilot-guard")
        except* VehicleError as eg:
            err = eg.exceptions[0]
            await self.safe_hold(str(err))
            raise err from None
        return not self._interrupted

    async def _control(
        self, traj: Trajectory, t0: float, done: asyncio.Event, interrupt: asyncio.Event | None
    ) -> None:
        period = 1.0 / self.cfg.rate_hz
        next_t = self.clock.now()
        settle_deadline = t0 + traj.duration_s + self.cfg.settle_timeout_s
        stop_at: tuple[float, float] | None = None
        while True:
            if self._took is not None:
                raise self._took
            now = self.clock.now()
            est = self.estimate()
            if interrupt is not None and interrupt.is_set():
                await self._send(hold_altitude(self.hold_down_m, est, self.cfg.gains, self.yaw_deg))
                self._interrupted = True
                done.set()
                return
            t_rel = now - t0
            if any(a <= t_rel < b for a, b in traj.stops):
                # a full stop (stop sign): once at rest, hold where the vehicle came to rest
                # instead of pulling it back to the exact stop point (that pull-back is
                # motion, and "stopped" means no motion)
                if stop_at is None and est.speed_m_s < 0.15:
                    stop_at = (est.pos_ned_m[0], est.pos_ned_m[1])
            else:
                stop_at = None
            if stop_at is not None:
                sp = hold_position(*stop_at, traj.down_m, est, self.cfg.gains, self.yaw_deg)
            else:
                sp = track(traj, t_rel, est, self.cfg.gains, self.yaw_deg)
            await self._send(sp)
            if t_rel >= traj.duration_s:
                off = float(np.linalg.norm(traj.end_ne_m - np.array(est.pos_ned_m[:2])))
                if off <= self.cfg.arrive_tolerance_m and est.speed_m_s < 0.3:
                    done.set()
                    return
                if now > settle_deadline:
                    raise PilotError(f"did not settle at the trajectory end ({off:.2f} m off)")
            next_t += period
            await self.clock.sleep(max(0.0, next_t - self.clock.now()))

    async def _guard(self, done: asyncio.Event) -> None:
        while not done.is_set():
            await self.clock.sleep(0.05)
            if self._took is not None:
                raise self._took
            now = self.clock.now()
            reason = self.cfg.guard.check(now, self.last_control_t, self.estimator.t_s)
            if reason is not None:
                raise StaleHold(reason)

    async def _send(self, sp: VelocitySetpoint) -> None:
        """Guard, shield, send, feed the watchdog, and record the interval since the last
        send. `setpoint_guard` (set by the runtime: the clearance guard on its map) sees the
        setpoint before the shield."""
        if self.estimator.ready:
            est = self.estimate()
            if self.commanding:
                self.shield.govern(est.speed_m_s, 1.0 / self.cfg.rate_hz)
            if self.setpoint_guard is not None:
                sp = self.setpoint_guard(est, sp)
        sp, notes = self.shield.apply(sp, 1.0 / self.cfg.rate_hz)
        for n in notes:
            log.debug("shield", change=n)
        await self.vehicle.set_velocity(sp)
        self.vehicle.feed_watchdog()
        self.yaw_deg = sp.yaw_deg
        sent = self.clock.now()
        if math.isfinite(self.last_control_t) and self.commanding:
            self.intervals_s.append(sent - self.last_control_t)
        self.last_control_t = sent

    async def hover(self, seconds: float) -> None:
        """Hold position in offboard: the point where the vehicle was when the hold began
        (kept across consecutive hover calls until the next `fly`), altitude held."""
        period = 1.0 / self.cfg.rate_hz
        t_end = self.clock.now() + seconds
        next_t = self.clock.now()
        while self.clock.now() < t_end:
            if self._took is not None:
                raise self._took
            est = self.estimate()
            if self.hold_ne_m is None:
                # the point the vehicle stops at from its current speed (no overshoot back)
                v = np.array(est.vel_ned_m_s[:2])
                stop = v * float(np.linalg.norm(v)) / (2 * self.shield.limits.max_accel_m_s2)
                self.hold_ne_m = (est.pos_ned_m[0] + stop[0], est.pos_ned_m[1] + stop[1])
            n, e = self.hold_ne_m
            await self._send(
                hold_position(n, e, self.hold_down_m, est, self.cfg.gains, self.yaw_deg)
            )
            next_t += period
            await self.clock.sleep(max(0.0, next_t - self.clock.now()))

    async def land(self) -> None:
        """Hand over to PX4's LAND; from then on the pilot commands nothing."""
        self.vehicle.stop_watchdog()
        self.commanding = False
        await self.vehicle.land()
        self.landing = True
