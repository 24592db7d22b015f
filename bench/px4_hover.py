"""How still PX4 holds the truth when told to stand still: an offboard zero-velocity hover
on real PX4 SITL (SIH), with EKF2's default IMU noise and with it set for SIH's IMU
(`sitl.px4_sih.SIH_EKF2_PARAMS`), one flight each in the same run.

    python -m bench.px4_hover --out bench/results/px4_hover.json

Per flight, over a 30 s hover after take-off and a 12 s hover after a 1 m/s leg: SIH's true
ground speed (RMS, p95, max, the share of samples under the rules' `stopped` 0.2 km/h),
PX4's reported velocity and position against the truth. The rules' stop-sign pause (R4.2:
true speed under 0.2 km/h for 3 s) is judged on that truth. About 2.5 minutes of real time.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from agent.evaluation.metrics import true_runs
from agent.link import VelocitySetpoint
from sitl.px4_sih import SIH_EKF2_PARAMS, TruthTap, px4_with_truth, recording

SETPOINT_HZ = 20.0
STOPPED_KPH = 0.2


async def _fly(instance: int, truth: TruthTap) -> dict[str, object]:
    async with recording(instance, truth) as rec:
        windows = await _hovers(rec.vehicle)
        return _metrics(np.array(rec.states), np.array(rec.truths), windows)


async def _hovers(vehicle: Any) -> dict[str, tuple[float, float]]:
    """Take off, hover 30 s, fly a 1 m/s leg, brake 2 s, hover 12 s, land: the two hovers'
    (start, end) on the loop clock."""
    loop = asyncio.get_running_loop()

    async def hold(seconds: float, sp: VelocitySetpoint) -> tuple[float, float]:
        t0 = loop.time()
        while loop.time() < t0 + seconds:
            await vehicle.set_velocity(sp)
            await asyncio.sleep(1.0 / SETPOINT_HZ)
        return t0, loop.time()

    await vehicle.wait_healthy(60)
    await asyncio.sleep(1.0)
    await vehicle.arm()
    await asyncio.sleep(1.0)
    await vehicle.takeoff(5.0)
    await asyncio.sleep(11.0)
    await vehicle.start_offboard(VelocitySetpoint.zero())
    windows = {"hover": await hold(30.0, VelocitySetpoint.zero())}
    await hold(8.0, VelocitySetpoint(1.0, 0.0, 0.0, 0.0))
    await hold(2.0, VelocitySetpoint.zero())  # braking, not judged
    windows["hover_after_leg"] = await hold(12.0, VelocitySetpoint.zero())
    await vehicle.land()
    await asyncio.sleep(2.0)
    return windows


def _metrics(
    states: np.ndarray, truths: np.ndarray, windows: dict[str, tuple[float, float]]
) -> dict[str, object]:
    out: dict[str, object] = {}
    for name, (a, b) in windows.items():
        tr = truths[(truths[:, 0] >= a) & (truths[:, 0] <= b)]
        st = states[(states[:, 0] >= a) & (states[:, 0] <= b)]
        true_kph = np.hypot(tr[:, 4], tr[:, 5]) * 3.6
        at = [np.interp(st[:, 0], truths[:, 0], truths[:, c]) for c in (1, 2, 4, 5)]
        pos_err = np.hypot(st[:, 1] - at[0], st[:, 2] - at[1])
        vel_err = np.hypot(st[:, 4] - at[2], st[:, 5] - at[3])
        out[name] = {
            "seconds": round(b - a, 1),
            "true_speed_kph_rms": round(float(np.sqrt(np.mean(true_kph**2))), 3),
            "true_speed_kph_p95": round(float(np.percentile(true_kph, 95)), 3),
            "true_speed_kph_max": round(float(true_kph.max()), 3),
            "share_under_stopped": round(float(np.mean(true_kph < STOPPED_KPH)), 3),
            "longest_under_stopped_s": round(_longest_run(tr[:, 0], true_kph < STOPPED_KPH), 2),
            "reported_speed_kph_rms": round(
                float(np.sqrt(np.mean(st[:, 4] ** 2 + st[:, 5] ** 2)) * 3.6), 3
            ),
            "velocity_error_m_s_rms": round(float(np.sqrt(np.mean(vel_err**2))), 3),
            "position_error_m_rms": round(float(np.sqrt(np.mean(pos_err**2))), 3),
            "position_error_m_max": round(float(pos_err.max()), 3),
        }
    return out


def _longest_run(t: np.ndarray, mask: np.ndarray) -> float:
    """Seconds from a run's first True sample to the sample that ends it (or the last)."""
    last = len(t) - 1
    return max((t[min(e + 1, last)] - t[s] for s, e in true_runs(mask)), default=0.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("bench/results/px4_hover.json"))
    ap.add_argument("--launcher", type=Path, default=None)
    args = ap.parse_args()
    result: dict[str, object] = {
        "date": time.strftime("%F"),
        "machine": f"{platform.machine()}, {platform.processor() or 'cpu'}",
        "sih_ekf2_params": SIH_EKF2_PARAMS,
        "flights": {},
    }
    flights: dict[str, object] = {}
    for name, tuned in (("ekf2_defaults", False), ("ekf2_for_sih", True)):
        with px4_with_truth(args.launcher, ekf2_for_sih=tuned) as (instance, truth):
            flights[name] = asyncio.run(_fly(instance, truth))
        print(name, json.dumps(flights[name]))
    result["flights"] = flights
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
