"""The agent's camera model against the simulator's independent one (`sitl.optics`, ray cast
by `sitl.raycast`): known ground points land on the same pixels, and a frame's truth labels
projected by the agent's `project_frame` land on the scene's true terrain. A camera-model bug
on either side (pitch, principal point, yaw sense, mount offset) fails here; the negative
controls show the checks are sharp enough to see a 1-degree or 4-pixel error."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from agent.config import CameraConfig
from agent.mapping.camera_model import Mount, Pose, project
from agent.mapping.projection import project_frame
from agent.world_model import camera_model
from sitl.optics import CameraPose, Lens
from sitl.raycast import RaycastRenderer, RenderOptions
from sitl.scenario import LABELS, load_scenario
from sitl.world import Scene

ROOT = Path(__file__).resolve().parents[2]


def _lens(intr) -> Lens:  # type: ignore[no-untyped-def]
    return Lens(intr.width_px, intr.height_px, intr.fx_px, intr.fy_px, intr.cx_px, intr.cy_px)


@pytest.mark.parametrize("seed", range(5))
def test_ground_points_land_on_the_same_pixels(seed: int) -> None:
    g = np.random.default_rng(seed)
    cfg = CameraConfig(
        pitch_deg=float(g.uniform(35, 85)),
        forward_m=float(g.uniform(-0.2, 0.2)),
        right_m=float(g.uniform(-0.1, 0.1)),
        down_m=float(g.uniform(0, 0.1)),
        cx_px=float(g.uniform(150, 200)),
    )
    intr, mount = camera_model(cfg)
    pose = Pose(
        float(g.uniform(-20, 20)),
        float(g.uniform(-20, 20)),
        float(g.uniform(-12, -2)),
        float(g.uniform(-math.pi, math.pi)),
    )
    pts = np.column_stack(
        [
            g.uniform(-30, 30, 200) + pose.north_m,
            g.uniform(-30, 30, 200) + pose.east_m,
            np.zeros(200),
        ]
    )
    ours, front = project(intr, mount, pose, pts)
    cam = CameraPose.of_vehicle(
        pose.north_m,
        pose.east_m,
        pose.down_m,
        pose.yaw_rad,
        mount.pitch_deg,
        (mount.forward_m, mount.right_m, mount.down_m),
    )
    theirs, front2 = cam.to_pixels(_lens(intr), pts)
    assert np.array_equal(front, front2)
    assert front.sum() > 20
    np.testing.assert_allclose(ours[front], theirs[front], atol=1e-6)
    # negative control: a 1-degree pitch error moves the pixels by more than a pixel
    bad = dataclasses.replace(mount, pitch_deg=mount.pitch_deg + 1.0)
    off, _ = project(intr, bad, pose, pts)
    visible = front & (np.abs(theirs[:, 0]) < 400) & (np.abs(theirs[:, 1]) < 400)
    assert np.median(np.linalg.norm(off[visible] - theirs[visible], axis=1)) > 1.0


def _terrain_agreement(mount: Mount, cx_shift_px: float = 0.0) -> float:
    """Share of the cells the agent's projection of a rendered frame's labels claims, whose
    label is the scene's true terrain there (near the sidewalk band, ground labels only)."""
    sc = load_scenario(ROOT / "config" / "scenarios" / "open.yaml")
    scene = Scene(sc)
    intr, _ = camera_model(CameraConfig())
    rr = RaycastRenderer(scene, _lens(intr), 60.0, options=RenderOptions(), seed=1)
    scores = []
    for north, east, yaw in (
        (15.0, 0.0, 0.0),
        (15.5, 3.0, 0.4),
        (25.0, -2.0, math.pi),
        (19.0, -8.0, math.pi / 2),
    ):
        pose = Pose(north, east, -5.0, yaw)
        _, labels = rr.render(pose.north_m, pose.east_m, pose.down_m, pose.yaw_rad)
        ground = (labels == LABELS.index("grass")) | (labels == LABELS.index("sidewalk"))
        probs = np.zeros((*labels.shape, 2), np.float32)
        probs[..., 0] = labels == LABELS.index("sidewalk")
        probs[..., 1] = ground
        shifted = dataclasses.replace(intr, cx_px=intr.cx_px + cx_shift_px)
        obs = project_frame(probs, shifted, mount, pose, scene.spec)
        w = obs.window
        truth = scene.ground_labels[w.i0 : w.i1, w.j0 : w.j1] == LABELS.index("sidewalk")
        claimed = obs.valid & (obs.probs[..., 1] > 0.99)  # well inside ground pixels
        said_sidewalk = obs.probs[..., 0] > 0.5
        inter = (claimed & said_sidewalk & truth).sum()
        union = (claimed & (said_sidewalk | truth)).sum()
        scores.append(inter / max(union, 1))
    return float(np.mean(scores))


def test_rendered_labels_project_onto_the_true_terrain() -> None:
    right = _terrain_agreement(Mount(60.0))
    assert right > 0.98
    # negative controls: the agent's model off by a degree of pitch, or a few pixels of
    # principal point, and the same check sees it
    assert _terrain_agreement(Mount(61.0)) < 0.9
    assert _terrain_agreement(Mount(60.0), cx_shift_px=4.0) < right - 0.02
