"""Camera render benchmark: `safenav bench render` (the paper scene, noise on): the
independent ray-cast renderer at the agent's 352x352 and at 640x480, beside the flat warp
renderer (the agent's own camera model) in the same run."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from agent.mapping.camera_model import Intrinsics, Mount, Pose
from sitl.optics import Lens
from sitl.raycast import RaycastRenderer, RenderOptions
from sitl.render import render
from sitl.scenario import load_scenario, scenario_path
from sitl.world import Scene


def _time(fn: Callable[[Pose], Any], frames: int) -> dict[str, float]:
    ms = []
    for k in range(frames):
        pose = Pose(k * 0.2, 0.5 * np.sin(k / 10), -5.0, 0.05 * k)
        t0 = time.perf_counter()
        fn(pose)
        ms.append((time.perf_counter() - t0) * 1000)
    return {"ms_median": statistics.median(ms[5:]), "ms_p90": float(np.percentile(ms[5:], 90))}


def run(scenario: str = "paper", frames: int = 200) -> dict[str, Any]:
    scene = Scene(load_scenario(scenario_path(scenario)))
    out: dict[str, Any] = {"scenario": scenario}
    for w, h, f in ((352, 352, 300.0), (640, 480, 400.0)):
        intr, mount = Intrinsics(w, h, f, f, w / 2, h / 2), Mount(pitch_deg=60)
        rr = RaycastRenderer(
            scene, Lens(w, h, f, f, w / 2, h / 2), 60.0, options=RenderOptions(noise_std=3.0)
        )
        rng = np.random.default_rng(0)

        def ray_frame(p: Pose, r: RaycastRenderer = rr) -> Any:
            return r.render(p.north_m, p.east_m, p.down_m, p.yaw_rad)

        def warp_frame(
            p: Pose, i: Intrinsics = intr, m: Mount = mount, g: np.random.Generator = rng
        ) -> Any:
            return render(scene.appearance, scene.spec, i, m, p, noise_std=3.0, rng=g)

        ray, warp = _time(ray_frame, frames), _time(warp_frame, frames)
        out[f"raycast_{w}x{h}"] = ray
        out[f"warp_{w}x{h}"] = warp
        out[f"raycast_over_warp_{w}x{h}"] = ray["ms_median"] / warp["ms_median"]
    return out
