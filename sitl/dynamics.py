"""Multirotor point mass under PX4's velocity controller, in one of two models:

- `lag` (the original): a first-order velocity response with an acceleration limit, a fixed
  vertical drift in velocity-only control and a permanent leak of 0.15 x the wind.
- `px4` (fitted to PX4 SITL SIH, issue 14 item 4; docs/BENCHMARKS.md "Simulated vehicle
  against PX4"): PX4's PI velocity loop (MulticopterPositionControl: acceleration =
  Kp e + Ki integral e) closed on PX4's *estimate* of the velocity, a thrust response lag,
  linear drag on the air-relative velocity (SIH's SIH_KDV), and the estimate's error as a
  Gauss-Markov velocity bias: the vehicle flies the setpoint minus that bias, which is why
  PX4's truth wanders from what PX4 reports. Wind is a force through the drag, which the
  integrator rejects (no permanent leak); the vertical drift is the vertical bias's mean.

Gusts are a velocity disturbance in `lag` and an air-velocity oscillation in `px4`.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass, field

Vec3 = list[float]


@dataclass
class DynamicsParams:
    model: str = "lag"  # lag | px4
    tau_s: float = 0.35  # lag: velocity response time constant
    max_accel_m_s2: float = 3.0
    max_speed_m_s: float = 12.0
    vertical_drift_m_s: float = -0.08  # lag, NED: negative is up
    gust_m_s: float = 0.0  # gust amplitude
    gust_period_s: float = 6.0
    wind_north_m_s: float = 0.0
    wind_east_m_s: float = 0.0
    # px4: the velocity loop (PX4 defaults MPC_XY_VEL_P_ACC 1.8, _I_ACC 0.4, MPC_Z_VEL_P_ACC
    # 4, _I_ACC 2), SIH's drag per unit mass and the thrust response (sitl/vehicle_fit.py)
    kp_xy: float = 1.8
    ki_xy: float = 0.4
    kp_z: float = 4.0
    ki_z: float = 2.0
    drag_per_s: float = 1.0
    thrust_tau_s: float = 0.1
    # px4: PX4's velocity estimate error (EKF2 on SIH), Gauss-Markov per axis
    bias_xy_m_s: float = 0.0
    bias_z_m_s: float = 0.0
    bias_tau_s: float = 5.0
    bias_z_tau_s: float = 3.0
    climb_drift_m_s: float = 0.0  # px4: the true height's steady drift at a zero setpoint


@dataclass
class State:
    pos_ned_m: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])
    vel_ned_m_s: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])
    yaw_rad: float = 0.0
    disturbance_ned_m_s: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # px4 model: the velocity loop's integrator and applied acceleration, and the velocity
    # the estimate reads above the truth
    integral_ned_m_s: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])
    accel_ned_m_s2: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])
    vel_bias_ned_m_s: Vec3 = field(default_factory=lambda: [0.0, 0.0, 0.0])

    @property
    def ground_vel_ned_m_s(self) -> Vec3:
        """What the vehicle really moves at over the ground: the controlled velocity plus
        the wind's disturbance (in the px4 model the velocity is already over the ground)."""
        return [v + d for v, d in zip(self.vel_ned_m_s, self.disturbance_ned_m_s, strict=True)]

    @property
    def estimated_vel_ned_m_s(self) -> Vec3:
        """The velocity PX4's estimator reports (and its controller closes on)."""
        return [v + b for v, b in zip(self.ground_vel_ned_m_s, self.vel_bias_ned_m_s,
                                      strict=True)]  # fmt: skip


def _gust(p: DynamicsParams, t_s: float) -> float:
    return p.gust_m_s * math.sin(2 * math.pi * t_s / p.gust_period_s) if p.gust_m_s else 0.0


def step(
    s: State,
    p: DynamicsParams,
    cmd_vel_ned: Vec3,
    t_s: float,
    dt_s: float,
    on_ground: bool,
    drift: bool,
    rng: random.Random | None = None,
) -> None:
    """Advance the state by dt towards the commanded velocity."""
    if on_ground:
        s.vel_ned_m_s = [0.0, 0.0, 0.0]
        s.disturbance_ned_m_s = [0.0, 0.0, 0.0]
        s.integral_ned_m_s = [0.0, 0.0, 0.0]
        s.accel_ned_m_s2 = [0.0, 0.0, 0.0]
        s.vel_bias_ned_m_s = [0.0, 0.0, 0.0]  # at rest the estimator knows it stands still
        s.pos_ned_m[2] = 0.0
        return
    if p.model == "px4":
        _step_px4(s, p, cmd_vel_ned, t_s, dt_s, rng)
    else:
        _step_lag(s, p, cmd_vel_ned, t_s, dt_s, drift)
    if s.pos_ned_m[2] > 0.0:  # the ground
        s.pos_ned_m[2] = 0.0
        s.vel_ned_m_s[2] = min(0.0, s.vel_ned_m_s[2])


def _step_lag(s: State, p: DynamicsParams, cmd: Vec3, t_s: float, dt_s: float, drift: bool) -> None:
    target = list(cmd)
    if drift:
        target[2] += p.vertical_drift_m_s
    gust = _gust(p, t_s)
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


def _step_px4(
    s: State, p: DynamicsParams, cmd: Vec3, t_s: float, dt_s: float, rng: random.Random | None
) -> None:
    if rng is not None:  # Gauss-Markov: stationary std as given, about its mean
        means = (0.0, 0.0, -p.climb_drift_m_s)  # the estimate reads the climb as level
        for i, (std, tau) in enumerate(((p.bias_xy_m_s, p.bias_tau_s),
                                        (p.bias_xy_m_s, p.bias_tau_s),
                                        (p.bias_z_m_s, p.bias_z_tau_s))):  # fmt: skip
            if std > 0 and tau > 0:
                a = math.exp(-dt_s / tau)
                b = s.vel_bias_ned_m_s[i] - means[i]
                noise = math.sqrt(1 - a * a) * std * rng.gauss(0, 1)
                s.vel_bias_ned_m_s[i] = means[i] + a * b + noise
    gust = _gust(p, t_s)
    air = [p.wind_north_m_s + gust, p.wind_east_m_s + 0.5 * gust, 0.0]
    s.disturbance_ned_m_s = [0.0, 0.0, 0.0]  # the wind acts through the drag
    est = [s.vel_ned_m_s[i] + s.vel_bias_ned_m_s[i] for i in range(3)]
    want = [0.0, 0.0, 0.0]
    for i in range(3):
        kp, ki = (p.kp_z, p.ki_z) if i == 2 else (p.kp_xy, p.ki_xy)
        e = cmd[i] - est[i]
        want[i] = kp * e + ki * s.integral_ned_m_s[i]
        s.integral_ned_m_s[i] += e * dt_s
    horiz = math.hypot(want[0], want[1])
    if horiz > p.max_accel_m_s2:  # the tilt limit
        want[0], want[1] = want[0] * p.max_accel_m_s2 / horiz, want[1] * p.max_accel_m_s2 / horiz
    k = min(1.0, dt_s / p.thrust_tau_s) if p.thrust_tau_s > 0 else 1.0
    for i in range(3):
        s.accel_ned_m_s2[i] += k * (want[i] - s.accel_ned_m_s2[i])
        drag = p.drag_per_s * (s.vel_ned_m_s[i] - air[i])
        s.vel_ned_m_s[i] += (s.accel_ned_m_s2[i] - drag) * dt_s
        s.pos_ned_m[i] += s.vel_ned_m_s[i] * dt_s
