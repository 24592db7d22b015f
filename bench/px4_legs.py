"""Fly `sitl.legs`' open-loop schedule on real PX4 SITL (SIH) through MAVSDK and record PX4's
estimate, SIH's ground truth and the flight's events (issue 14, item 4).

    python -m bench.px4_legs --out tests/data/px4_legs.npz

The file is the fixture of tests/sim/test_vehicle_fit.py (our simulated vehicle flies the same
schedule there, no PX4 needed). Needs `../shared/px4-sitl/run-px4-sih` (or
SAFENAV_PX4_LAUNCHER). About 2 minutes of real time.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import time
from pathlib import Path

import numpy as np

from agent.link import VelocitySetpoint
from sitl.legs import SETPOINT_HZ, TAKEOFF_ALT_M, LegFlight, leg_starts_s, setpoint_at
from sitl.px4_sih import Recording, TruthTap, px4_with_truth, recording


async def _fly(instance: int, truth: TruthTap) -> LegFlight:
    async with recording(instance, truth) as rec:
        return await _schedule(rec)


async def _schedule(rec: Recording) -> LegFlight:
    vehicle = rec.vehicle
    loop = asyncio.get_running_loop()
    status: dict[str, object] = {"armed": None, "landed": "UNKNOWN", "was_armed": False}

    async def tap_status() -> None:
        async for st in vehicle.statuses():
            status["armed"], status["landed"] = st.armed, st.landed_state
            status["was_armed"] = bool(status["was_armed"]) or st.armed

    task = asyncio.create_task(tap_status())
    try:
        await vehicle.wait_healthy(60)
        await asyncio.sleep(2.0)  # truth and states before arming: the ground level
        t_arm = loop.time()
        await vehicle.arm()
        await asyncio.sleep(1.0)
        t_takeoff = loop.time()
        await vehicle.takeoff(TAKEOFF_ALT_M)
        await asyncio.sleep(12.0)
        t_off = loop.time()
        await vehicle.start_offboard(VelocitySetpoint.zero())
        t_end = t_off + float(leg_starts_s()[-1])
        k = 0
        while (now := loop.time()) < t_end:
            n, e, d = setpoint_at(now - t_off)
            await vehicle.set_velocity(VelocitySetpoint(n, e, d, 0.0))
            k += 1
            await asyncio.sleep(max(0.0, t_off + k / SETPOINT_HZ - loop.time()))
        t_land = loop.time()
        await vehicle.land()
        landed = disarmed = math.nan
        while loop.time() < t_land + 60.0 and math.isnan(disarmed):
            await asyncio.sleep(0.05)
            if math.isnan(landed) and status["landed"] == "ON_GROUND":
                landed = loop.time()
            if status["was_armed"] and status["armed"] is False:
                disarmed = loop.time()
    finally:
        task.cancel()

    def rel(a: list[tuple[float, ...]]) -> np.ndarray:
        x = np.array(a, float)
        x[:, 0] -= t_arm
        return x

    return LegFlight(rel(rec.truths), rel(rec.states), t_takeoff - t_arm, t_off - t_arm,
                     t_land - t_arm, landed - t_arm, disarmed - t_arm)  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("tests/data/px4_legs.npz"))
    ap.add_argument("--launcher", type=Path, default=None)
    ap.add_argument(
        "--ekf2-defaults",
        action="store_true",
        help="PX4 with EKF2's default IMU noise, as the committed fixture was recorded "
        "(default: EKF2 set for SIH's IMU, sitl.px4_sih.SIH_EKF2_PARAMS)",
    )
    args = ap.parse_args()
    with px4_with_truth(args.launcher, ekf2_for_sih=not args.ekf2_defaults) as (instance, truth):
        flight = asyncio.run(_fly(instance, truth))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    flight.save(args.out, f"PX4 SITL SIH via MAVSDK, sitl.legs schedule, {time.strftime('%F')}")
    print(f"{args.out}: {len(flight.states)} state, {len(flight.truth)} truth samples; "
          f"landed {flight.landed_s - flight.land_s:.1f} s after the land command")  # fmt: skip


if __name__ == "__main__":
    main()
