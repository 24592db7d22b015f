"""One planning round as the runtime does it (pure): the active mode's cost map and belief
-> a screened, time-parameterised route from the current position to the goal.

The planner is the runtime's persistent RRT-X (`TreePlanner`, given the whole map: the tree
is repaired from round to round) or the 16-connected grid planner, for which the problem is
cropped to the box around start and goal plus a margin (its time grows with the area, the
route rarely needs more). The path is given full stops at the stop signs not yet served, and
screened against the mode's hard specs (`Screener`: segment repair, escalation, typed
failure). A start inside the buffer (the vehicle was near an obstacle when the buffer grew,
e.g. at a mode switch) first escapes straight to the nearest free cell.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from ..rules import ModeRules
from ..signals import MapView, SignalParams, held_labels, params_for, signals_along
from .grid_planner import GridPlanner
from .problem import Planner, Problem, StartInLethal, crop
from .screening import Screener, ScreeningFailed, ScreeningResult
from .trajectory import Creep, Trajectory, parameterise, stops_at_signs


@dataclass(frozen=True)
class RouteSettings:
    speed_m_s: float
    down_m: float
    accel_m_s2: float = 0.5
    dt_s: float = 0.1
    crop_margin_m: float = 15.0
    pause_margin_s: float = 0.5
    # a route stops at every mapped sign it passes within this distance: rule 4.1's 3 m plus
    # the mapped sign's position error (up to ~0.6 m off the true one). Routes through the
    # hedge gap passed 2.7 m from the true sign and 3.1-3.4 m from the mapped one, unstopped
    # (R4.1 on the truth, campaign seeds 100 and 129). Only the planned stops use it: the
    # belief's `stop_obs` stays at the rule's 3 m, so a hover 3-4 m from a sign asks nothing
    # of PX4's hover speed (the reverted range margin, commit ec76d2c)
    stop_approach_m: float = 4.0
    # a stop's approach within this distance of its sign never speeds up again once slow
    # (`trajectory.Creep`): rule 4.2's 1 m, the mapped sign's error (~0.6 m) and PX4's
    # estimate error (0.4 m between PX4's belief and SIH's truth at the sign in that flight)
    creep_zone_m: float = 2.0
    escape_max_m: float = 3.0
    initial_vel_ne_m_s: tuple[float, float] = (0.0, 0.0)  # the vehicle's velocity at the start
    # the rest of a stop-sign pause the vehicle is in (it stopped at a sign, which served it,
    # and a replan came before the pause was over): the route starts by finishing it
    initial_pause_s: float = 0.0
    # how long after a cell is seen the route may change (re-screening, replan lead): with
    # the braking distance, how far ahead every route must run over seen cells
    reaction_s: float = 0.6


@dataclass(frozen=True)
class Route:
    trajectory: Trajectory
    path: np.ndarray
    stops: tuple[tuple[int, float], ...]
    screening: ScreeningResult
    escape: bool  # the route starts by leaving the buffer
    # screened from its start on, without the flight's history: an obligation flown before
    # it could no longer be met (re-screening must then judge it the same way)
    history_lost: bool = False


class HiddenSigns:
    """A map view without the stop signs already served (they ask for no second stop)."""

    def __init__(self, view: MapView, served: Sequence[tuple[float, float]], radius_m: float):
        self.view = view
        self._signs = [
            s
            for s in view.stop_signs
            if all(math.hypot(s[0] - a, s[1] - b) > radius_m for a, b in served)
        ]

    def dist_o_m(self, north_m: float, east_m: float) -> float:
        return self.view.dist_o_m(north_m, east_m)

    def label_probability(self, label: str, north_m: float, east_m: float) -> float:
        return self.view.label_probability(label, north_m, east_m)

    def __getattr__(self, name: str) -> object:
        """Everything else of the wrapped view (`seen`, where it has it): `signals` and the
        screener ask for it with getattr, and a wrapper that hid it hid every unseen cell."""
        return getattr(self.__dict__["view"], name)

    @property
    def stop_signs(self) -> Sequence[tuple[float, float]]:
        return self._signs


def pause_s(mode: ModeRules) -> float:
    """The longest stop any of the mode's rules asks for (rule 4.2's `pause_s`)."""
    return max((float(s.params["pause_s"]) for s in mode.specs if "pause_s" in s.params), default=0)


def out_of_buffer(sig: dict[str, np.ndarray], clearance_m: float) -> dict[str, np.ndarray]:
    """The predicted signals from the moment the vehicle is out of the obstacle buffer: a
    route that starts by leaving it (after a mode switch grew the buffer) is judged by the
    mode's rules from then on, as the runtime applies them in flight."""
    out = np.flatnonzero(sig["dist_o_m"] >= clearance_m)
    k = int(out[0]) if len(out) else len(sig["dist_o_m"]) - 1
    return {name: v[k:] for name, v in sig.items()}


def nearest_free(problem: Problem, max_m: float) -> tuple[float, float] | None:
    """Centre of the free cell nearest to the start, within `max_m`."""
    i, j = problem.cell(problem.start_ne_m)
    if not problem.inside(i, j):
        return None
    free = np.isfinite(problem.cost)
    if not free.any():
        return None
    dist, (ii, jj) = ndimage.distance_transform_edt(~free, return_indices=True)
    if dist[i, j] * problem.resolution_m > max_m:
        return None
    return problem.centre(int(ii[i, j]), int(jj[i, j]))


# a creep is a third of `stopped` and "slow" 1.5 x `stopped`. PX4 holds its estimate at the
# command while the truth flies the command minus the estimate's error: up to ~1 km/h on
# our vehicle fitted to SIH (0.115 m/s RMS per axis). At half of `stopped` (0.75 km/h) the
# truth crept at 1.0-1.5 km/h and broke R4.2 in one of four approaches
# (tests/flight/test_stop_creep.py). Under 0.1 m/s (`stopped` under 1.08 km/h: our
# simulated vehicle's 0.2 km/h) a creep is too slow to fly, and a vehicle that holds such a
# `stopped` to its estimate is past it within millimetres of moving off: no creep there
# (its flights are unchanged)
CREEP_OF_STOPPED = 1 / 3
SLOW_OF_STOPPED = 1.5
MIN_CREEP_M_S = 0.1


def creep_for(mode: ModeRules, signs: Sequence[tuple[float, float]], zone_m: float) -> Creep | None:
    """The creep to the mode's stop-sign stops (None where `stopped` is too low for one)."""
    stopped_m_s = mode.stopped_kph / 3.6
    speed = CREEP_OF_STOPPED * stopped_m_s
    if speed < MIN_CREEP_M_S or not signs:
        return None
    signs_ne_m = tuple((float(a), float(b)) for a, b in signs)
    # the departure creeps for the rule's pause: a truth that reached the ring late in the
    # pause (the estimate drifted) still has its 3 s under `stopped`
    depart_m = speed * pause_s(mode)
    # the zone is the ring plus the offsets the truth may have (mapped sign, estimate), so
    # the departure creeps wherever the truth could first reach the ring (`Creep`)
    ring_m = SignalParams().at_stop_m
    error_m = max(0.0, zone_m - ring_m)
    slow = SLOW_OF_STOPPED * stopped_m_s
    return Creep(signs_ne_m, zone_m, speed, slow, depart_m, ring_m, error_m)


def commit_distance_m(settings: RouteSettings) -> float:
    """How far ahead a route commits the vehicle: its braking distance at the route speed
    plus the distance flown in the reaction time (`screening.commit_problems`)."""
    v = settings.speed_m_s
    return v * v / (2 * settings.accel_m_s2) + v * settings.reaction_s


def plan_route(
    cost: np.ndarray,
    resolution_m: float,
    origin_ne_m: tuple[float, float],
    view: MapView,
    mode: ModeRules,
    start_ne_m: tuple[float, float],
    goal_ne_m: tuple[float, float],
    settings: RouteSettings,
    served_signs: Sequence[tuple[float, float]] = (),
    planner: Planner | None = None,
    screen: bool = True,
    history: Mapping[str, np.ndarray] | None = None,
) -> Route:
    """Plan, add the stops, screen; raises `PlanningError` subclasses (incl. ScreeningFailed).
    `history`: the belief's signals over the last seconds flown (`screening.judge`)."""
    planner = planner or GridPlanner(16)
    full = Problem(cost, resolution_m, origin_ne_m[0], origin_ne_m[1], start_ne_m, goal_ne_m)
    problem = (
        full
        if planner.whole_map
        else crop(full, np.array([start_ne_m, goal_ne_m], float), settings.crop_margin_m)
    )
    head: list[tuple[float, float]] = []
    i, j = problem.cell(start_ne_m)
    if problem.inside(i, j) and not np.isfinite(problem.cost[i, j]):
        free = nearest_free(problem, settings.escape_max_m)
        if free is None:
            raise StartInLethal(
                f"start {start_ne_m} is in the buffer and no free cell is within "
                f"{settings.escape_max_m} m"
            )
        head = [start_ne_m]
        problem = Problem(
            problem.cost,
            resolution_m,
            problem.origin_n_m,
            problem.origin_e_m,
            free,
            goal_ne_m,
        )
    # every sign, served ones included: a route that starts by finishing a pause at a served
    # sign (`initial_pause_s`) creeps off it too
    creep = creep_for(mode, view.stop_signs, settings.creep_zone_m)
    view = HiddenSigns(view, served_signs, 1.5)
    pause = pause_s(mode)
    stop_pause = pause + settings.pause_margin_s if pause > 0 else 0.0

    def with_stops(path: np.ndarray) -> tuple[np.ndarray, tuple[tuple[int, float], ...]]:
        p, stops = (
            stops_at_signs(path, list(view.stop_signs), stop_pause, settings.stop_approach_m)
            if stop_pause > 0
            else (path, ())
        )
        if settings.initial_pause_s > 0:
            first = max([settings.initial_pause_s] + [d for k, d in stops if k == 0])
            stops = ((0, first), *((k, d) for k, d in stops if k != 0))
        return p, stops

    def make(path: np.ndarray) -> Trajectory:
        full_path = np.concatenate([np.array(head, float).reshape(-1, 2), path])
        p, stops = with_stops(full_path)
        v0 = 0.0
        if len(p) > 1:
            d = p[1] - p[0]
            v0 = float(np.dot(settings.initial_vel_ne_m_s, d) / max(np.linalg.norm(d), 1e-9))
            v0 = min(max(v0, 0.0), settings.speed_m_s)  # never above the mode's route speed
        return parameterise(
            p,
            settings.speed_m_s,
            settings.accel_m_s2,
            settings.down_m,
            settings.dt_s,
            stops,
            initial_speed_m_s=v0,
            creep=creep,
        )

    sig_params = params_for(mode.stopped_kph, optimistic=True)

    def signals(tr: Trajectory) -> dict[str, np.ndarray]:
        sig = signals_along(tr, view, sig_params)
        return out_of_buffer(sig, mode.clearance_m) if head else sig

    def pessimistic(tr: Trajectory, sig: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return held_labels(tr, view, sig)

    def screener(past: Mapping[str, np.ndarray] | None) -> Screener:
        return Screener(
            mode.specs if screen else (), signals, make, settings.dt_s, history=past,
            pessimistic=pessimistic, commit_m=commit_distance_m(settings),
        )  # fmt: skip

    lost = False
    try:
        result = screener(history).screen(problem, planner)
    except ScreeningFailed as e:
        # An obligation flown before the route that no route can meet any more (a hold on
        # the sidewalk outlasted its exit rule: every route then fails from its first sample,
        # and the agent hovered there until it landed on it; fault matrix, camera dropout 2 s
        # after the switch). What is over cannot be changed: screen from now on.
        if not e.inherited:
            raise
        result = screener(None).screen(problem, planner)
        result.best.note = f"{result.best.note}; screened from now (an obligation flown is lost)"
        lost = True
    best = np.concatenate([np.array(head, float).reshape(-1, 2), result.best.path])
    path, stops = with_stops(best)
    return Route(result.best.trajectory, path, stops, result, bool(head), lost)
