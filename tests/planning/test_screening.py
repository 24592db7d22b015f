"""Screening repairs only the segment that violates the sidewalk-exit rule."""

from __future__ import annotations

import numpy as np

from agent.mapping.costmap import CostParams, build_costmap
from agent.mapping.grid import GridSpec
from agent.mapping.semantic import SemanticGrid
from agent.mapping.view import BeliefView
from agent.planning.grid_planner import GridPlanner
from agent.planning.problem import Problem
from agent.planning.screening import Screener
from agent.planning.trajectory import parameterise
from agent.rules import load_rules
from agent.signals import signals_along

LABELS = ("grass", "sidewalk", "tree", "water", "stop_sign")
RULES = load_rules("config/rules.yaml")


def world():
    """Grass with a sidewalk band lying almost along the route (low-battery costs: the
    planner has no preference, so its first path lingers on the band)."""
    spec = GridSpec(-5.0, -10.0, 0.25, 200, 80)
    ii, jj = np.mgrid[0:200, 0:80]
    n = spec.origin_n_m + (ii + 0.5) * 0.25
    e = spec.origin_e_m + (jj + 0.5) * 0.25
    lab = np.zeros(spec.shape, int)
    # band from (10, -1.5) to (30, 1.5), 3 m wide
    a, b = np.array([10.0, -1.5]), np.array([30.0, 1.5])
    d = b - a
    t = np.clip(((n - a[0]) * d[0] + (e - a[1]) * d[1]) / (d @ d), 0, 1)
    lab[np.hypot(n - (a[0] + t * d[0]), e - (a[1] + t * d[1])) <= 1.5] = 1
    g = SemanticGrid(spec, LABELS)
    g.set_truth(lab)
    mode = RULES.modes["low_battery"]
    cm = build_costmap(
        spec, g.probs, g.known, CostParams.from_mode(mode, LABELS, RULES.obstacle_labels, 2.0)
    )
    return spec, g, cm, mode


def test_screening_repairs_only_the_violating_segment():
    spec, g, cm, mode = world()
    view = BeliefView(cm, g)
    speed = mode.speed_limit_kph / 3.6 * 0.8
    problem = Problem(
        cm.cost, spec.resolution_m, spec.origin_n_m, spec.origin_e_m, (0.0, 0.0), (40.0, 0.0)
    )

    def make(path):
        return parameterise(path, speed, 0.5, -5.0, dt_s=0.1)

    screener = Screener(mode.specs, lambda tr: signals_along(tr, view), make, dt_s=0.1)
    res = screener.screen(problem, GridPlanner(16))
    first = res.candidates[0]
    assert not first.satisfied
    assert {r.rule_id for r in first.results if r.robustness < 0} == {"R3"}
    best = res.best
    assert best.satisfied and best.classification in ("preferred", "tolerated")
    assert res.rounds >= 1 and best.note.startswith("segment repair")
    # the repair changed the middle only: both ends of the path are kept
    assert np.allclose(best.path[0], first.path[0]) and np.allclose(best.path[-1], first.path[-1])
    sig = signals_along(best.trajectory, view)
    on = sig["sidewalk"] > 0.5
    runs = np.diff(np.concatenate([[0], on.astype(int), [0]]))
    lengths = np.flatnonzero(runs == -1) - np.flatnonzero(runs == 1)
    longest = lengths.max() * 0.1 if len(lengths) else 0.0
    assert longest < 3.0  # low battery: off the sidewalk within 3 s
    assert [c.classification for c in res.candidates].count("violating") >= 1


def test_a_segment_repair_keeps_the_path_outside_its_window() -> None:
    """Issue 13: "the repair changed the middle only" was claimed by comparing the two ends of
    a two-waypoint path; the whole spliced path was in fact re-smoothed. Here the violation
    lies on the third of five segments: the waypoints before and after the window stay."""
    spec, g, cm, mode = world()
    problem = Problem(
        cm.cost, spec.resolution_m, spec.origin_n_m, spec.origin_e_m, (0.0, 0.0), (40.0, 0.0)
    )
    path = np.array([[0.0, 0.0], [5.0, 1.0], [12.0, 1.0], [28.0, 1.0], [34.0, 1.0], [40.0, 0.0]])
    screener = Screener(mode.specs, lambda tr: {}, lambda p: None, dt_s=0.1)
    spots = np.array([[20.0, 1.0]])  # on segment 2 (12 -> 28)
    out = screener._repair_segment(problem, path, spots, grow=1, planner=GridPlanner(16))
    assert np.array_equal(out[:2], path[:2])  # before the window: untouched
    assert np.array_equal(out[-2:], path[-2:])  # after it: untouched
    assert np.allclose(out[2], path[2]) and np.allclose(out[-3], path[3])  # the window's ends


def test_commit_check_handles_signals_that_start_after_the_route() -> None:
    """A route that starts by leaving the buffer is judged from when it is out, so its
    signals are shorter than its trajectory; the pessimistic re-read indexed past them (an
    IndexError ended a campaign trial)."""
    from agent.planning.screening import commit_problems
    from agent.signals import held_labels

    spec, g, cm, mode = world()
    view = BeliefView(cm, g)
    traj = parameterise(np.array([[0.0, 0.0], [30.0, 0.0]]), 1.0, 0.5, -5.0, dt_s=0.1)
    full = signals_along(traj, view)
    late = {k: v[20:] for k, v in full.items()}
    held = held_labels(traj, view, late)
    assert all(len(v) == len(late["sidewalk"]) for v in held.values())
    out = commit_problems(mode.specs, traj, late, lambda tr, s: held_labels(tr, view, s), 2.0, 0.1)
    assert isinstance(out, list)
