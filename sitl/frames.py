"""Labelled frames for calibrating and scoring segmenters: the independent renderer's images
and truth labels from random poses over randomised scenes (`python -m sitl frames`)."""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from pathlib import Path

import cv2
import numpy as np

from agent.config import CameraConfig

from .camera_stream import _raycaster
from .raycast import RAY_LABELS
from .scenario import Scenario
from .world import Scene


def labelled_frames(
    sc: Scenario, cfg: CameraConfig, seeds: Sequence[int], per_seed: int
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(image, labels) pairs: `per_seed` poses over each seed's randomised scene at the
    scenario's altitude (+-0.5 m): half along the start-goal corridor with any heading,
    half 3-7 m from an object (a stop sign, a tree, a water patch), facing it, so that rare
    labels are seen too."""
    from agent.evaluation.campaign import randomised

    for seed in seeds:
        scene_sc = randomised(sc, seed).model_copy(
            update={"camera": sc.camera.model_copy(update={"renderer": "raycast"})}
        )
        scene = Scene(scene_sc, seed=seed)
        rr = _raycaster(scene, cfg, seed)
        g = np.random.default_rng([seed, 0xF4A])
        (sn, se), (gn, ge) = sc.start_ne_m, sc.goal_ne_m
        # objects by kind (each kind as likely, however many of it there are): (north, east,
        # facing from the start only, nearest, farthest); a stop sign is seen from its front
        # (it faces the scenario's start) and close enough to see its plate 2 m up
        kinds = [
            [(n, e, True, 3.0, 5.0) for n, e in scene.stop_signs],
            [(t.north_m, t.east_m, False, 3.0, 7.0) for t in scene.trees],
            [(*p.centre_ne_m, False, 3.0, 7.0) for p in sc.terrain.patches if p.centre_ne_m],
        ]
        kinds = [k for k in kinds if k]
        for k in range(per_seed):
            d = -(sc.altitude_m + g.uniform(-0.5, 0.5))
            if k % 2 and kinds:
                group = kinds[int(g.integers(len(kinds)))]
                tn, te, front, near, far = group[int(g.integers(len(group)))]
                # the bearing from the camera to the object (NED: atan2(east, north))
                from_start = math.atan2(te - se, tn - sn)
                bearing = (
                    from_start + g.uniform(-0.5, 0.5) if front else g.uniform(-math.pi, math.pi)
                )
                dist = g.uniform(near, far)
                n, e = tn - dist * math.cos(bearing), te - dist * math.sin(bearing)
                yaw = bearing + g.uniform(-0.3, 0.3)
            else:
                t = g.uniform(0, 1)
                n = sn + t * (gn - sn) + g.uniform(-6, 6)
                e = se + t * (ge - se) + g.uniform(-6, 6)
                yaw = g.uniform(-math.pi, math.pi)
            yield rr.render(n, e, d, yaw)


def write_frames(
    sc: Scenario, cfg: CameraConfig, seeds: Sequence[int], per_seed: int, out: Path
) -> int:
    """Frames as out/frames/NNNN.png, labels as out/labels/NNNN.png (+ labels/names.txt)."""
    (out / "frames").mkdir(parents=True, exist_ok=True)
    (out / "labels").mkdir(parents=True, exist_ok=True)
    (out / "labels" / "names.txt").write_text("\n".join(RAY_LABELS) + "\n")
    k = 0
    for k, (img, lab) in enumerate(labelled_frames(sc, cfg, seeds, per_seed), start=1):
        cv2.imwrite(str(out / "frames" / f"{k:04d}.png"), img)
        cv2.imwrite(str(out / "labels" / f"{k:04d}.png"), lab)
    return k
