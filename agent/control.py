"""Trajectory tracking -> velocity setpoints, the safety shield, and the stale guard. Pure.

The tracker adds position-error feedback to the trajectory's feed-forward velocity and closes
the loop on altitude (velocity-only offboard with zero vertical speed drifts on PX4). Every
setpoint then passes the shield: finite values only, horizontal speed strictly under the
active mode's limit with a margin, bounded vertical speed and acceleration.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .estimation import Estimate
from .link import VelocitySetpoint
from .planning.trajectory import ERROR_STEP_M, Departure, Trajectory, missed_offsets

KPH = 1 / 3.6


@dataclass(frozen=True)
class TrackerGains:
    kp_pos_per_s: float = 0.8
    kp_alt_per_s: float = 1.0
    max_correction_m_s: float = 0.6
    # at a stop (the reference at rest) the vehicle stops where it is once this close: the
    # proportional correction's creep (0.8 x error) stays above 0.2 km/h until the error is
    # under 7 cm, and the stop-sign rule's "stopped within 5 s" was missed that way
    stop_deadband_m: float = 0.3
    # feed-forward lead: the reference velocity is taken this far ahead, the time constant of
    # the vehicle's velocity response, so that the vehicle (a first-order lag) is at the
    # reference's speed when the reference is. Without it the vehicle braked late into a
    # stop, ran ahead of its reference, the position feedback commanded it backwards and it
    # rebounded at up to 0.18 km/h (0.2 km/h is `stopped`): rule 4.2 broken by hundredths
    lead_s: float = 0.0
    # velocity damping in a hold: the command also opposes the estimated velocity, so a gust
    # the disturbance compensation has not yet caught moves the vehicle less (for a vehicle
    # whose velocity loop leaves the wind: the agent sets it with the disturbance observer).
    # 1, not more: with 2 the hold loop oscillated once telemetry came 0.09 s late (an
    # offline sweep against sitl.dynamics in the paper's gusts, not kept as a benchmark)
    kd_hold: float = 0.0


def track(
    traj: Trajectory, t_rel_s: float, est: Estimate, gains: TrackerGains, last_yaw_deg: float
) -> VelocitySetpoint:
    """Velocity setpoint to follow `traj` at `t_rel_s` from estimate `est`: the reference
    velocity `gains.lead_s` ahead plus feedback on the position error now, held under the
    reference's speed or the creep next to a stop sign (`Trajectory.creep`)."""
    ref_pos, ref_vel = traj.sample(t_rel_s)
    if gains.lead_s > 0:
        ref_vel = traj.sample(t_rel_s + gains.lead_s)[1]
    speed_ref = math.hypot(ref_vel[0], ref_vel[1])
    err = ref_pos - np.array(est.pos_ned_m[:2])
    corr = gains.kp_pos_per_s * err
    at_rest = speed_ref < 1e-3
    if at_rest and float(np.hypot(err[0], err[1])) < gains.stop_deadband_m:
        corr = np.zeros(2)
    norm = float(np.linalg.norm(corr))
    if norm > gains.max_correction_m_s:
        corr *= gains.max_correction_m_s / norm
    vn, ve = (ref_vel + corr).tolist()
    creep = traj.creep_m_s(t_rel_s)  # at a stop sign feedback may not speed the vehicle up
    if creep is not None:
        cap, speed = max(creep, speed_ref), math.hypot(vn, ve)
        if speed > cap:
            vn, ve = vn * cap / speed, ve * cap / speed
    vd = gains.kp_alt_per_s * (traj.down_m - est.pos_ned_m[2])
    yaw = math.degrees(math.atan2(ref_vel[1], ref_vel[0])) if speed_ref > 0.1 else last_yaw_deg
    return VelocitySetpoint(vn, ve, vd, yaw)


class DepartureGuard:
    """The departure from a pause next to a stop sign, guarded on where the vehicle is
    rather than where its reference is (PX4's rules only: `Departure`). Rule 4.2 starts its
    pause at the first sample the truth is within the ring under `stopped`; a truth that
    missed the ring during the pause (the mapped sign or the estimate off) may first reach
    it on the way out, and must then stay stopped for the pause. So, for each true sign
    position the vehicle missed at its stop, the command stays under the creep for `hold_s`
    from the first moment the vehicle is inside that position's ring (and for `hold_s`
    from the pause's end). A real-PX4 flight paused 1.08 m from the true sign, crept past
    it to 0.86 m after its planned creep had ended, sped up and broke R4.2; a replan in the
    departure (a route without the served sign's stop) flew off at once. The guard outlives
    the route it started on."""

    def __init__(self, dep: Departure, stop_ne_m: tuple[float, float], now_s: float) -> None:
        self.dep = dep
        self.offsets = missed_offsets(
            np.asarray(dep.sign_ne_m), np.asarray(stop_ne_m), dep.ring_m, dep.error_m
        )
        self.ring_m = dep.ring_m + ERROR_STEP_M  # the grid's spacing, on the safe side
        self.until_s = now_s + dep.hold_s  # the truth may have reached the ring at the end
        self.events = 0

    def limit(self, now_s: float, est: Estimate, sp: VelocitySetpoint) -> VelocitySetpoint:
        """`sp` with its horizontal speed under the creep while guarded."""
        if len(self.offsets):
            n, e = est.pos_ned_m[0], est.pos_ned_m[1]
            inside = np.hypot(self.offsets[:, 0] - n, self.offsets[:, 1] - e) <= self.ring_m
            if inside.any():  # first entries: each true position's pause starts now
                self.until_s = now_s + self.dep.hold_s
                self.offsets = self.offsets[~inside]
        if now_s > self.until_s:
            return sp
        cap, speed = self.dep.speed_m_s, math.hypot(sp.north_m_s, sp.east_m_s)
        if speed <= cap:
            return sp
        self.events += 1
        k = cap / speed
        return VelocitySetpoint(sp.north_m_s * k, sp.east_m_s * k, sp.down_m_s, sp.yaw_deg)

    def done(self, now_s: float) -> bool:
        """Over: the hold has passed and every true position's ring has been reached (one
        left unreached keeps the guard: a later route back past the sign would reach it)."""
        return now_s > self.until_s and not len(self.offsets)


def hold_altitude(
    down_m: float, est: Estimate, gains: TrackerGains, yaw_deg: float
) -> VelocitySetpoint:
    """Zero horizontal velocity, altitude held: the setpoint while waiting for a plan."""
    return VelocitySetpoint(0.0, 0.0, gains.kp_alt_per_s * (down_m - est.pos_ned_m[2]), yaw_deg)


def hold_position(
    north_m: float,
    east_m: float,
    down_m: float,
    est: Estimate,
    gains: TrackerGains,
    yaw_deg: float,
) -> VelocitySetpoint:
    """Hold a point: position feedback so a long hold does not drift with the wind."""
    corr = gains.kp_pos_per_s * np.array([north_m - est.pos_ned_m[0], east_m - est.pos_ned_m[1]])
    corr -= gains.kd_hold * np.array(est.vel_ned_m_s[:2])
    norm = float(np.linalg.norm(corr))
    if norm > gains.max_correction_m_s:
        corr *= gains.max_correction_m_s / norm
    vd = gains.kp_alt_per_s * (down_m - est.pos_ned_m[2])
    return VelocitySetpoint(float(corr[0]), float(corr[1]), vd, yaw_deg)


@dataclass(frozen=True)
class ShieldLimits:
    speed_limit_kph: float
    margin: float = 0.1  # keep horizontal speed under (1 - margin) * limit
    max_vertical_m_s: float = 1.0
    max_accel_m_s2: float = 1.5

    @property
    def max_horizontal_m_s(self) -> float:
        return self.speed_limit_kph * KPH * (1.0 - self.margin)

    @staticmethod
    def for_vehicle(speed_limit_kph: float, speed_error_fraction: float = 0.0) -> ShieldLimits:
        """Limits that keep the *true* speed under 0.9 x the limit when the vehicle may fly
        up to `speed_error_fraction` faster than its estimate says."""
        return ShieldLimits(speed_limit_kph, margin=1.0 - 0.9 / (1.0 + speed_error_fraction))


@dataclass
class Shield:
    """Every setpoint passes here before the vehicle; `events` counts what was changed."""

    limits: ShieldLimits
    last: VelocitySetpoint = field(default_factory=VelocitySetpoint.zero)
    events: dict[str, int] = field(default_factory=dict)
    trim_m_s: float = 0.0  # speed governor: how far the cap is lowered (>= 0)
    governor_gain_per_s: float = 8.0
    governor_target: float = 0.9  # of the cap: the ground speed the governor holds to
    settling: bool = False  # braking to a new, lower cap: the governor waits

    def govern(self, ground_speed_m_s: float, dt_s: float) -> None:
        """Speed governor with integral action: when the measured ground speed exceeds the
        cap (wind, gusts the velocity loop does not reject), lower the cap on commands
        until it does not; recover when it is below. Never raises the cap."""
        if not math.isfinite(ground_speed_m_s):
            return
        cap = self.limits.max_horizontal_m_s
        if self.settling:
            # just after a stricter limit: the vehicle is braking from the old speed, which
            # is no disturbance to compensate; integrating it wound the trim up to the whole
            # cap, the commands collapsed to zero and the rebound overshot the new limit
            if ground_speed_m_s > cap:
                return
            self.settling = False
        excess = ground_speed_m_s - self.governor_target * cap
        self.trim_m_s = min(cap, max(0.0, self.trim_m_s + self.governor_gain_per_s * dt_s * excess))

    def _note(self, what: str) -> None:
        self.events[what] = self.events.get(what, 0) + 1

    def apply(
        self,
        sp: VelocitySetpoint,
        dt_s: float,
        disturbance_ne_m_s: tuple[float, float] = (0.0, 0.0),
    ) -> tuple[VelocitySetpoint, list[str]]:
        """The setpoint made safe, and what was changed (empty when it passed untouched).

        `sp` is the wanted velocity over the ground. With an estimated disturbance d (wind,
        gusts: `DisturbanceObserver`), the vehicle is commanded `sp - d`, so that it moves at
        about `sp` over the ground; the cap applies to both the wanted ground speed and the
        command. (Without this a tailwind added d to the capped command: the true speed
        passed 3 km/h in low battery with 2.3 km/h commanded, and a zero-speed stop drifted
        at 0.7 km/h, never `stopped`.)"""
        notes: list[str] = []
        values = (sp.north_m_s, sp.east_m_s, sp.down_m_s, sp.yaw_deg)
        if not all(math.isfinite(v) for v in values):
            self._note("non_finite")
            notes.append(f"non-finite setpoint {values} replaced by zero velocity")
            sp = VelocitySetpoint.zero(self.last.yaw_deg)
        vn, ve, vd = sp.north_m_s, sp.east_m_s, sp.down_m_s
        h = math.hypot(vn, ve)
        cap = self.limits.max_horizontal_m_s - self.trim_m_s
        if h > cap:
            self._note("speed")
            notes.append(f"horizontal speed {h:.2f} m/s clamped to {cap:.2f}")
            vn, ve = vn * cap / h, ve * cap / h
        dn, de = disturbance_ne_m_s
        if dn or de:
            vn, ve = vn - dn, ve - de
            h = math.hypot(vn, ve)
            if h > cap:  # into the wind: the command stays under the cap too
                vn, ve = vn * cap / h, ve * cap / h
        vmax = self.limits.max_vertical_m_s
        if abs(vd) > vmax:
            self._note("vertical")
            notes.append(f"vertical speed {vd:.2f} m/s clamped to {vmax:.2f}")
            vd = math.copysign(vmax, vd)
        step = max(dt_s, 1e-3)
        dv = (vn - self.last.north_m_s, ve - self.last.east_m_s, vd - self.last.down_m_s)
        mag = math.sqrt(sum(x * x for x in dv))
        if mag > self.limits.max_accel_m_s2 * step:
            self._note("accel")
            notes.append(f"acceleration {mag / step:.2f} m/s^2 limited")
            k = self.limits.max_accel_m_s2 * step / mag
            vn = self.last.north_m_s + dv[0] * k
            ve = self.last.east_m_s + dv[1] * k
            vd = self.last.down_m_s + dv[2] * k
        out = VelocitySetpoint(vn, ve, vd, sp.yaw_deg)
        self.last = out
        return out, notes

    def set_limits(self, limits: ShieldLimits) -> None:
        """A stricter mode applies at once (the acceleration limit still shapes the change);
        the governor restarts once the vehicle is under the new cap."""
        self.limits = limits
        self.trim_m_s = 0.0
        self.settling = True


@dataclass
class DisturbanceObserver:
    """Estimates the horizontal velocity disturbance the vehicle's own velocity loop does not
    reject (wind, gusts): the estimated ground velocity minus a model of the vehicle's
    response to the commands sent (first order, `response_tau_s`, PX4's velocity loop),
    low-passed over `filter_tau_s`. What it returns is that estimate led by its rate over the
    loop's delay (response + filter): a command cancels the disturbance one response time
    later, and a 6 s gust moved 0.13 m/s in that time (a "stop" then drifted over 0.2 km/h).
    The rate is low-passed over `rate_tau_s`: over 0.1 s the lead was the derivative of a
    noisy estimate and a hover setpoint swung by up to 1 km/h between samples. Over 0.5 s
    (200-seed campaign): R4.2's worst robustness -0.061 -> -0.040 km/h, mean 0.039 ->
    0.042, but as many flights break it (6 -> 7, docs/eval/paper-raycast-200-seeds.md).
    Bounded by `max_m_s`; restarts from zero after a gap in commands."""

    response_tau_s: float = 0.35
    filter_tau_s: float = 0.1
    rate_tau_s: float = 0.5  # low-pass of the disturbance's rate (the lead)
    max_m_s: float = 1.0
    gap_s: float = 0.5
    model_ne_m_s: tuple[float, float] = (0.0, 0.0)
    estimate_ne_m_s: tuple[float, float] = (0.0, 0.0)
    rate_ne_m_s2: tuple[float, float] = (0.0, 0.0)
    last_t_s: float = -math.inf

    def update(
        self, t_s: float, ground_ne_m_s: tuple[float, float], sent_ne_m_s: tuple[float, float]
    ) -> tuple[float, float]:
        """Feed the estimated ground velocity now and the command sent last; the disturbance
        to compensate."""
        dt = t_s - self.last_t_s
        gn, ge = ground_ne_m_s
        if not (math.isfinite(gn) and math.isfinite(ge)) or dt <= 0:
            return self._led()
        self.last_t_s = t_s
        if not dt <= self.gap_s:
            self.model_ne_m_s = (gn, ge)
            self.estimate_ne_m_s = self.rate_ne_m_s2 = (0.0, 0.0)
            return self._led()
        a = min(1.0, dt / self.response_tau_s)
        mn, me = self.model_ne_m_s
        mn, me = mn + (sent_ne_m_s[0] - mn) * a, me + (sent_ne_m_s[1] - me) * a
        self.model_ne_m_s = (mn, me)
        b = min(1.0, dt / self.filter_tau_s)
        dn0, de0 = self.estimate_ne_m_s
        dn, de = dn0 + (gn - mn - dn0) * b, de0 + (ge - me - de0) * b
        self.estimate_ne_m_s = (dn, de)
        rn, re = self.rate_ne_m_s2
        b = min(1.0, dt / self.rate_tau_s)
        self.rate_ne_m_s2 = (rn + ((dn - dn0) / dt - rn) * b, re + ((de - de0) / dt - re) * b)
        return self._led()

    def _led(self) -> tuple[float, float]:
        lead = self.response_tau_s + self.filter_tau_s
        dn = self.estimate_ne_m_s[0] + lead * self.rate_ne_m_s2[0]
        de = self.estimate_ne_m_s[1] + lead * self.rate_ne_m_s2[1]
        norm = math.hypot(dn, de)
        if norm > self.max_m_s:
            dn, de = dn * self.max_m_s / norm, de * self.max_m_s / norm
        return dn, de


def clearance_guard(
    sp: VelocitySetpoint,
    dist_m: float,
    grad_ne: tuple[float, float],
    clearance_m: float,
    margin_m: float = 0.15,
) -> tuple[VelocitySetpoint, bool]:
    """Remove the part of the horizontal velocity that closes on the nearest obstacle once
    the vehicle is within `clearance_m + margin_m` of it (`grad_ne`: the gradient of the
    distance field, pointing away from the obstacle). Motion along or away from it is kept,
    so the vehicle can still leave. Returns the setpoint and whether it was changed."""
    if not math.isfinite(dist_m) or dist_m >= clearance_m + margin_m:
        return sp, False
    gn, ge = grad_ne
    norm = math.hypot(gn, ge)
    if norm < 1e-9:
        return sp, False
    gn, ge = gn / norm, ge / norm
    closing = -(sp.north_m_s * gn + sp.east_m_s * ge)  # speed towards the obstacle
    if closing <= 0:
        return sp, False
    return (
        VelocitySetpoint(
            sp.north_m_s + closing * gn, sp.east_m_s + closing * ge, sp.down_m_s, sp.yaw_deg
        ),
        True,
    )


@dataclass(frozen=True)
class StaleGuard:
    """The age beyond which the state estimate is stale: no setpoint is computed or sent on
    it (MAVSDK would otherwise resend the last one for ever: MAVSDK-Python issues #374 and
    #741), and the mission puts PX4 in HOLD. A stalled control loop is caught by the vehicle
    adapter's thread watchdog (`PilotConfig.watchdog_s`)."""

    estimate_s: float = 0.5

    def stale(self, age_s: float) -> bool:
        return age_s > self.estimate_s
