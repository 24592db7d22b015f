"""Mission events: everything the mission reacts to, as small frozen values.

The shell's tasks produce them (telemetry, perception, monitors, planner, ground link, PX4's
status); safety-critical ones (mode switch, stale state, camera or perception lost, rule
violated, PX4 took control) are events, never flags a later step could clear.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Preflight:
    """Connected and healthy: what PX4 reports about the vehicle before the agent acts."""

    armed: bool
    in_air: bool
    resume_airborne: bool = False  # the operator allows taking over an airborne vehicle


@dataclass(frozen=True)
class Airborne:
    """At altitude, in offboard, setpoints flowing (after StartFlight or TakeOver)."""


@dataclass(frozen=True)
class TakeoffFailed:
    """Arming, take-off or entering offboard failed."""

    error: str


@dataclass(frozen=True)
class ModeSwitchRequested:
    to_mode: str
    reason: str
    trigger_t_s: float
    crossing_t_s: float | None = None  # when the condition first held (battery crossing)


@dataclass(frozen=True)
class CameraLost:
    age_s: float


@dataclass(frozen=True)
class CameraBack:
    gap_s: float


@dataclass(frozen=True)
class PerceptionFailed:
    error: str


@dataclass(frozen=True)
class PerceptionOk:
    """A frame was segmented and fused into the map."""


@dataclass(frozen=True)
class EstimateStale:
    age_s: float


@dataclass(frozen=True)
class EstimateFresh:
    pass


@dataclass(frozen=True)
class RuleViolated:
    rule_id: str
    value: float


@dataclass(frozen=True)
class RulePredicted:
    rule_id: str
    value: float


@dataclass(frozen=True)
class RouteBlocked:
    reason: str


@dataclass(frozen=True)
class PlanReady:
    plan_id: int
    mode: str
    route: Any  # agent.planning.route.Route (opaque here)


@dataclass(frozen=True)
class PlanFailed:
    plan_id: int
    error: str


@dataclass(frozen=True)
class Command:
    """A validated, authorised operator command: hold, resume, land or goal."""

    cmd: str
    goal_ne_m: tuple[float, float] | None = None


@dataclass(frozen=True)
class PX4TookControl:
    flight_mode: str
    reason: str


@dataclass(frozen=True)
class AtGoal:
    """The route flown to its end, within the arrival distance of the goal."""


@dataclass(frozen=True)
class RouteEnded:
    """The route flown to its end, but `off_m` from the goal."""

    off_m: float


@dataclass(frozen=True)
class Landed:
    """PX4 reports the vehicle landed or disarmed."""

    detail: str


@dataclass(frozen=True)
class TaskFailed:
    task: str
    restarts: int
    error: str


@dataclass(frozen=True)
class EnergyShort:
    """At the active limits the goal is further than the battery lasts to PX4's critical
    level (with the reserve)."""

    need_s: float
    have_s: float


@dataclass(frozen=True)
class Tick:
    pass


Event = (
    Preflight
    | Airborne
    | TakeoffFailed
    | ModeSwitchRequested
    | CameraLost
    | CameraBack
    | PerceptionFailed
    | PerceptionOk
    | EstimateStale
    | EstimateFresh
    | RuleViolated
    | RulePredicted
    | RouteBlocked
    | PlanReady
    | PlanFailed
    | Command
    | PX4TookControl
    | AtGoal
    | RouteEnded
    | Landed
    | TaskFailed
    | EnergyShort
    | Tick
)
