"""Runtime assurance as plain objects that turn observations into mission events:

- `RuleMonitors`: the online STL monitors of the rules in force on every monitor sample (the
  record's robustness columns) and, beside them, *trigger* monitors restarted with every new
  route, so a violation or a bound under the margin triggers a replan once per route and
  again after each replan (a `G[0,inf]` verdict never changes back by itself).
- `rescreen`: the rest of the route re-screened on a snapshot of the belief (pure; the
  runtime runs it off the event loop).
- `ClearanceGuard`: the obstacle buffer of the rules in force on every setpoint.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .control import clearance_guard
from .estimation import Estimate
from .link import VelocitySetpoint
from .logs import get_logger
from .mapping.costmap import CostMap
from .mission import RulePredicted, RuleViolated
from .planning.route import HiddenSigns, Route, out_of_buffer
from .planning.screening import commit_problems, judge
from .rules import ModeRules
from .signals import MapView, held_labels, params_for, signals_along
from .stl import OnlineMonitor, Verdict

log = get_logger("assurance")


@dataclass(frozen=True)
class MonitorParams:
    dt_s: float
    margin: float  # an online upper bound below this is a predicted violation
    ranges: Mapping[str, tuple[float, float]]


class RuleMonitors:
    """Monitors of one mode's rules: the record's (whole mode) and the triggers' (per route)."""

    def __init__(self, mode: ModeRules, params: MonitorParams) -> None:
        self.mode = mode
        self.p = params
        specs = (*mode.specs, *mode.soft)
        self.record = {s.rule_id: self._new(s.formula) for s in specs}
        # hard rules whose breach a new route can help (the speed limit is the shield's and
        # governor's to keep: a new route would not change it, so it is logged, not replanned)
        self._hard = tuple(
            s for s in mode.specs if "speed_limit_kph" not in s.params and s.kind != "soft"
        )
        self.triggers: dict[str, OnlineMonitor] = {}
        self._fired: set[str] = set()
        self.violations: list[tuple[str, float]] = []  # (rule, value) newly violated

    def _new(self, formula: Any) -> OnlineMonitor:
        return OnlineMonitor(formula, self.p.dt_s, self.p.ranges)

    def rearm(self) -> None:
        """A new route flies from now: triggers judge the flight from here on."""
        self.triggers = {s.rule_id: self._new(s.formula) for s in self._hard}
        self._fired = set()

    def disarm(self) -> None:
        self.triggers = {}

    def update(
        self, sig: Mapping[str, float]
    ) -> tuple[dict[str, Verdict], list[RuleViolated | RulePredicted]]:
        verdicts: dict[str, Verdict] = {}
        for rid, mon in self.record.items():
            before = mon.verdict.status
            v = mon.update(sig)
            verdicts[rid] = v
            if v.status == "violated" and before != "violated":
                self.violations.append((rid, v.upper))
        events: list[RuleViolated | RulePredicted] = []
        for rid, mon in self.triggers.items():
            v = mon.update(sig)
            if rid in self._fired:
                continue
            if v.status == "violated":
                self._fired.add(rid)
                events.append(RuleViolated(rid, v.upper))
            elif v.status == "undecided" and v.upper < self.p.margin:
                self._fired.add(rid)
                events.append(RulePredicted(rid, v.upper))
        return verdicts, events

    def finish(self) -> dict[str, float]:
        return {rid: (m.finish() if m.samples else math.nan) for rid, m in self.record.items()}


def rescreen(
    route: Route,
    t_rel_s: float,
    view: MapView,
    cmap: CostMap,
    mode: ModeRules,
    served: list[tuple[float, float]],
    signs_planned: tuple[tuple[float, float], ...],
    screen: bool,
    history: Mapping[str, np.ndarray] | None = None,
    commit_m: float = 0.0,
) -> str | None:
    """Why the rest of `route` from `t_rel_s` is no longer safe on the belief (None: it is).

    Pure: `view` and `cmap` are snapshots; stop signs are matched by position. A route
    screened without the history (`Route.history_lost`) is re-screened without it too: with
    it, the lost obligation failed every re-screening, and a PX4 flight hovered 36 s on the
    sidewalk re-planning the same route (R3 broken by the whole hover)."""
    if route.history_lost:
        history = None
    traj = route.trajectory
    k = int(np.searchsorted(traj.t_s, t_rel_s))
    if k >= len(traj.t_s) - 2:
        return None
    ahead = traj.pos_ne_m[k:]
    free = np.isfinite(cmap.cost_at(ahead[:, 0], ahead[:, 1]))
    if route.escape and not free[0]:
        free = free[int(np.argmax(free)) :] if free.any() else free[:0]  # leaving the buffer
    if not free.all():
        return "a newly seen obstacle buffer blocks the route"
    if not screen:
        return None  # the unscreened baseline flies its route as planned
    hidden = HiddenSigns(view, served, 1.5)
    if new_signs(hidden.stop_signs, signs_planned):
        return "a stop sign came into view"
    if stale_stops(traj, t_rel_s, hidden.stop_signs):
        return "a stop sign's mapped position moved away from its stop"
    rest = dataclasses.replace(
        traj,
        t_s=traj.t_s[k:] - traj.t_s[k],
        pos_ne_m=ahead,
        vel_ne_m_s=traj.vel_ne_m_s[k:],
        stops=(),
    )
    sig = signals_along(rest, hidden, params_for(mode.stopped_kph, optimistic=True))
    if route.escape:
        sig = out_of_buffer(sig, mode.clearance_m)
    dt = float(traj.t_s[1] - traj.t_s[0]) if len(traj.t_s) > 1 else 0.1
    for s in mode.specs:
        rho, _ = judge(s.screened, sig, dt, history)
        if rho < 0:
            return f"the rest of the route would violate {s.rule_id} ({rho:.2f})"

    def pessimistic(tr: Any, opt: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return held_labels(tr, hidden, opt)

    specs = [s for s in mode.specs if s.kind in ("hard", "map")]
    for problem in commit_problems(specs, rest, sig, pessimistic, commit_m, dt, history):
        return f"the route is about to commit to {problem.rule_id} ({problem.robustness:.2f})"
    return None


SAME_SIGN_M = 1.0  # a mapped sign's position jitters by a cell or two between frames
# a stop planned within 0.5 m of its sign (`stops_at_signs`) that is now farther than this
# from the sign as mapped: the pause would not count as at the sign (rule 4.2's 1 m, less
# the estimate's drift in a pause)
MOVED_STOP_M = 0.8


def stale_stops(traj: Any, t_rel_s: float, signs: Any) -> list[tuple[float, float]]:
    """The stop points still ahead (their pause not begun) whose sign, as mapped now, has
    moved more than `MOVED_STOP_M` from them. A sign's mapped position moved 0.8 m between
    the plan and the pause of a real-PX4 flight; the vehicle paused 1.2-1.5 m from it, the
    belief never counted the sign served, and a later replan planned a second stop behind
    the vehicle, creeping on the sidewalk for 8 s (R3 broken on SIH's truth)."""
    pts = np.asarray(list(signs), float).reshape(-1, 2)
    if not len(pts):
        return []
    out = []
    for a, _ in traj.stops:
        if a <= t_rel_s:
            continue
        p = traj.sample(a)[0]
        d = np.hypot(*(pts - p).T)
        k = int(np.argmin(d))
        if MOVED_STOP_M < d[k] <= SAME_SIGN_M + MOVED_STOP_M:  # its sign, moved (not another)
            out.append((float(p[0]), float(p[1])))
    return out


def new_signs(signs: Any, planned: tuple[tuple[float, float], ...]) -> list[tuple[float, float]]:
    """Stop signs by identity (position): those farther than `SAME_SIGN_M` from every sign
    the route was planned with, so a new sign is noticed even when another left the view."""
    return [
        (n, e) for n, e in signs if all(math.hypot(n - a, e - b) > SAME_SIGN_M for a, b in planned)
    ]


class ClearanceGuard:
    """The obstacle buffer of the rules in force, enforced on every setpoint (the planner
    keeps a larger one, so in normal flight this never acts)."""

    def __init__(self, cmap: CostMap, clearance_m: float) -> None:
        self.cmap = cmap
        self.clearance_m = clearance_m
        self.events = 0

    def __call__(self, est: Estimate, sp: VelocitySetpoint) -> VelocitySetpoint:
        n, e = est.pos_ned_m[0], est.pos_ned_m[1]
        cm = self.cmap
        d0 = cm.dist_o_point(n, e)
        if not math.isfinite(d0) or d0 > self.clearance_m + 1.0:
            return sp  # nothing near: the common case, one lookup
        h = cm.spec.resolution_m
        d = cm.dist_o_at(np.array([n, n + h, n - h, n, n]), np.array([e, e, e, e + h, e - h]))
        grad = ((d[1] - d[2]) / (2 * h), (d[3] - d[4]) / (2 * h))
        out, changed = clearance_guard(sp, float(d[0]), grad, self.clearance_m)
        if changed:
            self.events += 1
            if self.events == 1 or self.events % 100 == 0:
                log.warning("clearance guard", dist_o_m=float(d[0]), events=self.events)
        return out
