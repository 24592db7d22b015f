"""Camera render benchmark: `safenav bench render` (the paper scene, 640x480, noise on)."""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

from agent.mapping.camera_model import Intrinsics, Mount, Pose
from sitl.render import render
from sitl.scenario import load_scenario, scenario_path
from sitl.world import Scene


def run(scenario: str = "paper", frames: int = 200) -> dict[str, Any]:
    scene = Scene(load_scenario(scenario_path(scenario)))
    intr, mount = Intrinsics(640, 480, 400, 400, 320, 240), Mount(pitch_deg=60)
    rng = np.random.default_rng(0)
    ms = []
    for k in range(frames):
        pose = Pose(k * 0.2, 0.5 * np.sin(k / 10), -5.0, 0.05 * k)
        t0 = time.perf_counter()
        render(scene.appearance, scene.spec, intr, mount, pose, noise_std=3.0, rng=rng)
        ms.append((time.perf_counter() - t0) * 1000)
    return {
        "scenario": scenario,
        "size": "640x480",
        "ms_median": statistics.median(ms[5:]),
        "ms_p90": float(np.percentile(ms[5:], 90)),
    }
