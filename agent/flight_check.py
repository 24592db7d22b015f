"""`safenav vehicle check|square`: bring-up checks of the flight link against PX4 (SITL or
real) or the simulated vehicle, before the full agent flies."""

from __future__ import annotations

import asyncio

import numpy as np

from .clock import LoopClock
from .control import Shield, ShieldLimits
from .logs import get_logger
from .pilot import Pilot, PilotConfig
from .planning.trajectory import parameterise
from .process import tune_for_control
from .vehicle import MavsdkVehicle, route_mavsdk_logs

log = get_logger("flight-check")


async def check(url: str, timeout_s: float) -> dict[str, object]:
    """Connect, wait for health, report one telemetry snapshot. Does not arm."""
    route_mavsdk_logs()
    v = MavsdkVehicle(url, connect_timeout_s=timeout_s)
    await v.connect()
    try:
        await v.wait_healthy(timeout_s)
        async with asyncio.timeout(timeout_s):
            state = await anext(aiter(v.states()))
            battery = await anext(aiter(v.batteries()))
            status = await anext(aiter(v.statuses()))
        return {"url": url, "healthy": True, "state": state, "battery": battery, "status": status}
    finally:
        await v.close()


async def square(
    url: str, size_m: float, altitude_m: float, speed_limit_kph: float, timeout_s: float
) -> dict[str, object]:
    """Take off, fly a square of `size_m` under the speed shield, land."""
    tune_for_control()
    route_mavsdk_logs()
    v = MavsdkVehicle(url, connect_timeout_s=timeout_s)
    await v.connect()
    try:
        shield = Shield(ShieldLimits(speed_limit_kph))
        async with Pilot(v, LoopClock(), shield, PilotConfig(health_timeout_s=timeout_s)) as p:
            await p.start(altitude_m)
            start = np.array(p.estimate().pos_ned_m[:2])
            corners = start + size_m * np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0, 0]])
            speed = shield.limits.max_horizontal_m_s * 0.8
            traj = parameterise(corners, speed, 0.5, -altitude_m)
            await p.fly(traj)
            end = p.estimate()
            await p.land()
            iv = np.array(p.intervals_s) * 1000
        return {
            "url": url,
            "end_ned_m": end.pos_ned_m,
            "duration_s": traj.duration_s,
            "setpoint_interval_p99_ms": float(np.percentile(iv, 99)) if len(iv) else None,
            "shield": dict(shield.events),
        }
    finally:
        await v.close()
