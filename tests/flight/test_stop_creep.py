"""Low battery on PX4: the route speed (1.76 km/h) is too close to `stopped` (1.5 km/h) for
PX4's truth to stay on one side of it. Without the creep the vehicle crossed the sign's 1 m
ring "stopped" on the truth and flew on into its stop faster than it crossed it: R4.2 held
by 0.002-0.128 km/h in these four seeds (and broke by 0.06 in one of seeds 0-7); with it,
the approach creeps at a third of `stopped`. Flown in lockstep on our vehicle fitted to PX4
SIH (its velocity loop on a drifting estimate), with the agent's PX4 settings, judged on the
true speed and position."""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agent.clock import LoopClock
from agent.control import Shield, ShieldLimits, TrackerGains
from agent.pilot import Pilot, PilotConfig
from agent.planning.route import creep_for
from agent.planning.trajectory import parameterise, stops_at_signs
from agent.rules import load_rules
from sitl.inproc import InProcessVehicle
from sitl.lockstep import run_lockstep
from sitl.px4 import SimParams
from sitl.px4_sih import PX4_SPEED_ERROR_FRACTION, PX4_TELEMETRY_STD
from sitl.vehicle_fit import fitted

RULES = load_rules(Path(__file__).resolve().parents[2] / "config" / "rules-px4-sih.yaml")
MODE = RULES.modes["low_battery"]
SIGN = (17.2, 1.1)
# the agent's low-battery route speed on PX4: 3 km/h x the shield's PX4 margin x 0.85
SPEED_M_S = 0.49


Script = Callable[[Pilot, Any], Awaitable[None]]  # the pilot, the simulated vehicle


async def _approach(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    async def script(pilot: Pilot, sim: Any) -> None:
        p0 = np.array(pilot.estimate().pos_ned_m[:2])
        path, stops = stops_at_signs(np.array([p0, [p0[0] + 40.0, 0.0]]), [SIGN], 3.5, 4.0)
        creep = creep_for(MODE, [SIGN], 2.0)
        pilot.follow(parameterise(path, SPEED_M_S, 0.5, -5.0, 0.1, stops, creep=creep))
        while pilot.estimate().pos_ned_m[0] < 14.0:
            await asyncio.sleep(0.05)
        await asyncio.sleep(30.0)

    return await _flight(seed, script)


async def _flight(
    seed: int, script: Script, fit: bool = True
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`script` flown by the agent's pilot with its PX4 settings on our vehicle fitted to
    PX4 SIH (`fit`; else our vehicle, whose estimate is centimetres from its truth), from a
    5 m hover: the true time, position and velocity every 0.1 s."""
    veh = InProcessVehicle(fitted(SimParams(seed=seed)) if fit else SimParams(seed=seed))
    await veh.connect()
    assert veh.sim is not None
    sim = veh.sim
    shield = Shield(ShieldLimits.for_vehicle(MODE.speed_limit_kph, PX4_SPEED_ERROR_FRACTION))
    cfg = PilotConfig(
        response_tau_s=0.0,  # sitl.px4_sih.px4_agent_config: no disturbance observer
        gains=TrackerGains(),
        position_std_m=PX4_TELEMETRY_STD[0],
        velocity_std_m_s=PX4_TELEMETRY_STD[1],
    )
    pilot = Pilot(veh, LoopClock(), shield, cfg)
    t, pos, vel = [], [], []

    async def record() -> None:
        while True:
            await asyncio.sleep(0.1)
            t.append(sim.t_s)
            pos.append(list(sim.state.pos_ned_m[:2]))
            vel.append(list(sim.state.vel_ned_m_s[:2]))

    rec = asyncio.create_task(record())
    try:
        async with pilot:
            await pilot.start(5.0)
            await script(pilot, sim)
    finally:
        rec.cancel()
        await veh.close()
    return np.array(t), np.array(pos), np.array(vel)


def _r42_margin_kph(
    t: np.ndarray, pos: np.ndarray, vel: np.ndarray, sign: tuple[float, float] = SIGN
) -> float:
    """Rule 4.2 on the truth: from the first sample within 1 m of the sign under `stopped`,
    `stopped` minus the highest true speed over the next 3 s."""
    speed = np.hypot(vel[:, 0], vel[:, 1]) * 3.6
    dist = np.hypot(pos[:, 0] - sign[0], pos[:, 1] - sign[1])
    at = np.flatnonzero((dist <= 1.0) & (speed < MODE.stopped_kph))
    assert len(at), "the vehicle never stopped at the sign on the truth"
    k = int(at[0])
    window = (t >= t[k]) & (t <= t[k] + 3.0)
    return float(MODE.stopped_kph - speed[window].max())


def test_a_slow_approach_creeps_into_the_stop_on_the_truth() -> None:
    margins = [_r42_margin_kph(*run_lockstep(_approach(seed))[0]) for seed in range(4)]
    # without the creep: 0.022, 0.002, 0.019 and 0.128 km/h (seed 5 of 0-7 broke it)
    assert min(margins) > 0.0, margins
    assert float(np.mean(margins)) >= 0.4, margins


# the mapped sign 0.95 m off the true one, behind it on the way: the stop, 0.3 m from the
# mapped sign, is 1.08 m from the true sign (outside rule 4.2's ring); the way on enters
# the ring 0.1 m on and passes the sign at 0.6 m
TRUE_SIGN, MAPPED_SIGN = (17.2, 1.0), (16.3, 1.3)


def test_a_replan_in_the_departure_still_creeps_where_the_truth_may_reach_the_ring() -> None:
    """A real-PX4 flight paused outside the true sign's ring (its mapped position and PX4's
    estimate off), crept past the sign into the ring after its planned creep had ended, and
    sped up: R4.2 broken on the truth. Here a route planned just after the pause (a replan:
    the served sign is not in it, no creep) flies off at once; the pilot's departure guard
    holds the command under the creep wherever the truth may first be reaching the ring
    and for the rule's pause after."""

    paused_true_m: list[float] = []  # the truth's distance to the true sign in the pause
    served: list[tuple[float, float]] = []  # the pilot's word: a planned pause was held

    async def script(pilot: Pilot, sim: Any) -> None:
        pilot.on_paused = served.append
        p0 = np.array(pilot.estimate().pos_ned_m[:2])
        way = np.array([p0, [5.0, 1.6], [40.0, 1.6]])
        path, stops = stops_at_signs(way, [MAPPED_SIGN], 3.5, 4.0)
        creep = creep_for(MODE, [MAPPED_SIGN], 2.0)
        tr = parameterise(path, SPEED_M_S, 0.5, -5.0, 0.1, stops, creep=creep)
        pilot.follow(tr)
        t0 = pilot.traj_t0
        while pilot.clock.now() - t0 < tr.stops[0][1] + 0.2:  # the pause is over
            if pilot.clock.now() - t0 > tr.stops[0][0]:
                n, e = sim.state.pos_ned_m[:2]
                paused_true_m.append(math.dist((n, e), TRUE_SIGN))
            await asyncio.sleep(0.05)
        here = np.array(pilot.estimate().pos_ned_m[:2])
        pilot.follow(parameterise(np.array([here, [40.0, 1.6]]), 0.81, 0.5, -5.0))
        await asyncio.sleep(15.0)

    t, pos, vel = run_lockstep(_flight(0, script, fit=False))[0]
    assert min(paused_true_m) > 1.0  # the premise: the truth paused outside the ring
    d = np.hypot(pos[:, 0] - TRUE_SIGN[0], pos[:, 1] - TRUE_SIGN[1])
    assert d.min() < 0.9  # and then went into it
    assert _r42_margin_kph(t, pos, vel, TRUE_SIGN) > 0.0
    # the held pause serves its sign as planned (`Flight` tells the signal deriver), so no
    # later route stops for it again where its mapped position has moved
    assert served == [pytest.approx(MAPPED_SIGN)]
