"""Scenario files, scenes, ground truth and the camera renderer's geometry."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from agent.mapping.camera_model import Intrinsics, Mount, Pose, project
from agent.mapping.grid import GridSpec
from sitl.render import render
from sitl.scenario import LABELS, ScenarioError, load_scenario
from sitl.world import Scene

SCENARIOS = sorted(Path("config/scenarios").glob("*.yaml"))
PAPER = Path("config/scenarios/paper.yaml")


@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_every_scenario_file_validates_and_builds(path):
    sc = load_scenario(path)
    scene = Scene(sc)
    assert scene.appearance.shape == (*scene.spec.shape, 3)
    assert scene.label_at(*sc.start_ne_m) not in ("tree", "water", "outside")
    assert scene.label_at(*sc.goal_ne_m) not in ("tree", "water", "outside")


def test_the_scenarios_cover_each_rule():
    names = {load_scenario(p).name for p in SCENARIOS}
    assert {
        "paper",
        "speed",
        "buffer",
        "sidewalk",
        "stop",
        "preference",
        "low_battery",
        "stress",
    } <= names
    paper = Scene(load_scenario(PAPER))
    assert paper.label_at(20.0, 0.0) == "sidewalk"
    assert paper.stop_signs and paper.trees
    # the two trees by the direct line: inside the 2 m buffer, outside the crown
    by_line = [t for t in paper.trees if abs(t.north_m - 18.4) > 0.5]
    assert len(by_line) == 2
    assert all(0.5 < paper.dist_o_m(t.north_m, 0.0) < 2.0 for t in by_line)
    # the hedge south of the band: closed but for one gap, where the stop sign stands
    hedge = sorted(t.east_m for t in paper.trees if abs(t.north_m - 18.4) <= 0.5)
    gaps = [(a, b) for a, b in zip(hedge, hedge[1:], strict=False) if b - a > 2.0]
    assert len(gaps) == 1
    ((sign_n, sign_e),) = paper.stop_signs
    assert gaps[0][0] < sign_e < gaps[0][1] and sign_n < 18.4


@pytest.mark.parametrize(
    ("old", "new", "field", "fragment"),
    [
        ("base: grass", "base: lawn", "terrain.base", "unknown label 'lawn'"),
        ("start_ne_m: [0, 0]", "start_ne_m: [10, 1.5]", "start_ne_m", "inside the tree"),
        ("goal_ne_m: [40, 0]", "goal_ne_m: [80, 0]", "goal_ne_m", "outside the world"),
        ("altitude_m: 5", "altitude_m: high", "altitude_m", "valid number"),
        ("seed: 0", "sead: 0", "sead", "unknown key"),
    ],
)
def test_bad_scenarios_say_where(tmp_path, old, new, field, fragment):
    text = PAPER.read_text()
    assert old in text
    bad = text.replace(old, new, 1)
    p = tmp_path / "bad.yaml"
    p.write_text(bad)
    with pytest.raises(ScenarioError) as e:
        load_scenario(p)
    assert e.value.field == field and fragment in e.value.message, str(e.value)
    assert e.value.line == bad[: bad.index(new)].count("\n") + 1


def test_scenes_are_reproducible_per_seed():
    sc = load_scenario("config/scenarios/stress.yaml")
    a, b, c = Scene(sc, seed=3), Scene(sc, seed=3), Scene(sc, seed=4)
    assert a.trees == b.trees and np.array_equal(a.appearance, b.appearance)
    assert a.trees != c.trees
    assert len(a.trees) >= 30


def test_ground_truth_distance_is_exact_for_discs():
    scene = Scene(load_scenario(PAPER))
    t = scene.trees[0]
    assert scene.dist_o_m(t.north_m + 3.0, t.east_m) == pytest.approx(3.0 - t.radius_m)
    assert scene.dist_o_m(t.north_m, t.east_m) == 0.0
    assert scene.stop_sign_distance_m(17.2, 4.0) == pytest.approx(3.0)


@pytest.mark.parametrize("pitch", [90.0, 55.0])
def test_rendered_landmark_at_the_projected_pixel(pitch):
    spec = GridSpec(-10.0, -10.0, 0.05, 400, 400)
    raster = np.zeros((400, 400, 3), np.uint8)
    n, e = 4.0, 1.0
    i, j = spec.cell_of(n, e)
    raster[i - 2 : i + 3, j - 2 : j + 3] = 255  # a 0.25 m white square centred on the cell
    cn, ce = spec.centre(i, j)
    intr = Intrinsics(640, 480, 400.0, 400.0, 320.0, 240.0)
    mount = Mount(pitch_deg=pitch)
    pose = Pose(0.0 if pitch < 90 else 4.0, 0.0 if pitch < 90 else 1.0, -6.0, 0.15)
    img = render(raster, spec, intr, mount, pose).astype(float).sum(axis=2)
    img[img < 400] = 0
    ys, xs = np.nonzero(img)
    assert len(xs) > 4
    w = img[ys, xs]
    got = np.array([(xs * w).sum() / w.sum(), (ys * w).sum() / w.sum()])
    want, ok = project(intr, mount, pose, np.array([[cn, ce, 0.0]]))
    assert ok[0]
    assert np.hypot(*(got - want[0])) < 1.0


def test_render_time_budget_shape():
    """640x480 render of the paper scene works (its time is in `safenav bench render`)."""
    scene = Scene(load_scenario(PAPER))
    img = render(
        scene.appearance,
        scene.spec,
        Intrinsics(640, 480, 400, 400, 320, 240),
        Mount(pitch_deg=60),
        Pose(0, 0, -5, math.radians(10)),
        noise_std=3,
    )
    assert img.shape == (480, 640, 3) and img.dtype == np.uint8


@pytest.mark.parametrize("path", ["config/scenarios/stress.yaml", PAPER])
def test_object_masks_are_those_of_the_whole_grid(path):
    """Crowns and stop-sign octagons are labelled within each object's window of cells:
    the same cells as a test over the whole grid."""
    scene = Scene(load_scenario(path), seed=5)
    sp = scene.spec
    ii, jj = np.mgrid[0 : sp.rows, 0 : sp.cols]
    north = sp.origin_n_m + (ii + 0.5) * sp.resolution_m
    east = sp.origin_e_m + (jj + 0.5) * sp.resolution_m
    want = scene.ground_labels.copy()
    for t in scene.trees:
        want[np.hypot(north - t.north_m, east - t.east_m) < t.radius_m] = LABELS.index("tree")
    for n, e in scene.stop_signs:
        ang = np.arctan2(east - e, north - n)
        sector = np.mod(ang, math.pi / 4) - math.pi / 8
        octagon = np.hypot(north - n, east - e) <= 0.5 * math.cos(math.pi / 8) / np.cos(sector)
        want[octagon] = LABELS.index("stop_sign")
    assert scene.trees and np.array_equal(scene.labels, want)
