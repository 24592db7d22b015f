"""The flight link's types: telemetry samples, setpoints, errors, and the `Vehicle` protocol
that MAVSDK (`vehicle.py`) and an in-process simulated vehicle both implement."""

from __future__ import annotations

import math
from collections.abc import AsyncIterator
from dataclasses import dataclass
from typing import Protocol


class VehicleError(Exception):
    """Anything the vehicle link could not do."""


class ConnectTimeout(VehicleError):
    pass


class HealthTimeout(VehicleError):
    pass


class CommandRejected(VehicleError):
    """A command the vehicle denied or did not acknowledge (command, result)."""

    def __init__(self, command: str, result: str) -> None:
        self.command = command
        self.result = result
        super().__init__(f"{command} rejected: {result}")


@dataclass(frozen=True)
class StateSample:
    """Position and velocity, NED, metres and m/s, at agent time t_s."""

    t_s: float
    north_m: float
    east_m: float
    down_m: float
    north_m_s: float
    east_m_s: float
    down_m_s: float

    @property
    def finite(self) -> bool:
        return all(
            math.isfinite(v)
            for v in (
                self.north_m,
                self.east_m,
                self.down_m,
                self.north_m_s,
                self.east_m_s,
                self.down_m_s,
            )
        )


@dataclass(frozen=True)
class AttitudeSample:
    t_s: float
    roll_deg: float
    pitch_deg: float
    yaw_deg: float


@dataclass(frozen=True)
class BatterySample:
    t_s: float
    remaining_percent: float  # 0-100
    voltage_v: float
    # PX4's own low-battery warning: BATTERY_STATUS.charge_state LOW, CRITICAL or EMERGENCY
    # (what PX4's battery module sets from BAT_LOW_THR and below). A companion computer gets
    # no STATUSTEXT from PX4 (PX4 sends it only on links with a ground station's heartbeat)
    px4_warning: bool = False


@dataclass(frozen=True)
class RangeSample:
    """A downward distance sensor (DISTANCE_SENSOR): height above the ground under the
    vehicle, metres, and the sensor's valid span."""

    t_s: float
    distance_m: float
    min_m: float
    max_m: float

    @property
    def valid(self) -> bool:
        d = self.distance_m
        return math.isfinite(d) and self.min_m <= d <= self.max_m and d > 0


# MAV_BATTERY_CHARGE_STATE values that are PX4's warning levels
CHARGE_STATE_WARNINGS = frozenset({2, 3, 4})  # LOW, CRITICAL, EMERGENCY


@dataclass(frozen=True)
class StatusSample:
    """Flight mode as MAVSDK names it (OFFBOARD, HOLD, LAND, ...), armed, landed state."""

    t_s: float
    flight_mode: str
    armed: bool
    landed_state: str  # ON_GROUND | IN_AIR | TAKING_OFF | LANDING | UNKNOWN


@dataclass(frozen=True)
class StatusText:
    t_s: float
    severity: str
    text: str


@dataclass(frozen=True)
class VelocitySetpoint:
    north_m_s: float
    east_m_s: float
    down_m_s: float
    yaw_deg: float

    @staticmethod
    def zero(yaw_deg: float = 0.0) -> VelocitySetpoint:
        return VelocitySetpoint(0.0, 0.0, 0.0, yaw_deg)


class Vehicle(Protocol):
    """What the agent needs from a vehicle. Requests raise `VehicleError` subclasses."""

    async def connect(self) -> None: ...
    async def wait_healthy(self, timeout_s: float) -> None: ...
    async def arm(self) -> None: ...
    async def takeoff(self, altitude_m: float) -> None: ...
    async def start_offboard(self, initial: VelocitySetpoint) -> None: ...
    async def set_velocity(self, sp: VelocitySetpoint) -> None: ...
    async def hold(self) -> None: ...
    async def land(self) -> None: ...
    async def close(self) -> None: ...
    def start_watchdog(self, timeout_s: float) -> None: ...
    def feed_watchdog(self) -> None: ...
    def stop_watchdog(self) -> None: ...
    def states(self) -> AsyncIterator[StateSample]: ...
    def attitudes(self) -> AsyncIterator[AttitudeSample]: ...
    def batteries(self) -> AsyncIterator[BatterySample]: ...
    def statuses(self) -> AsyncIterator[StatusSample]: ...
    def status_texts(self) -> AsyncIterator[StatusText]: ...
    def ranges(self) -> AsyncIterator[RangeSample]: ...
