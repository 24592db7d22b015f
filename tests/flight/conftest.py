"""A simulated PX4 vehicle on UDP in its own thread (so a blocked test loop cannot stop it),
on free ports, and a MAVSDK vehicle connected to it."""

from __future__ import annotations

import asyncio
import threading
import time
from collections.abc import AsyncIterator, Iterator
from dataclasses import dataclass

import pytest

from agent.clock import LoopClock
from agent.control import Shield, ShieldLimits
from agent.pilot import Pilot, PilotConfig
from agent.vehicle import MavsdkVehicle
from sitl.processes import free_udp_port
from sitl.px4 import SimParams
from sitl.udp import UdpVehicle


@dataclass
class SimHandle:
    vehicle: UdpVehicle
    mavsdk_port: int
    thread: threading.Thread
    loop: asyncio.AbstractEventLoop

    @property
    def sim(self):
        assert self.vehicle.sim is not None
        return self.vehicle.sim

    def events_matching(self, text: str) -> list[tuple[float, str]]:
        return [e for e in self.sim.events if text in e[1]]


def start_sim(params: SimParams) -> SimHandle:
    port_in, port_out = free_udp_port(), free_udp_port()
    veh = UdpVehicle(params, listen=("127.0.0.1", port_in), send_to=("127.0.0.1", port_out))
    loop = asyncio.new_event_loop()
    task_holder: dict[str, asyncio.Task[None]] = {}

    def run() -> None:
        asyncio.set_event_loop(loop)
        task_holder["t"] = loop.create_task(veh.run())
        try:
            loop.run_until_complete(task_holder["t"])
        except asyncio.CancelledError:
            pass
        finally:
            loop.close()

    th = threading.Thread(target=run, daemon=True, name="sim-vehicle")
    th.start()
    deadline = time.monotonic() + 5
    while veh.sim is None and time.monotonic() < deadline:
        time.sleep(0.01)
    handle = SimHandle(veh, port_out, th, loop)
    handle._task_holder = task_holder  # type: ignore[attr-defined]
    return handle


def stop_sim(h: SimHandle) -> None:
    task = h._task_holder.get("t")  # type: ignore[attr-defined]
    if task is not None:
        h.loop.call_soon_threadsafe(task.cancel)
    h.thread.join(timeout=5)


@pytest.fixture
def sim_params() -> SimParams:
    return SimParams(position_noise_m=0.02, velocity_noise_m_s=0.02)


@pytest.fixture
def sim(sim_params: SimParams) -> Iterator[SimHandle]:
    h = start_sim(sim_params)
    yield h
    stop_sim(h)


@pytest.fixture
async def vehicle(sim: SimHandle) -> AsyncIterator[MavsdkVehicle]:
    v = MavsdkVehicle(
        f"udpin://0.0.0.0:{sim.mavsdk_port}", connect_timeout_s=10, command_timeout_s=5
    )
    await v.connect()
    yield v
    await v.close()


def make_pilot(vehicle: MavsdkVehicle, speed_limit_kph: float = 5.0) -> Pilot:
    return Pilot(
        vehicle,
        LoopClock(),
        Shield(ShieldLimits(speed_limit_kph)),
        PilotConfig(health_timeout_s=20),
    )
