"""Real PX4 SITL (SIH) through real MAVSDK: the pilot and the agent's preflight on the real
flight stack. Skipped with the reason when no launcher is available (a fresh user machine);
CI has `../shared/px4-sitl/run-px4-sih`. PX4 needs about a core: one instance at a time.
"""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from agent.clock import LoopClock
from agent.control import Shield, ShieldLimits
from agent.pilot import Pilot, PilotConfig
from agent.planning.trajectory import parameterise
from agent.vehicle import MavsdkVehicle

ROOT = Path(__file__).resolve().parents[2]
LAUNCHER = Path(
    os.environ.get("SAFENAV_PX4_LAUNCHER", ROOT.parent / "shared" / "px4-sitl" / "run-px4-sih")
)
pytestmark = [
    pytest.mark.px4,
    pytest.mark.skipif(
        not LAUNCHER.exists(),
        reason=f"no PX4 SITL launcher at {LAUNCHER} (set SAFENAV_PX4_LAUNCHER)",
    ),
]
INSTANCE = 3  # ports 14543 (MAVSDK), 14583, 19413: clear of a PX4 a user runs on 0


def _run_px4(tmp_path: Path, *params: str) -> Iterator[subprocess.Popen[str]]:
    """PX4 SITL SIH on INSTANCE with `params`, ready for take-off, stopped afterwards."""
    proc = subprocess.Popen(
        [str(LAUNCHER), "-i", str(INSTANCE), "-w", str(tmp_path / "px4"), *params],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    assert proc.stdout is not None
    deadline = time.monotonic() + 60
    seen = []
    for line in proc.stdout:
        seen.append(line)
        if "Ready for takeoff" in line or time.monotonic() > deadline:
            break
    if not any("Ready for takeoff" in s for s in seen):
        proc.kill()
        pytest.fail("PX4 SITL did not become ready:\n" + "".join(seen[-20:]))
    try:
        yield proc
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)


@pytest.fixture()
def px4(tmp_path: Path) -> Iterator[subprocess.Popen[str]]:
    yield from _run_px4(tmp_path, "COM_LOW_BAT_ACT=0")


async def _vehicle() -> MavsdkVehicle:
    v = MavsdkVehicle(f"udpin://0.0.0.0:{14540 + INSTANCE}", connect_timeout_s=30)
    await v.connect()
    return v


async def test_takeoff_offboard_leg_and_land_on_real_px4(px4: subprocess.Popen[str]) -> None:
    v = await _vehicle()
    shield = Shield(ShieldLimits(5.0))
    try:
        async with Pilot(v, LoopClock(), shield, PilotConfig(health_timeout_s=60)) as p:
            await p.start(3.0)
            assert p.status is not None and p.status.flight_mode == "OFFBOARD"
            start = np.array(p.estimate().pos_ned_m[:2])
            leg = parameterise(np.array([start, start + [6.0, 0.0]]), 1.0, 0.5, -3.0)
            await p.fly(leg)
            end = np.array(p.estimate().pos_ned_m[:2])
            # flown: 6 m north; at the end within 1.5 m. Measured here: under 0.8 m in one run,
            # 0.97 m (0.88 m sideways, the settle time ran out) in another: PX4's tracking
            # error on this leg is issue 14's measurement, not a bound this test claims
            assert end[0] - start[0] > 5.0
            assert np.linalg.norm(end - (start + [6.0, 0.0])) < 1.5
            assert max(p.intervals_s) < 0.2  # setpoints kept flowing
            await p.land()
            t_end = asyncio.get_running_loop().time() + 60
            while p.status is None or p.status.armed:
                assert asyncio.get_running_loop().time() < t_end, "PX4 never disarmed"
                await asyncio.sleep(0.5)
    finally:
        await v.close()


async def test_preflight_reads_px4s_disarmed_on_the_ground(px4: subprocess.Popen[str]) -> None:
    """What the agent's preflight decides on: PX4's armed flag and landed state."""
    v = await _vehicle()
    try:
        async with Pilot(v, LoopClock(), Shield(ShieldLimits(5.0))) as p:
            await v.wait_healthy(60)
            t_end = asyncio.get_running_loop().time() + 10
            while p.status is None or p.status.landed_state == "UNKNOWN":
                assert asyncio.get_running_loop().time() < t_end, p.status
                await asyncio.sleep(0.1)
            assert not p.status.armed and p.status.landed_state == "ON_GROUND"
            assert not p.engaged  # nothing was commanded, so nothing is held on exit
            # the battery at the rate the agent asked for (PX4's default to us: 0.5 Hz)
            seen: list[float] = []

            async def count() -> None:
                async for b in v.batteries():
                    seen.append(b.t_s)

            task = asyncio.create_task(count())
            await asyncio.sleep(4.0)
            task.cancel()
            assert len(seen) >= 8, f"{len(seen)} battery samples in 4 s"

    finally:
        await v.close()


@pytest.fixture()
def px4_draining(tmp_path: Path) -> Iterator[subprocess.Popen[str]]:
    """PX4 whose simulated battery drains to 5 % in 20 s (PX4's warning at 15 %), with its
    own low-battery failsafe off."""
    yield from _run_px4(tmp_path, "COM_LOW_BAT_ACT=0", "SIM_BAT_DRAIN=20", "SIM_BAT_MIN_PCT=5")


async def test_px4s_battery_warning_reaches_the_companion_link(
    px4_draining: subprocess.Popen[str],
) -> None:
    """Issue 14: as a companion computer MAVSDK never got PX4's STATUSTEXT; PX4's warning
    arrives in BATTERY_STATUS.charge_state (`BatterySample.px4_warning`)."""
    v = await _vehicle()
    seen: list[tuple[float, bool]] = []

    async def watch() -> None:
        async for b in v.batteries():
            seen.append((b.remaining_percent, b.px4_warning))

    task = asyncio.create_task(watch())
    try:
        async with Pilot(v, LoopClock(), Shield(ShieldLimits(5.0)),
                         PilotConfig(health_timeout_s=60)) as p:  # fmt: skip
            await p.start(3.0)  # PX4's simulated battery drains once armed
            t_end = asyncio.get_running_loop().time() + 60
            while not any(w for _, w in seen):
                assert asyncio.get_running_loop().time() < t_end, seen[-5:]
                await p.hover(0.5)
            await p.land()
    finally:
        task.cancel()
        await v.close()
    warned = [pct for pct, w in seen if w]
    assert warned and max(warned) <= 16.0, seen  # at PX4's BAT_LOW_THR (15 %), not before
    assert any(pct > 20 and not w for pct, w in seen)  # no warning while the battery was fine
