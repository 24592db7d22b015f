"""The pilot: one control loop that flies what it is told (a trajectory, a hover point, or
nothing) through the estimator, the stale-estimate guard, the clearance guard and the
shield, and always leaves the vehicle holding.

Order as MAVSDK's examples: healthy -> arm -> take off -> initial zero setpoint -> offboard.
The control loop (>= 20 Hz, absolute schedule) runs for the pilot's whole life; every
setpoint, whatever the command (track, hover, hold point), passes the stale-estimate guard
first: with a state older than `guard.estimate_s` nothing is sent, the watchdog is not fed,
and `on_stale` is told (the mission then puts PX4 in HOLD: never dead reckoning). PX4 leaving
offboard by itself is reported through `on_px4_took`; the pilot never re-arms or re-enters
offboard on its own. A thread watchdog in the vehicle adapter catches a blocked event loop.

`fly()` and `hover()` are the blocking forms for scripts and tests (`safenav fly-square`);
the agent uses `follow()`, `hover_here()`, `px4_hold()` and `resume_offboard()`.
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
from .control import (
    DepartureGuard,
    DisturbanceObserver,
    Shield,
    StaleGuard,
    TrackerGains,
    hold_position,
    track,
)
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
    # at a stop the vehicle is at rest (the pause counts, the hold with its damping starts)
    # under this estimated speed. 0.05 m/s (under rule 4.2's `stopped`) left the braking's
    # last 0.1 m/s undamped: the reference at rest within the tracker's deadband commands
    # nothing, and after a mode switch mid-braking the vehicle crept at 0.2 km/h for 0.8 s
    # (campaign seed 62); the pause margin covers counting from 0.15 m/s
    rest_m_s: float = 0.15
    settle_timeout_s: float = 10.0
    watchdog_s: float = 0.5
    health_timeout_s: float = 60.0
    # the vehicle's velocity response (`DisturbanceObserver`); 0 turns compensation off
    response_tau_s: float = 0.35
    # the measurement noise the state estimator assumes (`vehicle.telemetry_*_std`)
    position_std_m: float = 0.1
    velocity_std_m_s: float = 0.1


@dataclass(frozen=True)
class _Track:
    traj: Trajectory
    t0: float


@dataclass(frozen=True)
class _HoverAt:
    north_m: float
    east_m: float


class Pilot:
    """`async with Pilot(vehicle, clock, shield) as p: await p.start(5.0); await p.fly(traj)`"""

    def __init__(
        self, vehicle: Vehicle, clock: Clock, shield: Shield, config: PilotConfig | None = None
    ) -> None:
        self.vehicle = vehicle
        self.clock = clock
        self.shield = shield
        self.cfg = config or PilotConfig()
        self.disturbance: DisturbanceObserver | None = (
            DisturbanceObserver(response_tau_s=self.cfg.response_tau_s)
            if self.cfg.response_tau_s > 0
            else None
        )
        self.estimator = StateEstimator(
            pos_std_m=self.cfg.position_std_m, vel_std_m_s=self.cfg.velocity_std_m_s
        )
        self.status: StatusSample | None = None
        self.texts: deque[StatusText] = deque(maxlen=20)
        self.intervals_s: deque[float] = deque(maxlen=100_000)
        self.commanding = False
        self.yaw_deg = 0.0
        self.hold_down_m = 0.0
        self.last_control_t = -math.inf
        self.landing = False
        self.engaged = False  # the agent armed the vehicle or took it over (offboard)
        self.traj: Trajectory | None = None
        self.traj_t0 = 0.0
        self.setpoint_guard: Callable[[Estimate, VelocitySetpoint], VelocitySetpoint] | None = None
        # the agent's hooks (None: the blocking forms raise into their caller instead)
        self.on_stale: Callable[[float], None] | None = None
        self.on_watchdog: Callable[[str], None] | None = None  # the watchdog held PX4
        self.on_paused: Callable[[tuple[float, float]], None] | None = None  # at a sign
        self.watchdog_holds = 0
        self.on_fresh: Callable[[], None] | None = None
        self.on_route_end: Callable[[float], None] | None = None  # distance off the end
        self.on_px4_took: Callable[[str, str], None] | None = None
        self.on_landed: Callable[[str], None] | None = None  # what PX4 reported
        self.stale_skips = 0  # control periods with no setpoint sent: state stale
        self.settled = False  # the last trajectory ended within the arrival tolerance
        self._command: _Track | _HoverAt | None = None
        self._stop_at: tuple[float, float] | None = None
        # the departures from stop-sign pauses being guarded, and the signs already guarded
        # (once each: a route planned in the pause finishes it and is not guarded twice)
        self.departures: list[DepartureGuard] = []
        self._departed: list[tuple[float, float]] = []
        self.departure_guard_events = 0  # setpoints the departure guards slowed
        self._stale = False
        self._took: PX4TookControl | None = None
        self._failure: BaseException | None = None
        self._done = asyncio.Event()
        self._tasks: list[asyncio.Task[Any]] = []

    # -- lifecycle -------------------------------------------------------------------------
    async def __aenter__(self) -> Pilot:
        self._tasks = [
            asyncio.create_task(self._ingest(), name="pilot-ingest"),
            asyncio.create_task(self._watch_status(), name="pilot-status"),
            asyncio.create_task(self._watch_texts(), name="pilot-texts"),
            asyncio.create_task(self._control(), name="pilot-control"),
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
        self._command = None
        if not self.engaged:
            return  # the agent never took the vehicle: it commands nothing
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
        in_air = False
        async for st in self.vehicle.statuses():
            prev, self.status = self.status, st
            if st.armed and st.landed_state == "IN_AIR":
                in_air = True
            elif in_air and (not st.armed or st.landed_state == "ON_GROUND"):
                in_air = False  # only PX4's word counts as landed
                detail = "disarmed" if not st.armed else "landed (still armed)"
                if self.on_landed is not None:
                    self.on_landed(detail)
            if (
                self.commanding
                and prev is not None
                and prev.flight_mode == "OFFBOARD"
                and st.flight_mode != "OFFBOARD"
            ):
                tripped = getattr(self.vehicle, "watchdog_tripped", None)
                if tripped is not None and st.flight_mode == "HOLD":
                    self._watchdog_held(tripped)
                    continue
                reason = self.texts[-1].text if self.texts else "no status text"
                self._took = PX4TookControl(st.flight_mode, reason)
                self.commanding = False
                self._command = None
                self.vehicle.stop_watchdog()
                log.error("PX4 left offboard: the agent stops commanding", mode=st.flight_mode)
                if self.on_px4_took is not None:
                    self.on_px4_took(st.flight_mode, reason)
                self._fail(self._took)

    def _watchdog_held(self, why: str) -> None:
        """The adapter's watchdog put PX4 in HOLD (the loop stalled, no setpoint for its
        timeout): the agent's own hold, not PX4 taking control. Handled as a stale state:
        PX4 holds until the state is fresh again, then the mission resumes offboard. A
        fresh-checkout flight that compiled kernels aloft stalled 5.8 s, and the agent read
        its own watchdog's HOLD as PX4 taking control and stopped there for good."""
        stalled_s = self.clock.now() - self.last_control_t
        self.commanding = False
        self._command = None
        self.vehicle.stop_watchdog()
        self.watchdog_holds += 1
        log.error("the watchdog held the vehicle: the control loop stalled", reason=why)
        if self.on_watchdog is not None:
            self.on_watchdog(why)
        if self.on_stale is None:  # the blocking forms: `fly` and `hover` raise it
            self._fail(StaleHold(f"watchdog held the vehicle: {why}"))
        self._on_stale(stalled_s)

    async def _watch_texts(self) -> None:
        async for t in self.vehicle.status_texts():
            self.texts.append(t)
            log.info("px4 status", severity=t.severity, text=t.text)

    # -- the control loop ------------------------------------------------------------------
    def estimate(self) -> Estimate:
        if not self.estimator.ready:
            raise StaleHold("no valid telemetry yet")
        return self.estimator.predict_at(self.clock.now())

    def estimate_age_s(self) -> float:
        return self.clock.now() - self.estimator.t_s if self.estimator.ready else math.inf

    async def _control(self) -> None:
        period = 1.0 / self.cfg.rate_hz
        next_t = self.clock.now()
        while True:
            next_t = max(next_t + period, self.clock.now())
            await self.clock.sleep(max(0.0, next_t - self.clock.now()))
            age = self.estimate_age_s()
            if self.estimator.ready and self.cfg.guard.stale(age):
                self._on_stale(age)  # watched whether commanding or not (PX4 may hold)
                continue
            if self._stale:
                self._stale = False
                log.info("state estimate fresh again")
                if self.on_fresh is not None:
                    self.on_fresh()
            if not self.commanding or self._command is None:
                continue
            try:
                await self._command_step(self._command, self.estimate())
            except VehicleError as e:
                self._fail(e)

    def _on_stale(self, age_s: float) -> None:
        """No setpoint on a stale state: not sent, the watchdog not fed."""
        if self.commanding:
            self.stale_skips += 1
        if self._stale:
            return
        self._stale = True
        log.warning("state estimate stale: no setpoint sent", age_s=round(age_s, 2))
        if self.on_stale is not None:
            self.on_stale(age_s)
        elif self.commanding:
            self._fail(StaleHold(f"state estimate stale for {age_s:.2f} s"))

    async def _command_step(self, cmd: _Track | _HoverAt, est: Estimate) -> None:
        if isinstance(cmd, _HoverAt):
            sp = hold_position(
                cmd.north_m, cmd.east_m, self.hold_down_m, est, self.cfg.gains, self.yaw_deg
            )
            await self._send(self._guard_departures(self.clock.now(), est, sp), est)
            return
        now = self.clock.now()
        traj, t_rel = cmd.traj, now - cmd.t0
        stop = next(((a, b) for a, b in traj.stops if a <= t_rel < b), None)
        if stop is not None:
            # a full stop (stop sign): once at rest, hold where the vehicle came to rest
            # instead of pulling it back to the exact stop point (that pull-back is motion)
            if self._stop_at is None and est.speed_m_s < self.cfg.rest_m_s:
                self._stop_at = (est.pos_ned_m[0], est.pos_ned_m[1])
                # the pause counts from rest: a vehicle that came to rest late (a longer
                # braking than planned) still pauses the stop's whole length (rule 4.2 is
                # judged from arrival, not from when the trajectory planned it)
                late = t_rel - stop[0]
                if late > 0:
                    cmd = _Track(traj, cmd.t0 + late)
                    self._command, self.traj_t0 = cmd, cmd.t0
                    t_rel = now - cmd.t0
        else:
            self._stop_at = None
        if self._stop_at is not None:
            n, e = self._stop_at
            sp = hold_position(n, e, traj.down_m, est, self.cfg.gains, self.yaw_deg)
        else:
            sp = track(traj, t_rel, est, self.cfg.gains, self.yaw_deg)
        for dep in traj.departures:  # a pause next to a sign is over: guard the way out
            if t_rel >= dep.t_s and all(math.dist(dep.sign_ne_m, d) > 1.5 for d in self._departed):
                self._departed.append(dep.sign_ne_m)
                stop_ne_m = (est.pos_ned_m[0], est.pos_ned_m[1])
                self.departures.append(DepartureGuard(dep, stop_ne_m, now))
                if self.on_paused is not None:
                    self.on_paused(dep.sign_ne_m)
        await self._send(self._guard_departures(now, est, sp), est)
        if t_rel >= traj.duration_s:
            off = float(np.linalg.norm(traj.end_ne_m - np.array(est.pos_ned_m[:2])))
            settled = off <= self.cfg.arrive_tolerance_m and est.speed_m_s < 0.3
            if settled or now > cmd.t0 + traj.duration_s + self.cfg.settle_timeout_s:
                self._route_end(off)

    def _guard_departures(
        self, now: float, est: Estimate, sp: VelocitySetpoint
    ) -> VelocitySetpoint:
        """`sp` under every departure guard in force; the guards that are over are dropped."""
        for g in self.departures:
            before = g.events
            sp = g.limit(now, est, sp)
            self.departure_guard_events += g.events - before
        self.departures = [g for g in self.departures if not g.done(now)]
        return sp

    def _route_end(self, off_m: float) -> None:
        """The trajectory is flown (settled at its end, or its settle time is up): hover
        where the vehicle is and tell whoever waits."""
        self.settled = off_m <= self.cfg.arrive_tolerance_m
        est = self.estimate()
        self._command = _HoverAt(est.pos_ned_m[0], est.pos_ned_m[1])
        self.traj = None
        if self.on_route_end is not None:
            self.on_route_end(off_m)
        self._done.set()

    async def _send(self, sp: VelocitySetpoint, est: Estimate) -> None:
        """Clearance guard, shield (with the estimated disturbance), send, feed the watchdog,
        record the interval."""
        self.shield.govern(est.speed_m_s, 1.0 / self.cfg.rate_hz)
        if self.setpoint_guard is not None:
            sp = self.setpoint_guard(est, sp)
        dist = (0.0, 0.0)
        if self.disturbance is not None:
            last = self.shield.last
            ground = (est.vel_ned_m_s[0], est.vel_ned_m_s[1])
            dist = self.disturbance.update(
                self.clock.now(), ground, (last.north_m_s, last.east_m_s)
            )
        sp, notes = self.shield.apply(sp, 1.0 / self.cfg.rate_hz, dist)
        for n in notes:
            log.debug("shield", change=n)
        await self.vehicle.set_velocity(sp)
        self.vehicle.feed_watchdog()
        self.yaw_deg = sp.yaw_deg
        sent = self.clock.now()
        if math.isfinite(self.last_control_t):
            self.intervals_s.append(sent - self.last_control_t)
        self.last_control_t = sent

    # -- commands --------------------------------------------------------------------------
    def follow(self, traj: Trajectory, t0: float | None = None) -> None:
        """Track `traj` from now (or on the time base `t0`) until it ends (`on_route_end`)."""
        t0 = self.clock.now() if t0 is None else t0
        self.traj, self.traj_t0 = traj, t0
        self._done.clear()
        self._stop_at = None
        self._command = _Track(traj, t0)

    def release(self) -> None:
        """Stay in offboard but send nothing: the caller streams its own setpoints (tests,
        manual scripts); PX4's offboard-loss failsafe applies if it stops."""
        self.traj = None
        self._command = None

    def hover_here(self) -> None:
        """Hold the point the vehicle stops at from its current speed, altitude held."""
        self.traj = None
        if not self.estimator.ready:
            self._command = None
            return
        est = self.estimate()
        v = np.array(est.vel_ned_m_s[:2])
        stop = v * float(np.linalg.norm(v)) / (2 * self.shield.limits.max_accel_m_s2)
        self._command = _HoverAt(est.pos_ned_m[0] + stop[0], est.pos_ned_m[1] + stop[1])

    async def start(self, altitude_m: float) -> None:
        """Healthy, armed, at altitude, in offboard with a zero setpoint streaming."""
        await self.vehicle.wait_healthy(self.cfg.health_timeout_s)
        # the climb is judged from where the estimate puts the ground: PX4's barometric
        # altitude drifts on the ground (its local down read +0.45 m there on PX4 SITL, and
        # PX4 climbs 5 m above that, to -4.6 m, which a check against -4.7 m never saw)
        ground_d = self.estimate().pos_ned_m[2] if self.estimator.ready else 0.0
        self.engaged = True
        await self.vehicle.arm()
        await self.vehicle.takeoff(altitude_m)
        t_end = self.clock.now() + 30.0
        while True:
            await self.clock.sleep(0.1)
            climbed = ground_d - self.estimate().pos_ned_m[2] if self.estimator.ready else 0.0
            if climbed > altitude_m - 0.3:
                break
            if self.clock.now() > t_end:
                raise PilotError(f"did not reach {altitude_m} m within 30 s")
        self.hold_down_m = -altitude_m
        await self._enter_offboard()

    async def take_over(self) -> None:
        """Enter offboard holding where the (airborne) vehicle is now, at its altitude."""
        await self.vehicle.wait_healthy(self.cfg.health_timeout_s)
        self.hold_down_m = self.estimate().pos_ned_m[2]
        await self._enter_offboard()

    async def resume_offboard(self) -> None:
        """Back to offboard after a PX4 hold (the state is fresh again)."""
        await self._enter_offboard()

    async def _enter_offboard(self) -> None:
        self.engaged = True
        self._took = None
        self._failure = None
        await self.vehicle.start_offboard(VelocitySetpoint.zero(self.yaw_deg))
        self.shield.last = VelocitySetpoint.zero(self.yaw_deg)
        self.hover_here()
        self.commanding = True
        self.last_control_t = self.clock.now()
        self.vehicle.start_watchdog(self.cfg.watchdog_s)
        t_end = self.clock.now() + 3.0
        while self.status is None or self.status.flight_mode != "OFFBOARD":
            if self.clock.now() > t_end:
                raise PilotError("PX4 accepted offboard but does not report it")
            await self.clock.sleep(0.05)

    async def px4_hold(self, reason: str) -> None:
        """Stop commanding and let PX4 hold on its own estimator."""
        await self.safe_hold(reason)

    async def land(self) -> None:
        """Hand over to PX4's LAND; from then on the pilot commands nothing."""
        self.vehicle.stop_watchdog()
        self.commanding = False
        self._command = None
        await self.vehicle.land()
        self.landing = True

    # -- blocking forms --------------------------------------------------------------------
    def _fail(self, err: BaseException) -> None:
        self._failure = err
        self._done.set()

    def _raise_failure(self) -> None:
        if self._took is not None:
            raise self._took
        if self._failure is not None:
            raise self._failure

    async def fly(self, traj: Trajectory) -> bool:
        """Track `traj` to its end: True when the vehicle settled there, False when the
        settle time ran out first; a stale state or PX4 taking control holds and raises."""
        if not self.commanding:
            raise PilotError("not in offboard: call start() first")
        self._failure = None
        self.follow(traj)
        await self._done.wait()
        if self._failure is not None:
            await self.safe_hold(str(self._failure))
        self._raise_failure()
        return self.settled

    async def hover(self, seconds: float) -> None:
        """Hold position in offboard for `seconds` (raises like `fly`)."""
        if not self.commanding:
            self._raise_failure()
            raise PilotError("not in offboard: call start() first")
        if not isinstance(self._command, _HoverAt):
            self.hover_here()
        self._failure = None
        self._done.clear()
        try:
            await asyncio.wait_for(self._done.wait(), seconds)
        except TimeoutError:
            return
        if self._failure is not None:
            await self.safe_hold(str(self._failure))
        self._raise_failure()
