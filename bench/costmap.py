"""Map-update benchmark: `safenav bench costmap`. One frame's update is projection + fusion
+ incremental cost map with inflation on a 400x400 grid with 5 labels; a mode switch is the
full rebuild of the other mode's cost map from the same semantic grid."""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from agent.mapping.camera_model import Intrinsics, Mount, Pose
from agent.mapping.costmap import CostParams, build_costmap, update_costmap
from agent.mapping.grid import GridSpec
from agent.mapping.projection import project_frame
from agent.mapping.semantic import SemanticGrid

LABELS = ("grass", "sidewalk", "tree", "water", "stop_sign")


def run(frames: int = 200, size_m: float = 100.0, resolution_m: float = 0.25) -> dict[str, Any]:
    spec = GridSpec.square(size_m, resolution_m, -size_m / 2, -size_m / 2)
    grid = SemanticGrid(spec, LABELS)
    intr = Intrinsics(352, 352, 300, 300, 176, 176)
    mount = Mount(pitch_deg=60)
    rng = np.random.default_rng(0)
    normal = CostParams(
        LABELS, {"sidewalk": 3.0, "grass": 0.5}, 1.0, 1.0, ("tree", "water"), 2.0, "normal"
    )
    low = CostParams(LABELS, {}, 1.0, 2.0, ("tree", "water"), 2.0, "low_battery")
    # a field with scattered trees, seen from a vehicle flying a lawnmower pattern
    base = rng.random((352, 352, 5)).astype(np.float32) * 0.2
    base[..., 0] += 0.6
    cm = build_costmap(spec, grid.probs, grid.known, normal)
    times, rebuild = [], []
    for k in range(frames):
        probs = base.copy()
        y, x = rng.integers(20, 332, 2)
        probs[y - 10 : y + 10, x - 10 : x + 10, 2] = 0.95  # a tree in view
        t = k * 0.2
        pose = Pose(-40 + (k % 80) * 1.0, -40 + (k // 80) * 10.0, -6.0, 0.0)
        t0 = time.perf_counter()
        obs = project_frame(probs, intr, mount, pose, spec)
        win = grid.update(obs, t)
        cm, _ = update_costmap(cm, grid.probs, grid.known, win)
        times.append((time.perf_counter() - t0) * 1000)
        if k % 20 == 19:
            t0 = time.perf_counter()
            build_costmap(spec, grid.probs, grid.known, low)
            rebuild.append((time.perf_counter() - t0) * 1000)
    return {
        "grid": f"{spec.rows}x{spec.cols}",
        "labels": len(LABELS),
        "update_ms_median": statistics.median(times),
        "update_ms_p90": float(np.percentile(times, 90)),
        "rebuild_ms_median": statistics.median(rebuild),
        "rebuild_ms_max": max(rebuild),
    }
