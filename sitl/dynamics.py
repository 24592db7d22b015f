"""Multirotor point mass under PX4's velocity controller: first-order velocity response with
an acceleration limit, a small vertical drift in velocity-only control (as seen on PX4 SITL),
and wind gusts as a velocity disturbance."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

Vec3 = list[float]


@dataclass
class DynamicsParams:
    tau_s: float = 0.35  # velocity response time constant
    max_accel_m_s2: float = 3.0
    max_speed_m_s: float = 12.0
    vertical_drift_m_s: float = -0.08  # NED: negative is up (PX4 SITL drifted up)
    gust_m_s: float = 0.0  # gust amplitude
    gust_period_s: float = 6.0
    wind_north_m_s: float = 0.0
    wind_east_m_s: float = 0.0


@dataclass
class State:
    pos_ned_m: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])
    vel_ned_m_s: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])
    yaw_rad: float = 0.0
    disturbance_ned_m_s: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])

    @property
    def ground_vel_ned_m_s(self) -> Vec3:
        """What the vehicle really moves at over the ground (and what PX4's estimator,
        fed by GNSS, reports): the controlled velocity plus the wind's disturbance."""
        return [v + d for v, d in zip(self.vel_ned_m_s, self.disturbance_ned_m_s, strict=True)]


def step(
    s: State,
    p: DynamicsParams,
    cmd_vel_ned: Vec3,
    t_s: float,
    dt_s: float,
    on_ground: bool,
    drift: bool,
) -> None:
    """Advance the state by dt towards the commanded velocity."""
    if on_ground:
        s.vel_ned_m_s = [0.0, 0.0, 0.0]
        s.disturbance_ned_m_s = [0.0, 0.0, 0.0]
        s.pos_ned_m[2] = 0.0
        return
    target = list(cmd_vel_ned)
    if drift:
        target[2] += p.vertical_drift_m_s
    gust = p.gust_m_s * math.sin(2 * math.pi * t_s / p.gust_period_s) if p.gust_m_s else 0.0
    dist = [p.wind_north_m_s * 0.15 + gust, p.wind_east_m_s * 0.15 + 0.5 * gust, 0.0]
    s.disturbance_ned_m_s = dist
    acc = [(target[i] - s.vel_ned_m_s[i]) / p.tau_s for i in range(3)]
    norm = math.sqrt(sum(a * a for a in acc))
    if norm > p.max_accel_m_s2:
        acc = [a * p.max_accel_m_s2 / norm for a in acc]
    for i in range(3):
        s.vel_ned_m_s[i] += acc[i] * dt_s
    speed = math.sqrt(sum(v * v for v in s.vel_ned_m_s))
    if speed > p.max_speed_m_s:
        s.vel_ned_m_s = [v * p.max_speed_m_s / speed for v in s.vel_ned_m_s]
    for i in range(3):
        s.pos_ned_m[i] += (s.vel_ned_m_s[i] + dist[i]) * dt_s
    if s.pos_ned_m[2] > 0.0:  # the ground
        s.pos_ned_m[2] = 0.0
        s.vel_ned_m_s[2] = min(0.0, s.vel_ned_m_s[2])
