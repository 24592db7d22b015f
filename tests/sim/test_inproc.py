"""The in-process simulated vehicle on a lockstep clock: SimPX4's streams at their rates, and
the streams the client does not parse change nothing it publishes."""

from __future__ import annotations

import asyncio
from typing import Any

import pytest

import sitl.inproc as inproc
from sitl.inproc import InProcessVehicle
from sitl.lockstep import run_lockstep
from sitl.px4 import SimParams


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
