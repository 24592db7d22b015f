"""Grid planner: Dijkstra over the 8- or 16-connected lattice of the cost map (scipy's
compiled csgraph), the fallback planner and the optimum reference for the others.

Edge costs are the line integral of the cost per metre along the straight segment between
cell centres, over the cells it crosses; an edge that touches a lethal cell (corner cutting
included) does not exist. The found lattice path is then shortened where a straight segment
is no dearer (never crossing a lethal cell).
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from .problem import NoPath, Problem, TimedOut, motion_cost

# (di, dj, cells crossed between the two endpoints)
_MOVES_8 = [(0, 1, []), (1, 0, []), (1, 1, [(0, 1), (1, 0)]), (1, -1, [(0, -1), (1, 0)])]
_MOVES_16 = _MOVES_8 + [
    (1, 2, [(0, 1), (1, 1)]),
    (2, 1, [(1, 0), (1, 1)]),
    (2, -1, [(1, 0), (1, -1)]),
    (1, -2, [(0, -1), (1, -1)]),
]


def lattice(cost: np.ndarray, resolution_m: float, connectivity: int = 16) -> csr_matrix:
    """The lattice as a sparse matrix of edge costs between free cells (both directions)."""
    rows, cols = cost.shape
    free = np.isfinite(cost)
    c = np.where(free, cost, 0.0).astype(np.float64)
    ids = np.arange(rows * cols).reshape(rows, cols)
    src, dst, w = [], [], []
    for di, dj, crossed in _MOVES_16 if connectivity == 16 else _MOVES_8:
        i0, i1 = 0, rows - di
        j0, j1 = max(0, -dj), cols - max(0, dj)
        a = (slice(i0, i1), slice(j0, j1))
        b = (slice(i0 + di, i1 + di), slice(j0 + dj, j1 + dj))
        ok = free[a] & free[b]
        total = (c[a] + c[b]) / 2.0
        for ci, cj in crossed:
            m = (slice(i0 + ci, i1 + ci), slice(j0 + cj, j1 + cj))
            ok &= free[m]
            total = total + c[m]
        length = resolution_m * math.hypot(di, dj)
        weight = length * total / (1 + len(crossed))
        sel = ok.ravel()
        s_ids, d_ids, ww = ids[a].ravel()[sel], ids[b].ravel()[sel], weight.ravel()[sel]
        src += [s_ids, d_ids]
        dst += [d_ids, s_ids]
        w += [ww, ww]
    return csr_matrix(
        (np.concatenate(w), (np.concatenate(src), np.concatenate(dst))),
        shape=(rows * cols, rows * cols),
    )


class GridPlanner:
    name = "grid"
    whole_map = False  # a round crops the map around start and goal: time grows with area

    def __init__(self, connectivity: int = 16, shortcut: bool = True) -> None:
        if connectivity not in (8, 16):
            raise ValueError("connectivity must be 8 or 16")
        self.connectivity = connectivity
        self.shortcut = shortcut
        self.best: np.ndarray | None = None
        self.lattice_cost = math.inf

    def solve(self, problem: Problem, deadline_s: float | None = None) -> np.ndarray:
        """Waypoints (k, 2) north/east from start to goal; raises the typed errors."""
        t0 = time.perf_counter()
        s, g = problem.check()
        cols = problem.cost.shape[1]
        graph = lattice(problem.cost, problem.resolution_m, self.connectivity)
        dist, pred = dijkstra(graph, indices=s[0] * cols + s[1], return_predecessors=True)
        goal_id = g[0] * cols + g[1]
        if not np.isfinite(dist[goal_id]):
            raise NoPath(f"no path from {problem.start_ne_m} to {problem.goal_ne_m}")
        if deadline_s is not None and time.perf_counter() - t0 > deadline_s:
            raise TimedOut(f"grid search took over {deadline_s * 1000:.0f} ms")
        chain = [goal_id]
        while chain[-1] != s[0] * cols + s[1]:
            chain.append(int(pred[chain[-1]]))
        cells = [divmod(k, cols) for k in reversed(chain)]
        path = np.array([problem.centre(i, j) for i, j in cells])
        path[0], path[-1] = problem.start_ne_m, problem.goal_ne_m
        self.lattice_cost = float(dist[goal_id])
        if self.shortcut:
            path = shortcut(problem, path)
        self.best = path
        return path


def shortcut(problem: Problem, path: np.ndarray, window: int = 64) -> np.ndarray:
    """Replace runs of waypoints by one segment where that is no dearer (greedy, forward)."""
    out = [path[0]]
    k = 0
    n = len(path)
    while k < n - 1:
        best_j = k + 1
        acc = motion_cost(problem, tuple(path[k]), tuple(path[k + 1]))
        run = acc
        for j in range(k + 2, min(n, k + window + 1)):
            run += motion_cost(problem, tuple(path[j - 1]), tuple(path[j]))
            direct = motion_cost(problem, tuple(path[k]), tuple(path[j]))
            if math.isfinite(direct) and direct <= run + 1e-9:  # never a lethal shortcut
                best_j = j
        out.append(path[best_j])
        k = best_j
    return np.array(out)
