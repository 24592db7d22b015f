"""A full stop lasts its whole pause from when the vehicle came to rest.

Rule 4.2 is judged from arrival, the trajectory's stop interval from when it planned the
vehicle there: a vehicle that comes to rest late used to move off early. The pilot now
shifts the rest of the route by how late it came to rest. Here the trajectory brakes at
3 m/s^2, more than the shield lets the vehicle, so it comes to rest late (without the shift
it rested 0.88 s of a 3.5 s pause). Flown in lockstep on our simulated vehicle, judged on
its true speed. (The 200-seed campaign's R4.2 breaches have other causes: re-flown with
this, the same six seeds broke it the same way; docs/eval/paper-raycast-200-seeds.md.)
"""

from __future__ import annotations

import asyncio

import numpy as np

from agent.clock import LoopClock
from agent.control import Shield, ShieldLimits
from agent.pilot import Pilot, PilotConfig
from agent.planning.trajectory import parameterise
from sitl.dynamics import DynamicsParams
from sitl.inproc import InProcessVehicle
from sitl.lockstep import run_lockstep
from sitl.px4 import SimParams

PAUSE_S = 3.5  # rule 4.2's 3 s and the planner's 0.5 s margin
STOPPED_M_S = 0.2 / 3.6


async def _fly(wind_m_s: float) -> tuple[np.ndarray, np.ndarray]:
    dyn = DynamicsParams(wind_east_m_s=wind_m_s, gust_m_s=0.0)
    veh = InProcessVehicle(SimParams(seed=3, dynamics=dyn))
    await veh.connect()
    assert veh.sim is not None
    sim = veh.sim
    pilot = Pilot(veh, LoopClock(), Shield(ShieldLimits(5.0)), PilotConfig())
    t, v = [], []

    async def record() -> None:
        while True:
            await asyncio.sleep(0.02)
            t.append(sim.t_s)
            v.append(float(np.hypot(*sim.state.vel_ned_m_s[:2])))

    rec = asyncio.create_task(record())
    try:
        async with pilot:
            await pilot.start(5.0)
            path = np.array([[0.0, 0.0], [6.0, 0.0], [12.0, 0.0]])
            traj = parameterise(path, 1.5, 3.0, -5.0, stops=((1, PAUSE_S),))
            t_start = sim.t_s
            await pilot.fly(traj)
            await pilot.land()
    finally:
        rec.cancel()
        await veh.close()
    tt, vv = np.array(t), np.array(v)
    keep = tt >= t_start
    return tt[keep], vv[keep]


def _longest_rest_s(t: np.ndarray, v: np.ndarray) -> float:
    """The longest run of the true speed under `stopped` while the route is flown."""
    best, start = 0.0, None
    for ti, vi in zip(t, v, strict=True):
        if vi < STOPPED_M_S:
            start = ti if start is None else start
            best = max(best, ti - start)
        else:
            start = None
    return best


def test_the_stop_lasts_its_pause_from_rest() -> None:
    (t, v), *_ = run_lockstep(_fly(0.0))
    assert _longest_rest_s(t, v) >= 3.0 + 0.2
