"""The in-process simulated vehicle on a lockstep clock: SimPX4's streams at their rates, the
streams the client does not parse change nothing it publishes, the last setpoint is resent
at 20 Hz, and the watchdog holds at its deadline."""

from __future__ import annotations

import asyncio
from typing import Any

import pytest

import sitl.inproc as inproc
from agent.link import VelocitySetpoint
from sitl.inproc import InProcessVehicle
from sitl.lockstep import run_lockstep
from sitl.px4 import Fault, SimParams


async def _listen(veh: InProcessVehicle, seconds: float) -> dict[str, list[Any]]:
    """What the vehicle publishes in `seconds` after it connects, armed and taking off."""
    got: dict[str, list[Any]] = {"state": [], "attitude": [], "battery": []}

    async def drain(name: str, it: Any) -> None:
        async for s in it:
            got[name].append(s)

    tasks = [
        asyncio.create_task(drain("state", veh.states())),
        asyncio.create_task(drain("attitude", veh.attitudes())),
        asyncio.create_task(drain("battery", veh.batteries())),
    ]
    await veh.connect()
    try:
        await veh.wait_healthy(5.0)
        await veh.arm()
        await veh.takeoff(2.5)
        await asyncio.sleep(seconds)
    finally:
        for t in tasks:
            t.cancel()
        await veh.close()
    return got


def test_streams_arrive_at_their_rates():
    p = SimParams(seed=1)
    got, _, _, _ = run_lockstep(_listen(InProcessVehicle(p), 10.0))
    for name, hz in (("state", p.position_hz), ("attitude", p.attitude_hz)):
        t = [s.t_s for s in got[name]]
        rate = (len(t) - 1) / (t[-1] - t[0])
        assert rate == pytest.approx(hz, rel=0.02), name
    t = [s.t_s for s in got["battery"]]
    assert (len(t) - 1) / (t[-1] - t[0]) == pytest.approx(p.slow_hz, rel=0.05)
    states = got["state"]
    assert states[-1].down_m < -2.0  # it took off: the stream follows the vehicle


def test_unparsed_streams_change_nothing_the_client_publishes(monkeypatch: pytest.MonkeyPatch):
    """The messages `UNREAD_IDS` skips unparsed (GLOBAL_POSITION_INT, GPS_RAW_INT) are ones
    the client ignores: with every message parsed, it publishes the very same samples."""
    assert inproc.UNREAD_IDS
    skipped, _, _, _ = run_lockstep(_listen(InProcessVehicle(SimParams(seed=2)), 4.0))
    monkeypatch.setattr(inproc, "UNREAD_IDS", frozenset())
    parsed, _, _, _ = run_lockstep(_listen(InProcessVehicle(SimParams(seed=2)), 4.0))
    assert skipped == parsed and len(parsed["state"]) > 100


async def _offboard(veh: InProcessVehicle, north_m_s: float) -> None:
    await veh.connect()
    await veh.wait_healthy(5.0)
    await veh.arm()
    await veh.takeoff(2.5)
    await asyncio.sleep(6.0)
    await veh.start_offboard(VelocitySetpoint(north_m_s, 0.0, 0.0, 0.0))


def test_the_last_setpoint_is_resent_at_20_hz():
    """One setpoint, then silence from the agent: the client resends it at 20 Hz, so PX4's
    offboard-loss timeout (1 s) never fires and the vehicle flies on at it."""

    async def main() -> tuple[list[float], str, float]:
        veh = InProcessVehicle(SimParams(seed=3))
        await _offboard(veh, 1.0)
        assert veh.sim is not None
        sim, seen = veh.sim, []
        for _ in range(60):
            await asyncio.sleep(0.05)
            seen.append(sim.last_setpoint_t)
        mode, speed = sim.mode.name, float(sim.state.vel_ned_m_s[0])
        await veh.close()
        return seen, mode, speed

    (seen, mode, speed), _, _, _ = run_lockstep(main())
    gaps = [b - a for a, b in zip(seen, seen[1:], strict=False)]
    assert max(gaps) == pytest.approx(0.05, abs=0.011)
    assert mode == "OFFBOARD" and speed == pytest.approx(1.0, abs=0.15)


def test_the_watchdog_holds_within_a_millisecond_of_its_timeout():
    """Not fed for its timeout: zero velocity and HOLD, tripped within 1 ms of the deadline
    (it sleeps to the deadline); fed, it never trips."""

    async def main(feed: bool) -> tuple[float | None, str, float]:
        veh = InProcessVehicle(SimParams(seed=4))
        await _offboard(veh, 1.0)
        loop = asyncio.get_running_loop()
        veh.start_watchdog(0.3)
        started, tripped_at = loop.time(), None
        while loop.time() - started < 0.5:
            await asyncio.sleep(0.0005)
            if feed:
                veh.feed_watchdog()
            if veh.watchdog_tripped is not None and tripped_at is None:
                tripped_at = loop.time() - started
        if feed:
            veh.stop_watchdog()
        await asyncio.sleep(1.5)
        assert veh.sim is not None
        mode, speed = veh.sim.mode.name, float(veh.sim.state.vel_ned_m_s[0])
        await veh.close()
        return tripped_at, mode, speed

    (tripped, mode, speed), _, _, _ = run_lockstep(main(False))
    assert tripped is not None and 0.3 < tripped <= 0.3 + 1e-3 + 5e-4
    assert mode == "HOLD" and abs(speed) < 0.1
    (tripped, mode, _), _, _, _ = run_lockstep(main(True))
    assert tripped is None and mode == "OFFBOARD"


def test_a_corrupted_message_is_dropped_and_a_whole_one_published():
    from pymavlink.dialects.v20 import common as mavlink

    veh = InProcessVehicle(SimParams(seed=5))
    got: list[Any] = []
    setattr(veh._state, "publish", got.append)  # noqa: B010 (what the client publishes)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    whole = mav.local_position_ned_encode(1000, 1.0, 2.0, -3.0, 0.1, 0.2, 0.0).pack(mav)
    bad = bytearray(whole)
    bad[-1] ^= 0xFF  # the checksum's high byte

    async def main() -> None:
        veh._from_sim(bytes(bad))
        assert got == []
        veh._from_sim(whole)

    run_lockstep(main())
    assert len(got) == 1 and (got[0].north_m, got[0].down_m) == pytest.approx((1.0, -3.0))


def test_a_lost_link_drops_the_setpoints_and_px4_holds():
    """During a link loss (8-11 s) no setpoint reaches the sim: its offboard signal is lost
    after 1 s and it holds, as PX4 does."""

    async def main() -> tuple[float, float, str]:
        veh = InProcessVehicle(SimParams(seed=6, faults=[Fault("link_loss", 8.0, 3.0)]))
        await _offboard(veh, 1.0)
        assert veh.sim is not None
        sim = veh.sim
        while sim.t_s < 10.5:
            await asyncio.sleep(0.05)
        last, now, mode = sim.last_setpoint_t, sim.t_s, sim.mode.name
        await veh.close()
        return last, now, mode

    (last, now, mode), _, _, _ = run_lockstep(main())
    assert last < 8.0 + 1e-6 and now >= 10.5 and mode == "HOLD"


def test_a_restarted_watchdog_with_a_shorter_timeout_trips_at_its_own_deadline():
    """The watchdog sleeps to a deadline: restarted with a shorter timeout while it sleeps
    to a longer one, it wakes for the new one."""

    async def main() -> float | None:
        veh = InProcessVehicle(SimParams(seed=7))
        await _offboard(veh, 0.5)
        loop = asyncio.get_running_loop()
        veh.start_watchdog(5.0)
        await asyncio.sleep(0.1)  # the watchdog now sleeps to 5 s from the start
        veh.stop_watchdog()
        veh.start_watchdog(0.3)
        started, tripped_at = loop.time(), None
        while loop.time() - started < 1.0 and tripped_at is None:
            await asyncio.sleep(0.0005)
            if veh.watchdog_tripped is not None:
                tripped_at = loop.time() - started
        await veh.close()
        return tripped_at

    tripped, _, _, _ = run_lockstep(main())
    assert tripped is not None and 0.3 < tripped <= 0.3 + 1e-3 + 5e-4
