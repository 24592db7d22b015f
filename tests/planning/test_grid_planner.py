"""Grid planner: valid paths, typed errors, the lattice optimum, references."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent.planning.grid_planner import GridPlanner
from agent.planning.problem import GoalInLethal, NoPath, Problem, StartInLethal, path_cost


def field(n: int = 80, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    cost = 1.0 + 5.0 * rng.random((n, n)).astype(np.float32)
    cost[20:60, 38:42] = np.inf  # a wall with gaps at both ends
    return cost


def crosses_lethal(problem: Problem, path: np.ndarray) -> bool:
    for a, b in zip(path[:-1], path[1:], strict=True):
        for t in np.linspace(0, 1, 50):
            p = a + (b - a) * t
            i, j = problem.cell((float(p[0]), float(p[1])))
            if not np.isfinite(problem.cost[i, j]):
                return True
    return False


@pytest.mark.parametrize("connectivity", [8, 16])
def test_valid_path_around_a_wall(connectivity):
    pr = Problem(field(), 0.25, 0.0, 0.0, (10.0, 5.0), (10.0, 15.0))
    path = GridPlanner(connectivity).solve(pr)
    assert tuple(path[0]) == (10.0, 5.0) and tuple(path[-1]) == (10.0, 15.0)
    assert not crosses_lethal(pr, path)
    assert math.isfinite(path_cost(pr, path))


def test_sixteen_connected_is_no_dearer_than_eight():
    pr = Problem(field(seed=2), 0.25, 0.0, 0.0, (2.0, 2.0), (18.0, 18.0))
    p16 = GridPlanner(16).solve(pr)
    p8 = GridPlanner(8).solve(pr)
    assert path_cost(pr, p16) <= path_cost(pr, p8) * 1.001


def test_uniform_cost_gives_the_straight_line():
    cost = np.ones((40, 40), np.float32)
    pr = Problem(cost, 0.5, 0.0, 0.0, (1.0, 1.0), (15.0, 18.0))
    path = GridPlanner(16).solve(pr)
    assert path_cost(pr, path) == pytest.approx(math.dist((1, 1), (15, 18)), rel=1e-6)
    assert len(path) == 2  # shortened to one segment


def test_typed_errors():
    cost = field()
    with pytest.raises(StartInLethal):
        GridPlanner().solve(Problem(cost, 0.25, 0.0, 0.0, (10.0, 10.0), (5.0, 5.0)))
    with pytest.raises(GoalInLethal):
        GridPlanner().solve(Problem(cost, 0.25, 0.0, 0.0, (5.0, 5.0), (100.0, 5.0)))
    closed = cost.copy()
    closed[:, 38:42] = np.inf
    with pytest.raises(NoPath):
        GridPlanner().solve(Problem(closed, 0.25, 0.0, 0.0, (10.0, 5.0), (10.0, 15.0)))


def test_cost_never_worse_across_repeated_solves():
    pr = Problem(field(seed=3), 0.25, 0.0, 0.0, (2.0, 2.0), (18.0, 18.0))
    planner = GridPlanner(16)
    costs = [path_cost(pr, planner.solve(pr)) for _ in range(3)]
    assert costs[1] <= costs[0] + 1e-9 and costs[2] <= costs[1] + 1e-9
