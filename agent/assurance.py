"""Runtime assurance, as a part of the agent (`agent.runtime.Agent` mixes it in): the online
STL monitors of the active mode on every monitor sample (violations and predicted
violations of hard rules trigger a replan; the speed rule is the shield's), the flight
record's sample rows, the re-screening of the rest of the route as the map grows, and the
clearance guard every setpoint passes.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from .config import AgentConfig
from .control import Shield, clearance_guard
from .evaluation.record import STATUS_CODES, Recorder
from .logs import get_logger
from .pilot import Pilot
from .planning.route import HiddenSigns, Route, out_of_buffer
from .rules import RuleSet
from .signals import SIGNAL_NAMES as SIGNALS
from .signals import MapView, SignalDeriver, signals_along
from .stl import OnlineMonitor, robustness
from .world_model import WorldModel

log = get_logger("assurance")


class Assurance:
    """State it reads and writes lives on the agent; declared here for the type checker."""

    cfg: AgentConfig
    rules: RuleSet
    pilot: Pilot
    shield: Shield
    world: WorldModel
    deriver: SignalDeriver
    true_deriver: SignalDeriver | None
    truth: MapView | None
    true_state: Callable[[], tuple[float, float, float, float, float, float]] | None
    recorder: Recorder | None
    groundlink: Any
    opt: Any
    outcome: Any
    clock: Any
    mode_name: str
    phase: str
    monitoring: bool
    monitors: dict[str, OnlineMonitor]
    route: Route | None
    reasons: list[str]
    interrupt: asyncio.Event
    fault_injector: Callable[[str], None] | None
    guard_events: int
    _statuses: dict[str, str]
    _hard: set[str]
    _predicted: set[str]
    _rule_ids: list[str]
    _battery_pct: float
    _signs_planned: int

    if TYPE_CHECKING:  # the agent's methods this part calls

        def event(self, kind: str, **fields: Any) -> None: ...

        def _maybe_start_mode(self, dist_o_m: float) -> None: ...

    # -- monitors --------------------------------------------------------------------------
    def _start_monitors(self) -> None:
        mode = self.rules.modes[self.mode_name]
        ranges = self.rules.signal_ranges
        self.monitors = {
            s.rule_id: OnlineMonitor(s.formula, self.cfg.rates.monitor_dt_s, ranges)
            for s in (*mode.specs, *mode.soft)
        }
        self._hard = {s.rule_id for s in mode.specs}
        self._statuses = dict.fromkeys(self.monitors, "undecided")
        self._predicted = set()

    def _finish_monitors(self) -> None:
        if not self.monitors:
            return
        final = {rid: (m.finish() if m.samples else math.nan) for rid, m in self.monitors.items()}
        self.event("monitors_finished", mode=self.mode_name, robustness=final)
        self.monitors = {}

    def _monitor_step(self) -> None:
        est = self.pilot.estimate()
        n, e, d = est.pos_ned_m
        vn, ve, vd = est.vel_ned_m_s
        sig = self.deriver.step(n, e, vn, ve)
        self._maybe_start_mode(sig["dist_o_m"])
        verdicts = {}
        for rid, mon in self.monitors.items():
            v = mon.update(sig)
            verdicts[rid] = v
            prev = self._statuses[rid]
            if v.status != prev:
                self._statuses[rid] = v.status
                if v.status == "violated":
                    self._on_violation(rid, v.upper, predicted=False)
            if (
                v.status == "undecided"
                and v.upper < self.opt.assurance_margin
                and rid not in self._predicted
            ):
                self._predicted.add(rid)
                self._on_violation(rid, v.upper, predicted=True)
        if self.recorder is not None:
            self._record_sample(est.t_s, (n, e, d, vn, ve, vd), sig, verdicts)
        if self.groundlink is not None:
            self.groundlink.publish_state(
                {
                    "t_s": est.t_s,
                    "mode": self.mode_name,
                    "phase": self.phase,
                    "north_m": n,
                    "east_m": e,
                    "down_m": d,
                    "speed_kph": sig["speed_kph"],
                },
                {
                    rid: {"lower": v.lower, "upper": v.upper, "status": v.status}
                    for rid, v in verdicts.items()
                },
            )

    def _on_violation(self, rid: str, value: float, predicted: bool) -> None:
        hard = rid in self._hard
        self.event(
            "predicted_violation" if predicted else "violation",
            rule=rid,
            mode=self.mode_name,
            value=value,
            hard=hard,
        )
        speed_rule = "speed_limit_kph" in self.rules.modes[self.mode_name].spec(rid).params
        if hard and self.phase == "fly" and not speed_rule:
            # (the speed limit is the shield's and governor's to keep: a new route would not
            # change it, so a speed violation is logged as the fault it is)
            what = "heading below margin" if predicted else "violated"
            self.reasons.append(f"rule {rid} {what} ({value:.2f})")
            self.interrupt.set()

    def _record_sample(
        self,
        t_s: float,
        state: tuple[float, ...],
        sig: dict[str, float],
        verdicts: dict[str, Any],
    ) -> None:
        rec = self.recorder
        assert rec is not None
        row: list[float] = [
            t_s,
            rec.code("mode", self.mode_name),
            rec.code("phase", self.phase),
            *state,
            *(sig.get(s, math.nan) for s in SIGNALS),
        ]
        if self.true_state is not None:
            ts = self.true_state()
            row += ts
            if self.true_deriver is not None:
                tsig = self.true_deriver.step(ts[0], ts[1], ts[3], ts[4])
                row += [tsig.get(s, math.nan) for s in SIGNALS]
        elif self.truth is not None:
            row += [math.nan] * len(SIGNALS)
        last = self.shield.last
        row += [self._battery_pct, last.north_m_s, last.east_m_s, last.down_m_s]
        for rid in self._rule_ids:
            v = verdicts.get(rid)
            if v is None:
                row += [math.nan, math.nan, math.nan]
            else:
                row += [v.lower, v.upper, float(STATUS_CODES.index(v.status))]
        rec.sample(t_s, row)

    async def _monitor(self) -> None:
        dt = self.cfg.rates.monitor_dt_s
        next_t = self.clock.now()
        while True:
            next_t += dt
            await self.clock.sleep(max(0.0, next_t - self.clock.now()))
            if self.fault_injector is not None:
                self.fault_injector("monitor")
            if self.monitoring and self.pilot.estimator.ready:
                self._monitor_step()

    def _rescreen(self) -> None:
        """Runtime assurance on the map as it grows: the rest of the route, re-screened."""
        route = self.route
        if route is None or self.phase != "fly" or self.interrupt.is_set():
            return
        traj = route.trajectory
        t_rel = self.clock.now() - self.pilot.traj_t0
        k = int(np.searchsorted(traj.t_s, t_rel))
        if k >= len(traj.t_s) - 2:
            return
        ahead = traj.pos_ne_m[k:]
        free = np.isfinite(self.world.cmap.cost_at(ahead[:, 0], ahead[:, 1]))
        if route.escape and not free[0]:
            free = free[int(np.argmax(free)) :] if free.any() else free[:0]  # leaving the buffer
        if not free.all():
            self.reasons.append("a newly seen obstacle buffer blocks the route")
            self.interrupt.set()
            return
        rest = dataclasses.replace(
            traj,
            t_s=traj.t_s[k:] - traj.t_s[k],
            pos_ne_m=ahead,
            vel_ne_m_s=traj.vel_ne_m_s[k:],
            stops=(),
        )
        view = HiddenSigns(self.world.view, self.deriver.served, 1.5)
        if not self.cfg.planning.screen:
            return  # the unscreened baseline flies its route as planned
        if len(view.stop_signs) > self._signs_planned:
            self.reasons.append("a stop sign came into view")
            self.interrupt.set()
            return
        sig = signals_along(rest, view)
        if route.escape:
            sig = out_of_buffer(sig, self.world.mode.clearance_m)
        for s in self.world.mode.specs:
            rho = float(robustness(s.formula, sig, traj_dt(traj))[0])
            if rho < 0:
                self.reasons.append(f"the rest of the route would violate {s.rule_id} ({rho:.2f})")
                self.interrupt.set()
                return

    def _clearance_guard(self, est: Any, sp: Any) -> Any:
        """The obstacle buffer of the rules in force, enforced on every setpoint (the
        planner keeps a larger one, so in normal flight this never acts)."""
        n, e = est.pos_ned_m[0], est.pos_ned_m[1]
        cm = self.world.cmap
        clearance = self.rules.modes[self.mode_name].clearance_m
        d0 = float(cm.dist_o_at(np.array([n]), np.array([e]))[0])
        if not math.isfinite(d0) or d0 > clearance + 1.0:
            return sp  # nothing near: the common case, one lookup
        h = cm.spec.resolution_m
        d = cm.dist_o_at(np.array([n, n + h, n - h, n, n]), np.array([e, e, e, e + h, e - h]))
        grad = ((d[1] - d[2]) / (2 * h), (d[3] - d[4]) / (2 * h))
        out, changed = clearance_guard(sp, float(d[0]), grad, clearance)
        if changed:
            self.guard_events += 1
            if self.guard_events == 1 or self.guard_events % 100 == 0:
                log.warning("clearance guard", dist_o_m=float(d[0]), events=self.guard_events)
        return out


def traj_dt(traj: Any) -> float:
    return float(traj.t_s[1] - traj.t_s[0]) if len(traj.t_s) > 1 else 0.1
