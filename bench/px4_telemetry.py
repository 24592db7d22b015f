"""Record what the agent's estimator is fed on real PX4: every position/velocity sample
MAVSDK delivers (PX4's EKF2 estimate, on the agent's clock), the setpoints sent and SIH's
ground truth, over a flight with the motions that trouble a constant-velocity filter
(take-off climb, hard starts and stops, right-angle turns, the landing).

    python -m bench.px4_telemetry --out tests/data/px4_telemetry.npz

The file is the fixture of `tests/flight/test_estimation_px4.py` (the estimator replayed on
it, no PX4 needed). Needs `../shared/px4-sitl/run-px4-sih` (or SAFENAV_PX4_LAUNCHER).
"""

from __future__ import annotations

import argparse
import asyncio
import time
from pathlib import Path
from typing import Any

import numpy as np

from agent.clock import LoopClock
from agent.control import Shield, ShieldLimits
from agent.link import VelocitySetpoint
from agent.pilot import Pilot, PilotConfig
from agent.planning.trajectory import parameterise
from sitl.px4_sih import TruthTap, px4_with_truth, recording

# legs flown from the take-off point (north, east m), each ending in a full stop, at the
# normal mode's route speed and twice its acceleration (the hardest the agent commands)
LEGS_NE_M = ((6.0, 0.0), (6.0, 6.0), (0.0, 6.0), (0.0, 0.0))
SPEED_M_S, ACCEL_M_S2 = 1.1, 1.0


async def _record(instance: int, truth: TruthTap) -> tuple[np.ndarray, ...]:
    async with recording(instance, truth) as rec:
        setpoints = await _legs(rec.vehicle)
        return np.array(rec.states, float), np.array(rec.truths, float), setpoints


async def _legs(vehicle: Any) -> np.ndarray:
    """Fly the legs through the agent's pilot; the setpoints sent, (t_s, north, east, down
    m/s) on the loop clock."""
    setpoints: list[tuple[float, ...]] = []
    send = vehicle.set_velocity

    async def logged(sp: VelocitySetpoint) -> None:
        setpoints.append((asyncio.get_running_loop().time(), sp.north_m_s, sp.east_m_s,
                          sp.down_m_s))  # fmt: skip
        await send(sp)

    vehicle.set_velocity = logged
    async with Pilot(vehicle, LoopClock(), Shield(ShieldLimits(5.0)),
                     PilotConfig(health_timeout_s=60)) as p:  # fmt: skip
        await p.start(3.0)
        here = np.array(p.estimate().pos_ned_m[:2])
        home = here.copy()
        for leg in LEGS_NE_M:
            target = home + np.array(leg)
            traj = parameterise(np.array([here, target]), SPEED_M_S, ACCEL_M_S2, -3.0)
            await p.fly(traj)
            await p.hover(1.0)
            here = np.array(p.estimate().pos_ned_m[:2])
        await p.land()
        t_end = asyncio.get_running_loop().time() + 60
        while p.status is None or p.status.armed:
            if asyncio.get_running_loop().time() > t_end:
                break
            await asyncio.sleep(0.5)
    return np.array(setpoints, float)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("tests/data/px4_telemetry.npz"))
    ap.add_argument("--launcher", type=Path, default=None)
    ap.add_argument(
        "--ekf2-defaults",
        action="store_true",
        help="PX4 with EKF2's default IMU noise, as the committed fixture was recorded "
        "(default: EKF2 set for SIH's IMU, sitl.px4_sih.SIH_EKF2_PARAMS)",
    )
    args = ap.parse_args()
    with px4_with_truth(args.launcher, ekf2_for_sih=not args.ekf2_defaults) as (instance, truth):
        states, truths, setpoints = asyncio.run(_record(instance, truth))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        args.out,
        states=states,
        truth=truths,
        setpoints=setpoints,  # t_s, north/east/down m/s: what the pilot sent
        columns=np.array(
            ["t_s", "north_m", "east_m", "down_m", "north_m_s", "east_m_s", "down_m_s"]
        ),  # fmt: skip
        legs_ne_m=np.array(LEGS_NE_M),
        note=np.array(f"PX4 SITL SIH via MAVSDK, recorded {time.strftime('%Y-%m-%d')}"),
    )
    print(f"{args.out}: {len(states)} state samples, {len(truths)} truth samples, "
          f"{states[-1, 0] - states[0, 0]:.1f} s")  # fmt: skip


if __name__ == "__main__":
    main()
