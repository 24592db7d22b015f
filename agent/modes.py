"""Mode manager (pure): decides when the agent leaves `normal` for `low_battery`.

Automatic trigger from battery telemetry: a sample counts as low when it is below the
threshold, and the dwell (debounce) restarts only when a sample rises above
`threshold + hysteresis`, so a
noisy battery hovering around the threshold still switches once, after the dwell, and a
single spike down never does. PX4's own battery warning also triggers (at once). There is
no automatic return to `normal` in flight; an operator may switch either way by command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

NORMAL = "normal"
LOW_BATTERY = "low_battery"


@dataclass(frozen=True)
class ModeSwitch:
    t_s: float  # when the decision was taken (the trigger)
    from_mode: str
    to_mode: str
    reason: str
    crossing_t_s: float  # when the condition first held (threshold crossing; = t_s if manual)


@dataclass(frozen=True)
class ModePolicy:
    low_battery_percent: float = 30.0
    dwell_s: float = 2.0
    hysteresis_percent: float = 2.0
    use_px4_warning: bool = True


class ModeManager:
    """Feed battery samples in time order with `battery(...)`; operator requests with
    `request(...)`. Each returns a `ModeSwitch` when the mode changes, else None."""

    def __init__(self, modes: tuple[str, ...], policy: ModePolicy, initial: str = NORMAL) -> None:
        if initial not in modes:
            raise ValueError(f"initial mode {initial!r} is not one of {modes}")
        self.modes = modes
        self.policy = policy
        self.mode = initial
        self.history: list[ModeSwitch] = []
        self._low_since: float | None = None
        self._last_t = -math.inf

    def battery(
        self, t_s: float, remaining_percent: float, px4_warning: bool = False
    ) -> ModeSwitch | None:
        if not math.isfinite(remaining_percent) or not 0.0 <= remaining_percent <= 100.0:
            return None  # rejected: not a charge (the caller logs it)
        if t_s < self._last_t:
            return None  # out of order
        self._last_t = t_s
        if self.mode != NORMAL or LOW_BATTERY not in self.modes:
            return None
        p = self.policy
        if p.use_px4_warning and px4_warning:
            return self._switch(t_s, LOW_BATTERY, "PX4 battery warning", t_s)
        if remaining_percent < p.low_battery_percent:
            if self._low_since is None:
                self._low_since = t_s
            if t_s - self._low_since >= p.dwell_s:
                reason = (
                    f"battery {remaining_percent:.1f} % below {p.low_battery_percent:g} % "
                    f"for {t_s - self._low_since:.1f} s"
                )
                return self._switch(t_s, LOW_BATTERY, reason, self._low_since)
        elif remaining_percent > p.low_battery_percent + p.hysteresis_percent:
            self._low_since = None
        return None

    def request(self, t_s: float, mode: str, source: str) -> ModeSwitch | None:
        """An operator's switch (already authenticated by the caller)."""
        if mode not in self.modes:
            raise ValueError(f"unknown mode {mode!r}; modes are {', '.join(self.modes)}")
        if mode == self.mode:
            return None
        return self._switch(t_s, mode, f"operator command ({source})", t_s)

    def _switch(self, t_s: float, to: str, reason: str, crossing_t_s: float) -> ModeSwitch:
        sw = ModeSwitch(t_s, self.mode, to, reason, crossing_t_s)
        self.mode = to
        self._low_since = None
        self.history.append(sw)
        return sw
