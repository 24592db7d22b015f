"""Mission actions: what the shell must do, as small frozen values, in the order given.

Control actions (Hover, Fly, PX4Hold, Land) say what the vehicle is commanded from now on;
the machine emits one whenever the control it selects changes, by precedence.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any


@dataclass(frozen=True)
class StartFlight:
    """Arm, take off, enter offboard (only ever for a vehicle disarmed on the ground)."""

    reason: str


@dataclass(frozen=True)
class TakeOver:
    """Enter offboard holding where the airborne vehicle is (`--resume-airborne`)."""

    reason: str


@dataclass(frozen=True)
class Hover:
    """Hold position in offboard (through the stale-estimate guard)."""

    reason: str


@dataclass(frozen=True)
class Fly:
    plan_id: int
    route: Any


@dataclass(frozen=True)
class PX4Hold:
    """Stop commanding and put PX4 in HOLD: its own estimator holds the vehicle."""

    reason: str


@dataclass(frozen=True)
class ResumeOffboard:
    """Re-enter offboard after a PX4 hold (the state is fresh again)."""

    reason: str


@dataclass(frozen=True)
class Plan:
    plan_id: int
    reason: str
    mode: str
    deadline_s: float
    carry_on: bool  # keep flying the current route while planning (it is still safe)


@dataclass(frozen=True)
class SwitchMode:
    from_mode: str
    to_mode: str
    reason: str
    trigger_t_s: float
    crossing_t_s: float


@dataclass(frozen=True)
class Land:
    reason: str


@dataclass(frozen=True)
class Publish:
    """An event for the log, the record and the ground link."""

    kind: str
    fields: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Finish:
    goal_reached: bool
    reason: str
    ok: bool  # the process may exit 0


Action = (
    StartFlight
    | TakeOver
    | Hover
    | Fly
    | PX4Hold
    | ResumeOffboard
    | Plan
    | SwitchMode
    | Land
    | Publish
    | Finish
)
