"""The runtime's persistent RRT-X (`TreePlanner`): one tree across planning rounds, fed the
changed cells of each new map and the robot's moves; the grid planner for sub-problems and
as the fallback."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from agent.planning import tree_planner as tp
from agent.planning.grid_planner import GridPlanner
from agent.planning.problem import NoPath, Problem, motion_cost, path_cost
from agent.planning.tree_planner import TreePlanner, changed_window, frame_of


def world(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    cost = cv2.GaussianBlur(1.0 + 5.0 * rng.random((160, 160)).astype(np.float32), (0, 0), 4)
    cost[40:120, 78:82] = np.inf  # a wall with ways round both ends
    return cost


def at(cost: np.ndarray, start: tuple[float, float], goal=(20.0, 36.0)) -> Problem:
    return Problem(cost, 0.25, 0.0, 0.0, start, goal)


def valid(pr: Problem, path: np.ndarray) -> bool:
    return (
        math.isfinite(path_cost(pr, path))
        and np.allclose(path[0], pr.start_ne_m)
        and np.allclose(path[-1], pr.goal_ne_m)
    )


def test_changed_window_is_the_box_around_every_changed_cell() -> None:
    a = world()
    b = a.copy()
    assert changed_window(a, b) is None  # inf == inf: no change
    b[5, 7] = np.inf
    b[30, 2] = 9.0
    assert changed_window(a, b) == (5, 31, 2, 8)


def test_one_tree_repaired_across_rounds_stays_valid_and_near_the_optimum() -> None:
    cost = world()
    pr = at(cost, (20.0, 4.0))
    planner = TreePlanner(frame_of(pr))
    first = planner.solve(pr)
    assert planner.last == "build" and valid(pr, first)
    tree = planner.tree
    # a new obstacle across the path's middle, the robot a little further on
    c2 = cost.copy()
    mid = first[len(first) // 2]
    i, j = pr.cell((float(mid[0]), float(mid[1])))
    c2[i - 10 : i + 10, j - 10 : j + 10] = np.inf
    pr2 = at(c2, (20.5, 5.0))
    path = planner.solve(pr2)
    assert planner.tree is tree and planner.last == "repair"  # the same tree, repaired
    assert valid(pr2, path)
    # the tree holds the new map: every edge's cost is its motion cost on it
    u, v, w = tree.edges()
    for a, b, c in list(zip(u, v, w, strict=True))[::50]:
        assert c == pytest.approx(motion_cost(pr2, tuple(tree.pos[a]), tuple(tree.pos[b])))
    lethal_now = [
        (a, b) for a, b in zip(u, v, strict=True)
        if not math.isfinite(motion_cost(pr2, tuple(tree.pos[a]), tuple(tree.pos[b])))
    ]  # fmt: skip
    assert not lethal_now  # edges through the new obstacle are gone (inf, not listed)
    opt = path_cost(pr2, GridPlanner(16).solve(pr2))
    assert path_cost(pr2, path) <= 1.05 * opt
    # the same map again: nothing to repair, the robot moved
    pr3 = at(c2, (21.0, 6.0))
    assert valid(pr3, planner.solve(pr3)) and planner.last == "unchanged"
    # the obstacle cleared again: the tree regains the way through
    pr4 = at(cost, (21.0, 6.0))
    back = planner.solve(pr4)
    assert valid(pr4, back)
    assert path_cost(pr4, back) <= 1.05 * path_cost(pr4, GridPlanner(16).solve(pr4))


def test_every_change_reaches_the_tree_even_a_single_cell() -> None:
    """A lethal cell dropped on the path is seen by the next round (the comparison of the
    maps, not a window the caller might forget to pass)."""
    cost = np.ones((80, 80), np.float32)
    pr = at(cost, (2.0, 10.0), goal=(18.0, 10.0))
    planner = TreePlanner(frame_of(pr))
    path = planner.solve(pr)
    c2 = cost.copy()
    c2[36:44, 30:50] = np.inf  # across the straight line from start to goal
    pr2 = at(c2, (2.0, 10.0), goal=(18.0, 10.0))
    assert not math.isfinite(path_cost(pr2, path))  # the old path is now invalid
    assert valid(pr2, planner.solve(pr2))


def test_a_new_goal_builds_a_new_tree_and_other_frames_go_to_the_grid() -> None:
    cost = world()
    pr = at(cost, (20.0, 4.0))
    planner = TreePlanner(frame_of(pr))
    planner.solve(pr)
    tree = planner.tree
    pr2 = at(cost, (20.0, 4.0), goal=(5.0, 30.0))
    assert valid(pr2, planner.solve(pr2)) and planner.tree is not tree
    sub = Problem(cost[:80, :80], 0.25, 0.0, 0.0, (2.0, 2.0), (15.0, 15.0))
    assert valid(sub, planner.solve(sub)) and planner.last == "grid-sub"


def test_the_grid_planner_answers_when_the_tree_fails_and_judges_no_path(monkeypatch) -> None:
    cost = world()
    pr = at(cost, (20.0, 4.0))
    planner = TreePlanner(frame_of(pr))
    planner.solve(pr)

    def broken(self, problem, window, deadline_s=None):
        raise IndexError("a bug in the repair")

    monkeypatch.setattr(tp.RRTX, "update_costs", broken)
    c2 = cost.copy()
    c2[100:105, 20:25] = 2.0  # inside the tree's box
    pr2 = at(c2, (20.0, 4.0))
    assert valid(pr2, planner.solve(pr2)) and planner.last == "grid"
    assert planner.tree is None  # dropped: the next round builds a fresh one
    monkeypatch.undo()
    assert valid(pr2, planner.solve(pr2)) and planner.last == "build"
    # a wall across the whole map: no path, said by the grid planner
    c3 = c2.copy()
    c3[:, 100:104] = np.inf
    with pytest.raises(NoPath):
        planner.solve(at(c3, (20.0, 4.0)))


def test_the_tree_spans_a_box_round_start_and_goal_and_moves_with_the_robot() -> None:
    """The tree covers the box around the start and goal that built it (plus the margin);
    changes outside it are not its business; a robot near the box's inner edge gets a new
    tree for a new box, and every path stays valid on the whole map."""
    cost = np.ones((400, 400), np.float32)  # 100 m x 100 m
    pr = at(cost, (20.0, 20.0), goal=(40.0, 30.0))
    planner = TreePlanner(frame_of(pr), margin_m=10.0, keep_m=3.0)
    assert valid(pr, planner.solve(pr)) and planner.last == "build"
    assert planner.box == (40, 201, 40, 161)  # 10-50 m north, 10-40 m east (+1 cell)
    assert len(planner.tree.pos) < 0.2 * 400 * 400 / 4  # a fifth of a whole-map lattice
    far = cost.copy()
    far[300:, 300:] = np.inf  # outside the box
    pr2 = at(far, (21.0, 21.0), goal=(40.0, 30.0))
    assert valid(pr2, planner.solve(pr2)) and planner.last == "unchanged"
    tree = planner.tree
    out = at(far, (11.0, 21.0), goal=(40.0, 30.0))  # 1 m from the box's southern edge
    assert valid(out, planner.solve(out)) and planner.last == "build"
    assert planner.tree is not tree and planner.box[0] == 4  # the new box reaches 1 m north
