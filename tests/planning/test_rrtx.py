"""RRT-X: valid anytime paths, repair invariants after a cost-map update."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from agent.planning.grid_planner import GridPlanner
from agent.planning.problem import GoalInLethal, Problem, StartInLethal, motion_cost, path_cost
from agent.planning.rrtx import RRTX


def problem() -> Problem:
    rng = np.random.default_rng(0)
    cost = cv2.GaussianBlur(1.0 + 5.0 * rng.random((120, 120)).astype(np.float32), (0, 0), 4)
    cost[30:90, 58:62] = np.inf
    return Problem(cost, 0.25, 0.0, 0.0, (15.0, 4.0), (15.0, 26.0))


def check_invariants(rr: RRTX, pr: Problem) -> None:
    rr.settle()
    u, v, w = rr.edges()
    cost = {(int(a), int(b)): c for a, b, c in zip(u, v, w, strict=True)}
    cost.update({(b, a): c for (a, b), c in list(cost.items())})
    for a, b in cost:
        # no edge through lethal cells
        assert math.isfinite(motion_cost(pr, tuple(rr.pos[a]), tuple(rr.pos[b])))
    for x in range(len(rr.pos)):
        par = int(rr.parent[x])
        if par >= 0 and math.isfinite(rr.lmc[x]):
            # every node's cost is consistent with its parent's, over an edge of the graph
            assert rr.lmc[x] == pytest.approx(cost[(x, par)] + rr.lmc[par], abs=1e-6)


@pytest.mark.parametrize("step", [2, 0])
def test_anytime_paths_are_valid_and_never_worse(step: int):
    pr = problem()
    rr = RRTX(pr, seed=1, lattice_step=step)
    costs = []
    for _ in range(3):
        p = rr.solve(0.3)
        assert math.isfinite(path_cost(pr, p))
        costs.append(path_cost(pr, p))
    assert costs[1] <= costs[0] + 1e-9 and costs[2] <= costs[1] + 1e-9
    opt = path_cost(pr, GridPlanner(16).solve(pr))
    assert costs[-1] <= opt * 1.15
    check_invariants(rr, pr)


REPAIRS = {
    "lattice+incremental": (2, 10**9),  # seeded graph, the RRT-X cascade
    "lattice+batch": (2, 0),  # seeded graph, one Dijkstra recomputation
    "sampled+incremental": (0, 10**9),  # RRT-X grown from random samples only
}


def make_rrtx(pr: Problem, seed: int, kind: str) -> RRTX:
    step, batch = REPAIRS[kind]
    rr = RRTX(pr, seed=seed, lattice_step=step)
    rr.batch_repair_edges = batch
    return rr


@pytest.mark.parametrize("kind", list(REPAIRS))
def test_repair_after_a_new_obstacle_on_the_path(kind: str):
    pr = problem()
    rr = make_rrtx(pr, 2, kind)
    for _ in range(3):
        path = rr.solve(0.3)
    mid = path[len(path) // 2]
    i, j = pr.cell((float(mid[0]), float(mid[1])))
    cost = pr.cost.copy()
    window = (max(0, i - 6), i + 7, max(0, j - 6), j + 7)
    cost[window[0] : window[1], window[2] : window[3]] = np.inf
    pr2 = Problem(cost, pr.resolution_m, 0.0, 0.0, pr.start_ne_m, pr.goal_ne_m)
    rr.update_costs(pr2, window)
    check_invariants(rr, pr2)
    repaired = rr.path()
    assert repaired is not None and math.isfinite(path_cost(pr2, repaired))
    # keeps improving after the repair
    better = rr.solve(0.3)
    assert path_cost(pr2, better) <= path_cost(pr2, repaired) + 1e-9


def test_moving_the_robot_start():
    pr = problem()
    rr = RRTX(pr, seed=3)
    rr.solve(0.3)
    rr.move_robot((15.0, 20.0))
    p = rr.path()
    assert p is not None and tuple(p[0]) == (15.0, 20.0)


def test_typed_errors():
    pr = problem()
    with pytest.raises(StartInLethal):
        RRTX(Problem(pr.cost, 0.25, 0.0, 0.0, (15.0, 15.0), (15.0, 26.0)))
    with pytest.raises(GoalInLethal):
        RRTX(Problem(pr.cost, 0.25, 0.0, 0.0, (15.0, 4.0), (15.0, 15.0)))


@pytest.mark.parametrize("kind", list(REPAIRS))
def test_repair_after_costs_rise_without_lethal_cells(kind: str):
    pr = problem()
    rr = make_rrtx(pr, 4, kind)
    for _ in range(2):
        rr.solve(0.3)
    cost = pr.cost.copy()
    window = (0, 120, 0, 60)
    cost[:, :60] *= 2.0  # the whole west half gets dearer
    pr2 = Problem(cost, pr.resolution_m, 0.0, 0.0, pr.start_ne_m, pr.goal_ne_m)
    rr.update_costs(pr2, window)
    check_invariants(rr, pr2)
    assert rr.path() is not None


def test_a_robot_moving_into_a_stale_region_gets_a_consistent_node():
    """The cascade stops once the robot's node is consistent; a move to where costs are still
    stale (orphaned, not yet re-costed) must finish the work first, or the robot has no
    node with a cost and no path."""
    pr = problem()
    rr = RRTX(pr, seed=0)
    rr.batch_repair_edges = 10**9  # the cascade, not the batch rebuild
    rr.solve(0.3)
    rr.move_robot((15.0, 24.0))  # beside the goal: its key is the smallest
    cost = pr.cost.copy()
    cost[:, 88:100] *= 3.0  # a dearer band between the goal and everything west of it
    pr2 = Problem(cost, pr.resolution_m, 0.0, 0.0, (15.0, 24.0), pr.goal_ne_m)
    rr.update_costs(pr2, (0, 120, 88, 100))
    rr.move_robot((15.0, 4.0))  # back west, behind the band
    path = rr.path()
    assert path is not None and tuple(path[0]) == (15.0, 4.0)
    g_bot = float(rr.g[rr.bot])
    rr.settle()
    assert g_bot == pytest.approx(float(rr.g[rr.bot]), rel=1e-9)


def test_warm_up_runs_once_per_process(monkeypatch):
    """The kernels stay loaded once warmed: a second flight's warm-up plans nothing."""
    from agent.planning import rrtx

    made: list[int] = []

    class Counting(rrtx.RRTX):
        def __init__(self, *a, **k):
            made.append(1)
            super().__init__(*a, **k)

    monkeypatch.setattr(rrtx, "RRTX", Counting)
    monkeypatch.setattr(rrtx, "_warmed", False)
    rrtx.warm_up()
    assert len(made) == 2  # the lattice and the sampled tree, each planned once
    rrtx.warm_up()
    assert len(made) == 2
