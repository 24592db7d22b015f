"""Battery model: capacity, draw rising with speed, voltage sag, charge state, PX4 levels."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class BatteryParams:
    capacity_mah: float = 5000.0
    cells: int = 4
    hover_current_a: float = 18.0
    current_per_speed2_a: float = 0.6  # extra amps per (m/s)^2 of ground speed
    internal_resistance_ohm: float = 0.02
    drain_factor: float = 1.0  # > 1 drains faster, for short scenarios
    start_percent: float = 100.0
    noise_percent: float = 0.0  # std of the reported percentage
    low_percent: float = 15.0  # PX4 BAT_LOW_THR
    critical_percent: float = 7.0  # BAT_CRIT_THR
    emergency_percent: float = 5.0  # BAT_EMERGEN_THR


class Battery:
    """State of charge integrates current; PX4 SITL reports whole percent."""

    def __init__(self, p: BatteryParams) -> None:
        self.p = p
        self.consumed_mah = p.capacity_mah * (1.0 - p.start_percent / 100.0)
        self.current_a = 0.0

    @property
    def fraction(self) -> float:
        return max(0.0, 1.0 - self.consumed_mah / self.p.capacity_mah)

    @property
    def percent(self) -> float:
        return 100.0 * self.fraction

    @property
    def voltage_v(self) -> float:
        open_circuit = self.p.cells * (3.5 + 0.7 * self.fraction)
        return open_circuit - self.p.internal_resistance_ohm * self.current_a

    def step(self, dt_s: float, armed: bool, speed_m_s: float) -> None:
        self.current_a = (
            self.p.hover_current_a + self.p.current_per_speed2_a * speed_m_s**2 if armed else 0.5
        )
        drain = self.current_a * dt_s / 3.6 * self.p.drain_factor  # mAh
        self.consumed_mah = min(self.p.capacity_mah, self.consumed_mah + drain)

    def charge_state(self) -> int:
        """MAV_BATTERY_CHARGE_STATE: OK 1, LOW 2, CRITICAL 3, EMERGENCY 4."""
        pct = self.percent
        if pct <= self.p.emergency_percent:
            return 4
        if pct <= self.p.critical_percent:
            return 3
        if pct <= self.p.low_percent:
            return 2
        return 1
