"""Run a simulated vehicle like PX4 SITL: on UDP, or in process behind MAVSDK's raw link."""

from __future__ import annotations

import asyncio
import time
from collections import deque
from collections.abc import Callable
from typing import Any

from .px4 import SimParams, SimPX4

DEFAULT_LISTEN = ("127.0.0.1", 14580)
DEFAULT_SEND_TO = ("127.0.0.1", 14540)


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, on_data: Callable[[bytes], None]) -> None:
        self.on_data = on_data

    def datagram_received(self, data: bytes, addr: Any) -> None:
        self.on_data(data)


class UdpVehicle:
    """The simulated vehicle on UDP: listens on `listen`, sends to `send_to` (PX4 SITL's
    offboard port pair), ticking at the physics rate in real time."""

    def __init__(
        self,
        params: SimParams | None = None,
        listen: tuple[str, int] = DEFAULT_LISTEN,
        send_to: tuple[str, int] = DEFAULT_SEND_TO,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.params = params or SimParams()
        self.listen, self.send_to = listen, send_to
        self.clock = clock
        self.sim: SimPX4 | None = None
        self._transport: asyncio.DatagramTransport | None = None

    def _send(self, data: bytes) -> None:
        if self._transport is not None:
            self._transport.sendto(data, self.send_to)

    async def run(self) -> None:
        loop = asyncio.get_running_loop()
        self.sim = SimPX4(self.params, self.clock, self._send)
        transport, _ = await loop.create_datagram_endpoint(
            lambda: _Protocol(self._receive), local_addr=self.listen
        )
        self._transport = transport
        period = 1.0 / self.params.physics_hz
        try:
            while True:
                self.sim.tick()
                await asyncio.sleep(period)
        finally:
            transport.close()
            self._transport = None

    def _receive(self, data: bytes) -> None:
        if self.sim is not None:
            self.sim.receive(data)


class RawVehicle:
    """The simulated vehicle wired to a MAVSDK `raw://` connection in the same process."""

    def __init__(
        self,
        mavsdk_raw: Any,
        params: SimParams | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.params = params or SimParams()
        self._raw = mavsdk_raw  # the sync mavsdk.Mavsdk behind mavsdk.asyncio.Mavsdk
        self.clock = clock
        self.sim = SimPX4(self.params, clock, self._to_mavsdk)
        self._inbox: deque[bytes] = deque()  # filled from MAVSDK's thread
        self._handle = self._raw.subscribe_raw_bytes_to_be_sent(self._inbox.append)

    def _to_mavsdk(self, data: bytes) -> None:
        self._raw.pass_received_raw_bytes(data)

    async def run(self) -> None:
        period = 1.0 / self.params.physics_hz
        try:
            while True:
                self.step()
                await asyncio.sleep(period)
        finally:
            self._raw.unsubscribe_raw_bytes_to_be_sent(self._handle)

    def step(self) -> None:
        inbox = self._inbox
        while inbox:
            self.sim.receive(inbox.popleft())
        self.sim.tick()
