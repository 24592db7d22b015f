"""The simulated vehicle in the same process as MAVSDK over raw:// (fast tests)."""

from __future__ import annotations

import asyncio
import time

from agent.link import VelocitySetpoint
from agent.vehicle import MavsdkVehicle
from sitl.udp import RawVehicle


async def test_raw_link_connects_fast_and_flies():
    peers = []

    def peer(core):
        p = RawVehicle(core)
        peers.append(p)
        return p

    t0 = time.perf_counter()
    v = MavsdkVehicle("raw://", raw_peer=peer, connect_timeout_s=5)
    await v.connect()
    connect_s = time.perf_counter() - t0
    try:
        assert connect_s < 2.0
        await v.wait_healthy(10)
        att = await asyncio.wait_for(anext(aiter(v.attitudes())), 5)
        assert abs(att.roll_deg) < 5
        await v.arm()
        await v.takeoff(2.0)
        sim = peers[0].sim
        while sim.state.pos_ned_m[2] > -1.8:
            await asyncio.sleep(0.1)
        await v.start_offboard(VelocitySetpoint.zero())
        for _ in range(20):
            await v.set_velocity(VelocitySetpoint(1.0, 0.0, 0.0, 0.0))
            await asyncio.sleep(0.05)
        assert sim.mode.name == "OFFBOARD" and sim.state.vel_ned_m_s[0] > 0.5
        await v.hold()
        await asyncio.sleep(0.2)
        assert sim.mode.name == "HOLD"
    finally:
        await v.close()
