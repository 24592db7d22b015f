"""The planner the agent flies with: one persistent RRT-X over a box of the world model's map,
kept across planning rounds, with the grid planner as its fallback (and for the small
sub-problems of screening's segment repairs).

Each round hands it the map of that moment. What changed since the tree last saw a map is
found by comparing the two (exact, whatever changed it: perception's dirty windows,
screening's re-weighting and its undoing, a mode switch rebuilding every cost) and arrives as
one `update_costs` on the tree: a few changed edges are repaired by the RRT-X cascade, many
(a mode switch) by one batch rebuild. The robot's move is `move_robot`. A new goal, or the
robot near the edge of the tree's box, builds a new tree. When the tree has no path (or
fails), the grid planner answers: it is the judge of "no path" (in the box, then on the
whole map), so a coarse lattice never turns a feasible problem into a failure.
"""

from __future__ import annotations

import math
import threading

import numpy as np

from ..logs import get_logger
from .grid_planner import GridPlanner
from .problem import Box, NoPath, Problem, box_of, cut
from .rrtx import RRTX

log = get_logger("planning")
Frame = tuple[tuple[int, int], float, float, float]  # (shape, resolution, origin n, origin e)


def frame_of(problem: Problem) -> Frame:
    return (
        (int(problem.cost.shape[0]), int(problem.cost.shape[1])),
        float(problem.resolution_m),
        float(problem.origin_n_m),
        float(problem.origin_e_m),
    )


def changed_window(old: np.ndarray, new: np.ndarray) -> tuple[int, int, int, int] | None:
    """The box (i0, i1, j0, j1) around every cell whose cost differs; None when none does."""
    diff = old != new  # inf == inf: a lethal cell that stays lethal is no change
    rows = np.flatnonzero(diff.any(axis=1))
    if not len(rows):
        return None
    cols = np.flatnonzero(diff.any(axis=0))
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


def box_around(problem: Problem, margin_m: float) -> Box:
    """The cells of the box around start and goal plus `margin_m` (as `problem.crop`)."""
    return box_of(problem, np.array([problem.start_ne_m, problem.goal_ne_m], float), margin_m)


class TreePlanner:
    """`solve(problem)` like `GridPlanner`; problems in `frame` (the whole map) go to the
    tree, any other (a cropped sub-problem) to the grid planner. Thread-safe: the planning
    worker's rounds may overlap.

    The tree spans a box of the map fixed for as long as it serves: around the start and
    goal of the round that built it, plus `margin_m` (the grid planner's crop margin). Its
    size sets every repair's cost (a batch rebuild visits every node), and the whole map
    was ~5x the box of the paper scenario. A robot within `keep_m` of the box's edge (not
    the map's), or a new goal, builds a new tree for a new box."""

    name = "rrtx"
    whole_map = True  # plan_route gives it the uncropped map; the box is its own

    def __init__(
        self,
        frame: Frame,
        seed: int = 0,
        build_deadline_s: float = 1.0,
        margin_m: float = 15.0,
        keep_m: float = 3.0,
    ) -> None:
        self.frame = frame
        self.seed = seed
        self.build_deadline_s = build_deadline_s
        self.margin_m = margin_m
        self.keep_m = keep_m
        self.fallback = GridPlanner(16)
        self.tree: RRTX | None = None
        self.box: Box | None = None
        self._cost: np.ndarray | None = None
        self._goal: tuple[float, float] | None = None
        self._lock = threading.Lock()
        self.last = ""  # how the last path came: build, repair, unchanged, grid, grid-sub
        self.counts: dict[str, int] = {}

    def _count(self, how: str) -> None:
        self.last = how
        self.counts[how] = self.counts.get(how, 0) + 1

    def solve(self, problem: Problem, deadline_s: float | None = None) -> np.ndarray:
        """Waypoints (k, 2) north/east from start to goal; raises the typed errors."""
        if frame_of(problem) != self.frame:
            sub = self.fallback.solve(problem, deadline_s)
            self._count("grid-sub")
            return sub
        problem.check()  # typed errors for a start or goal in a lethal cell, as the grid's
        with self._lock:
            try:
                path = self._tree_path(problem)
            except Exception as e:  # noqa: BLE001 - a tree bug must not end a plan: rebuild
                log.exception("rrtx failed, grid planner used", error=f"{type(e).__name__}: {e}")
                self.tree, self._cost = None, None
                path = None
            if path is not None:
                return path
            box = self.box
        self._count("grid")
        if box is not None:
            try:  # the grid planner in the tree's box first (fast), then the whole map
                return self.fallback.solve(cut(problem, box), deadline_s)
            except NoPath:
                pass
        return self.fallback.solve(problem, deadline_s)  # NoPath when there is none

    def _box_holds(self, problem: Problem) -> bool:
        """The robot is inside the tree's box, away from its inner edges."""
        if self.box is None:
            return False
        i0, i1, j0, j1 = self.box
        rows, cols = problem.cost.shape
        i, j = problem.cell(problem.start_ne_m)
        k = int(math.ceil(self.keep_m / problem.resolution_m))
        return (
            (i0 == 0 or i >= i0 + k)
            and (i1 == rows or i < i1 - k)
            and (j0 == 0 or j >= j0 + k)
            and (j1 == cols or j < j1 - k)
        )

    def _tree_path(self, problem: Problem) -> np.ndarray | None:
        goal = (float(problem.goal_ne_m[0]), float(problem.goal_ne_m[1]))
        if self.tree is None or goal != self._goal or not self._box_holds(problem):
            self.box = box_around(problem, self.margin_m)
            boxed = cut(problem, self.box)
            self.tree = RRTX(boxed, seed=self.seed)
            self._goal = goal
            self._cost = boxed.cost.copy()
            try:
                self.tree.solve(self.build_deadline_s)
            except NoPath:
                return None
            self._count("build")
            return self.tree.path()
        assert self.box is not None and self._cost is not None
        boxed = cut(problem, self.box)
        window = changed_window(self._cost, boxed.cost)
        if window is not None:
            self.tree.update_costs(boxed, window)
            self._cost = boxed.cost.copy()
        self.tree.move_robot(problem.start_ne_m)
        path = self.tree.path()
        if path is not None:
            self._count("repair" if window is not None else "unchanged")
        return path
