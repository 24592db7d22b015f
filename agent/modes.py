"""Mode manager (pure): decides when the agent leaves `normal` for `low_battery`.

Automatic trigger from battery telemetry: a sample counts as low when it is below the
threshold, and the dwell (debounce) restarts only when a sample rises above
`threshold + hysteresis`, so a
noisy battery hovering around the threshold still switches once, after the dwell, and a
single spike down never does. PX4's own battery warning also triggers (at once). There is
no automatic return to `normal` in flight.

An operator may switch by command, but not relax: while the battery is low (the last sample
under the threshold, or PX4 warned), a switch away from `low_battery` is refused unless it
carries an override and overrides are allowed (`mqtt.allow_override`). An accepted override
is marked on its `ModeSwitch` (the runtime records it) and stops the automatic trigger from
undoing it until the battery reads above threshold + hysteresis again.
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
    override: bool = False  # an operator relaxed the mode while the battery was low


class ModeRequestRefused(ValueError):
    """An operator's switch that the battery state does not allow."""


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
        self._last_percent: float | None = None
        self._px4_warned = False
        self._overridden = False

    def battery(
        self, t_s: float, remaining_percent: float, px4_warning: bool = False
    ) -> ModeSwitch | None:
        if not math.isfinite(remaining_percent) or not 0.0 <= remaining_percent <= 100.0:
            return None  # rejected: not a charge (the caller logs it)
        if t_s < self._last_t:
            return None  # out of order
        self._last_t = t_s
        p = self.policy
        self._last_percent = remaining_percent
        self._px4_warned = self._px4_warned or (p.use_px4_warning and px4_warning)
        if remaining_percent > p.low_battery_percent + p.hysteresis_percent:
            self._overridden = False
        if self.mode != NORMAL or LOW_BATTERY not in self.modes or self._overridden:
            return None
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

    @property
    def battery_low(self) -> bool:
        """The last sample is under the threshold, or PX4 warned (it stays warned)."""
        last = self._last_percent
        return self._px4_warned or (last is not None and last < self.policy.low_battery_percent)

    def battery_state(self) -> dict[str, object]:
        return {"battery_percent": self._last_percent, "px4_warning": self._px4_warned}

    def request(
        self,
        t_s: float,
        mode: str,
        source: str,
        override: bool = False,
        allow_override: bool = False,
    ) -> ModeSwitch | None:
        """An operator's switch (already authenticated by the caller); `ModeRequestRefused`
        for one that would relax the low-battery mode while the battery is low."""
        if mode not in self.modes:
            raise ValueError(f"unknown mode {mode!r}; modes are {', '.join(self.modes)}")
        if mode == self.mode:
            return None
        relaxes = self.battery_low and mode != LOW_BATTERY
        if relaxes and not (override and allow_override):
            why = "PX4 warned" if self._px4_warned else f"{self._last_percent:.1f} %"
            how = (
                "send it with override: true"
                if allow_override
                else "overrides are not allowed (mqtt.allow_override)"
            )
            raise ModeRequestRefused(
                f"refused: the battery is low ({why}); {mode!r} would relax the rules; {how}"
            )
        reason = f"operator command ({source})" + (" override, battery low" if relaxes else "")
        sw = self._switch(t_s, mode, reason, t_s, override=relaxes)
        self._overridden = relaxes
        return sw

    def _switch(
        self, t_s: float, to: str, reason: str, crossing_t_s: float, override: bool = False
    ) -> ModeSwitch:
        sw = ModeSwitch(t_s, self.mode, to, reason, crossing_t_s, override)
        self.mode = to
        self._low_since = None
        self.history.append(sw)
        return sw
