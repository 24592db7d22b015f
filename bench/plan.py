"""Planner benchmark: `safenav bench plan` (the issue's contract) and random-map campaigns.

npz format: `cost` (float32 H x W, cost per metre, inf = lethal), `resolution` (m per cell),
`origin` (x, y of cell (0, 0)'s corner), `start`, `goal` (x, y in m); row index = y, column
index = x. Here x is east and y is north. References in the same run: the exact 16-connected
optimum (our grid planner) and scikit-image's MCP_Geometric full replan.
"""

from __future__ import annotations

import math
import statistics
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from agent.mapping.inflation import distance_to_obstacles
from agent.planning.grid_planner import GridPlanner
from agent.planning.problem import NoPath, Problem, path_cost
from agent.planning.rrtx import RRTX, warm_up


def random_map(
    seed: int,
    size_m: float = 100.0,
    res: float = 0.25,
    clearance_m: float = 1.0,
    lethal_range: tuple[float, float] = (0.20, 0.35),
) -> tuple[np.ndarray, np.ndarray]:
    """Terrain costs 1-6 per metre (smooth patches), discs of obstacles inflated by the
    clearance until the lethal share is in `lethal_range`. Returns (cost, obstacle mask)."""
    cost, obs, _ = random_world(seed, size_m, res, clearance_m, lethal_range)
    return cost, obs


def random_world(
    seed: int,
    size_m: float = 100.0,
    res: float = 0.25,
    clearance_m: float = 1.0,
    lethal_range: tuple[float, float] = (0.20, 0.35),
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`random_map` plus the terrain cost under the buffer (for re-inflating it)."""
    rng = np.random.default_rng(seed)
    n = int(round(size_m / res))
    terr = cv2.GaussianBlur(rng.random((n, n)).astype(np.float32), (0, 0), 10)
    terr = 1.0 + 5.0 * (terr - terr.min()) / max(float(np.ptp(terr)), 1e-6)
    obs = np.zeros((n, n), np.uint8)
    target = rng.uniform(*lethal_range)
    while True:
        for _ in range(10):
            i, j = rng.integers(0, n, 2)
            cv2.circle(obs, (int(j), int(i)), int(rng.uniform(1.0, 4.0) / res), 1, -1)
        lethal = distance_to_obstacles(obs.astype(bool), res) < clearance_m
        if lethal.mean() >= target:
            break
    cost = terr.astype(np.float32)
    cost[lethal] = np.inf
    return cost, obs.astype(bool), terr.astype(np.float32)


def _clear(cost: np.ndarray, p: tuple[float, float], res: float) -> None:
    i, j = int(p[0] / res), int(p[1] / res)
    cost[max(0, i - 8) : i + 9, max(0, j - 8) : j + 9] = np.where(
        np.isfinite(cost[max(0, i - 8) : i + 9, max(0, j - 8) : j + 9]),
        cost[max(0, i - 8) : i + 9, max(0, j - 8) : j + 9],
        3.0,
    )


def skimage_replan(problem: Problem) -> tuple[float, np.ndarray]:
    from skimage.graph import MCP_Geometric

    s, g = problem.check()
    t0 = time.perf_counter()
    m = MCP_Geometric(problem.cost, fully_connected=True)
    m.find_costs([s], [g])
    cells = m.traceback(g)
    dt = time.perf_counter() - t0
    return dt, np.array([problem.centre(i, j) for i, j in cells])


def _repair(
    rr: RRTX, problem: Problem, window: tuple[int, int, int, int]
) -> tuple[float, np.ndarray | None]:
    """Seconds from the cost update to the usable path (or to knowing there is none)."""
    t0 = time.perf_counter()
    rr.update_costs(problem, window)
    path = rr.path()
    return time.perf_counter() - t0, path


def one_map(seed: int, budget_s: float) -> dict[str, Any]:
    res = 0.25
    start, goal = (5.0, 5.0), (95.0, 95.0)
    for attempt in range(20):  # maps where start and goal are connected
        cost, obs, terrain = random_world(seed * 100 + attempt)
        _clear(cost, start, res)
        _clear(cost, goal, res)
        pr = Problem(cost, res, 0.0, 0.0, start, goal)
        try:
            t0 = time.perf_counter()
            opt = path_cost(pr, GridPlanner(16).solve(pr))
            t_grid = time.perf_counter() - t0
            break
        except NoPath:
            continue
    else:
        raise NoPath(f"no connected map for seed {seed}")
    t_sk, sk_path = skimage_replan(pr)
    t0 = time.perf_counter()
    rr = RRTX(pr, seed=seed)
    first = None
    while first is None and time.perf_counter() - t0 < 10.0:
        try:
            first = rr.solve(budget_s)
        except NoPath:
            continue
    if first is None:
        raise NoPath(f"map {seed}: no RRT-X path within 10 s")
    # the moment the first path existed (solve itself runs on to its deadline: anytime)
    t_first = rr.first_path_s if rr.first_path_s is not None else time.perf_counter() - t0
    ratio = path_cost(pr, first) / opt
    while time.perf_counter() - t0 < 3.0:  # anytime: the cost after 3 s
        rr.solve(0.25)
    ratio_3s = rr.best_cost / opt
    first = rr.best_path if rr.best_path is not None else first
    # a new obstacle on the path's middle
    mid = first[len(first) // 2]
    i, j = pr.cell((float(mid[0]), float(mid[1])))
    c2 = cost.copy()
    w = (max(0, i - 8), i + 9, max(0, j - 8), j + 9)
    c2[w[0] : w[1], w[2] : w[3]] = np.inf
    _clear(c2, start, res)
    pr2 = Problem(c2, res, 0.0, 0.0, start, goal)
    # the same repair through the RRT-X cascade alone (no batch recomputation), same graph
    rc = RRTX(pr, seed=seed)
    rc.solve(budget_s)
    rc.batch_repair_edges = 10**9
    # repair times run until a usable, validated path exists (extraction and smoothing
    # included), like the scikit-image reference's traceback
    t_cascade, cascade = _repair(rc, pr2, w)
    t_rep, rep = _repair(rr, pr2, w)
    try:
        opt2 = path_cost(pr2, GridPlanner(16).solve(pr2))
    except NoPath:  # the new obstacle cut the map in two: nothing to repair to
        opt2 = math.inf
    t_sk2, _ = skimage_replan(pr2)
    # a mode switch: the buffer grows from 1 m to 2 m around the same obstacles
    c3 = terrain.copy()
    c3[distance_to_obstacles(obs, res) < 2.0] = np.inf
    c3[~np.isfinite(c2)] = np.inf  # the new obstacle stays
    _clear(c3, start, res)
    _clear(c3, goal, res)
    pr3 = Problem(c3, res, 0.0, 0.0, start, goal)
    changed = np.argwhere(c3 != c2)
    (a0, b0), (a1, b1) = changed.min(axis=0), changed.max(axis=0) + 1
    t_mode, rep3 = _repair(rr, pr3, (int(a0), int(a1), int(b0), int(b1)))
    try:
        opt3 = path_cost(pr3, GridPlanner(16).solve(pr3))
    except NoPath:
        opt3 = math.inf
    t_sk3 = math.inf if math.isinf(opt3) else skimage_replan(pr3)[0]
    return {
        "seed": seed,
        "lethal_share": float(np.mean(~np.isfinite(cost))),
        "grid16_ms": t_grid * 1000,
        "skimage_ms": t_sk * 1000,
        "skimage_cost_ratio": path_cost(pr, sk_path) / opt,
        "rrtx_first_ms": t_first * 1000,
        "rrtx_nodes": len(rr.pos),
        "rrtx_cost_ratio": ratio,
        "rrtx_cost_ratio_3s": ratio_3s,
        "repair_ms": t_rep * 1000,
        "repair_valid": rep is not None and math.isfinite(path_cost(pr2, rep)),
        "repair_cost_ratio": (path_cost(pr2, rep) / opt2)
        if rep is not None and math.isfinite(opt2)
        else math.inf,
        "skimage_replan_ms": t_sk2 * 1000,
        "repair_cascade_ms": t_cascade * 1000,
        "repair_cascade_cost_ratio": (path_cost(pr2, cascade) / opt2)
        if cascade is not None and math.isfinite(opt2)
        else math.inf,
        "mode_switch_cells": int(len(changed)),
        "mode_repair_ms": t_mode * 1000,
        "mode_repair_valid": rep3 is not None and math.isfinite(path_cost(pr3, rep3)),
        "mode_repair_cost_ratio": (path_cost(pr3, rep3) / opt3)
        if rep3 is not None and math.isfinite(opt3)
        else math.inf,
        "skimage_mode_replan_ms": t_sk3 * 1000,
    }


def campaign(maps: int = 20, budget_s: float = 0.25) -> dict[str, Any]:
    warm_up()  # the kernels' compilation (or cache load) is not the planner's time
    rows, failed = [], []
    for s in range(maps):
        try:
            rows.append(one_map(s, budget_s))
        except NoPath as e:
            failed.append(str(e))

    def stat(k: str, fn: Any) -> float:
        vals = [r[k] for r in rows if math.isfinite(r[k])]
        return float(fn(vals)) if vals else math.nan

    keys = (
        "rrtx_first_ms",
        "rrtx_cost_ratio",
        "rrtx_cost_ratio_3s",
        "repair_ms",
        "repair_cost_ratio",
        "repair_cascade_ms",
        "repair_cascade_cost_ratio",
        "skimage_ms",
        "skimage_replan_ms",
        "skimage_cost_ratio",
        "grid16_ms",
        "mode_switch_cells",
        "mode_repair_ms",
        "mode_repair_cost_ratio",
        "skimage_mode_replan_ms",
    )
    return {
        "maps": maps,
        "budget_ms": budget_s * 1000,
        "rows": rows,
        "failed": failed,
        "median": {k: stat(k, statistics.median) for k in keys},
        "worst": {k: stat(k, max) for k in keys},
        "repairs_valid": sum(r["repair_valid"] for r in rows),
        # maps still connected after the buffer grew, and how many repairs reached the goal
        "mode_connected": sum(math.isfinite(r["skimage_mode_replan_ms"]) for r in rows),
        "mode_repairs_valid": sum(r["mode_repair_valid"] for r in rows),
        "mode_repairs_faster_than_skimage": sum(
            r["mode_repair_ms"] < r["skimage_mode_replan_ms"]
            for r in rows
            if math.isfinite(r["skimage_mode_replan_ms"])
        ),
    }


class PlanFileError(ValueError):
    """A cost-map file that is not in the benchmark's format."""


NPZ_KEYS = ("cost", "resolution", "origin", "start", "goal")


def _load_npz(path: Path, keys: tuple[str, ...]) -> dict[str, np.ndarray]:
    try:
        d = np.load(path)
    except (OSError, ValueError) as e:
        raise PlanFileError(f"{path}: not a readable .npz file ({e})") from None
    missing = [k for k in keys if k not in d.files]
    if missing:
        raise PlanFileError(
            f"{path}: missing {', '.join(missing)}; a cost-map file holds {', '.join(keys)} "
            f"(bench/plan.py), this one has {', '.join(d.files) or 'nothing'}"
        )
    out = {k: np.asarray(d[k]) for k in keys}
    cost = out["cost"]
    if cost.ndim != 2 or ("start" in out and (out["start"].shape != (2,))):
        raise PlanFileError(f"{path}: cost must be 2-D and start/goal (x, y) pairs")
    return out


def from_npz(
    npz_file: Path,
    planner: str,
    budget_s: float,
    update: Path | None,
    repair_from: tuple[float, float] | None,
) -> dict[str, Any]:
    d = _load_npz(npz_file, NPZ_KEYS)
    ox, oy = (float(v) for v in d["origin"])
    sx, sy = (float(v) for v in d["start"])
    gx, gy = (float(v) for v in d["goal"])
    pr = Problem(
        np.asarray(d["cost"], np.float32), float(d["resolution"]), oy, ox, (sy, sx), (gy, gx)
    )
    t0 = time.perf_counter()
    rr = None
    if planner == "grid":
        path = GridPlanner(16).solve(pr)
    else:
        rr = RRTX(pr)
        path = rr.solve(budget_s)
    out: dict[str, Any] = {
        "planner": planner,
        "path": [[p[1], p[0]] for p in path.tolist()],
        "cost": path_cost(pr, path),
        "planning_ms": (time.perf_counter() - t0) * 1000,
    }
    if update is not None:
        u = _load_npz(update, ("cost",))
        if u["cost"].shape != d["cost"].shape:
            raise PlanFileError(
                f"{update}: cost is {u['cost'].shape}, the map {d['cost'].shape}: not an update"
            )
        pr2 = Problem(
            np.asarray(u["cost"], np.float32), pr.resolution_m, oy, ox, pr.start_ne_m, pr.goal_ne_m
        )
        if repair_from is not None:
            pr2 = Problem(
                pr2.cost, pr2.resolution_m, oy, ox, (repair_from[1], repair_from[0]), pr.goal_ne_m
            )
        changed = np.argwhere(np.asarray(u["cost"]) != np.asarray(d["cost"]))
        t0 = time.perf_counter()
        if rr is not None and len(changed):
            (i0, j0), (i1, j1) = changed.min(axis=0), changed.max(axis=0) + 1
            rr.move_robot(pr2.start_ne_m)
            rr.update_costs(pr2, (int(i0), int(i1), int(j0), int(j1)))
            rep = rr.path()
        else:
            rep = GridPlanner(16).solve(pr2)
        out["repair_ms"] = (time.perf_counter() - t0) * 1000
        out["repaired_path"] = None if rep is None else [[p[1], p[0]] for p in rep.tolist()]
        out["repaired_cost"] = None if rep is None else path_cost(pr2, rep)
    return out
