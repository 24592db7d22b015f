"""PX4's flight modes as they appear on the wire: custom_mode = main << 16 | sub << 24."""

from __future__ import annotations

from enum import Enum


class Px4Mode(Enum):
    """(main mode, sub mode) of the PX4 modes the simulated vehicle implements."""

    MANUAL = (1, 0)
    POSCTL = (3, 0)
    HOLD = (4, 3)  # AUTO / LOITER
    TAKEOFF = (4, 2)
    LAND = (4, 6)
    RTL = (4, 5)
    OFFBOARD = (6, 0)

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (main << 16) | (sub << 24)

    @classmethod
    def from_main_sub(cls, main: int, sub: int) -> Px4Mode | None:
        for m in cls:
            m_main, m_sub = m.value
            if m_main == main and (main != 4 or m_sub == sub):
                return m
        return None


MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
