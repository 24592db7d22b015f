"""Planning problems in OMPL's spirit: a planner sees the world only through a validity
checker (is this cell lethal, how far to the nearest obstacle) and an objective (the cost of
a motion is the line integral of the cost map, per metre). Typed errors for impossible
problems, mapped to results in one place (`PlanningError.kind`).

Grid convention (the mapping package's): row i runs north, column j runs east; points are
(north_m, east_m). The benchmark file format's (x, y) is (east, north).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np


class PlanningError(RuntimeError):
    kind = "failed"


class StartInLethal(PlanningError):
    kind = "start_in_lethal"


class GoalInLethal(PlanningError):
    kind = "goal_in_lethal"


class NoPath(PlanningError):
    kind = "no_path"


class TimedOut(PlanningError):
    kind = "timed_out"


@dataclass(frozen=True)
class Problem:
    cost: np.ndarray  # (rows, cols) float32 cost per metre; inf = lethal
    resolution_m: float
    origin_n_m: float  # north of cell (0, 0)'s corner
    origin_e_m: float
    start_ne_m: tuple[float, float]
    goal_ne_m: tuple[float, float]

    def cell(self, p: tuple[float, float]) -> tuple[int, int]:
        return (
            int(math.floor((p[0] - self.origin_n_m) / self.resolution_m)),
            int(math.floor((p[1] - self.origin_e_m) / self.resolution_m)),
        )

    def centre(self, i: int, j: int) -> tuple[float, float]:
        r = self.resolution_m
        return (self.origin_n_m + (i + 0.5) * r, self.origin_e_m + (j + 0.5) * r)

    def inside(self, i: int, j: int) -> bool:
        return 0 <= i < self.cost.shape[0] and 0 <= j < self.cost.shape[1]

    def check(self) -> tuple[tuple[int, int], tuple[int, int]]:
        """Start and goal cells, or the typed error that makes the problem impossible."""
        s, g = self.cell(self.start_ne_m), self.cell(self.goal_ne_m)
        if not self.inside(*s) or not np.isfinite(self.cost[s]):
            raise StartInLethal(f"start {self.start_ne_m} is outside the map or in a lethal cell")
        if not self.inside(*g) or not np.isfinite(self.cost[g]):
            raise GoalInLethal(f"goal {self.goal_ne_m} is outside the map or in a lethal cell")
        return s, g


def crossings(
    u0: tuple[float, float], u1: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The cells a segment crosses, in cell units (row, column coordinates from the map's
    corner), and the fraction of its length in each: (i, j, fraction)."""
    ts = [np.array([0.0, 1.0])]
    for k in range(2):
        d = u1[k] - u0[k]
        if abs(d) > 1e-12:
            lo, hi = sorted((u0[k], u1[k]))
            lines = np.arange(math.floor(lo) + 1, math.ceil(hi))
            ts.append((lines - u0[k]) / d)
    t = np.unique(np.clip(np.concatenate(ts), 0.0, 1.0))
    mid = (t[:-1] + t[1:]) / 2
    i = np.floor(u0[0] + (u1[0] - u0[0]) * mid).astype(int)
    j = np.floor(u0[1] + (u1[1] - u0[1]) * mid).astype(int)
    return i, j, np.diff(t)


def motion_cost(problem: Problem, a: tuple[float, float], b: tuple[float, float]) -> float:
    """Exact line integral of the cost map from a to b: the segment is cut where it crosses
    grid lines, and each piece pays its cell's cost per metre (inf through a lethal cell or
    off the map)."""
    length = math.dist(a, b)
    if length == 0:
        return 0.0
    r = problem.resolution_m
    u0 = ((a[0] - problem.origin_n_m) / r, (a[1] - problem.origin_e_m) / r)
    u1 = ((b[0] - problem.origin_n_m) / r, (b[1] - problem.origin_e_m) / r)
    i, j, frac = crossings(u0, u1)
    rows, cols = problem.cost.shape
    if (i < 0).any() or (j < 0).any() or (i >= rows).any() or (j >= cols).any():
        return math.inf
    c = problem.cost[i, j].astype(float)
    if not np.isfinite(c).all():
        return math.inf
    return float(length * np.dot(c, frac))


def path_cost(problem: Problem, path: np.ndarray) -> float:
    return float(
        sum(motion_cost(problem, tuple(path[k]), tuple(path[k + 1])) for k in range(len(path) - 1))
    )


Box = tuple[int, int, int, int]  # rows i0:i1, columns j0:j1 of a problem's map


def box_of(problem: Problem, points: np.ndarray, margin_m: float) -> Box:
    """The cells of the box around `points` (m, 2) plus `margin_m`, clipped to the map."""
    r = problem.resolution_m
    lo, hi = points.min(axis=0) - margin_m, points.max(axis=0) + margin_m
    rows, cols = problem.cost.shape
    return (
        max(0, int(math.floor((lo[0] - problem.origin_n_m) / r))),
        min(rows, int(math.ceil((hi[0] - problem.origin_n_m) / r)) + 1),
        max(0, int(math.floor((lo[1] - problem.origin_e_m) / r))),
        min(cols, int(math.ceil((hi[1] - problem.origin_e_m) / r)) + 1),
    )


def crop(problem: Problem, points: np.ndarray, margin_m: float) -> Problem:
    """The problem cut to the box around `points` plus `margin_m` (start and goal kept)."""
    return cut(problem, box_of(problem, points, margin_m))


def cut(problem: Problem, box: Box) -> Problem:
    """The problem on the cells of `box` (start and goal kept)."""
    i0, i1, j0, j1 = box
    r = problem.resolution_m
    return Problem(
        problem.cost[i0:i1, j0:j1],
        r,
        problem.origin_n_m + i0 * r,
        problem.origin_e_m + j0 * r,
        problem.start_ne_m,
        problem.goal_ne_m,
    )


class Planner(Protocol):
    """What screening and a planning round need of a planner (`GridPlanner`, `TreePlanner`)."""

    name: str
    whole_map: bool  # it wants the uncropped map (a persistent tree spans it once)

    def solve(self, problem: Problem, deadline_s: float | None = None) -> np.ndarray: ...
