"""Raised objects (a stop sign's plate 2 m up on its pole), on frames of the independent
renderer: placed at their true ground position, mapped by an approach although the ground
under them was seen long before the plate came into view, and a blob cut by the image border
is no evidence either way."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from agent.config import load_config
from agent.mapping.camera_model import Pose
from agent.mapping.raised import find_raised
from agent.rules import load_rules
from agent.service import make_segmenter
from agent.world_model import WorldModel, camera_model
from sitl.agent_sim import fit_map
from sitl.camera_stream import _raycaster
from sitl.scenario import load_scenario, scenario_path
from sitl.world import Scene

ROOT = Path(__file__).resolve().parents[2]
SIGN = (17.2, 1.0)  # config/scenarios/paper.yaml


@pytest.fixture(scope="module")
def setup():  # type: ignore[no-untyped-def]
    cfg = fit_map(
        load_config(ROOT / "config" / "agent.yaml"), load_scenario(scenario_path("paper"))
    )
    scene = Scene(load_scenario(scenario_path("paper")))
    return cfg, scene, _raycaster(scene, cfg.camera, 0), make_segmenter(cfg)


def _approach(setup, heights):  # type: ignore[no-untyped-def]
    cfg, scene, rr, seg = setup
    cfg = cfg.model_copy(update={"map": cfg.map.model_copy(update={"raised_labels_m": heights})})
    wm = WorldModel(cfg, load_rules(cfg.rules_file), "normal")
    for i, n in enumerate(np.arange(8.0, 17.0, 0.25)):
        img, _ = rr.render(n, 0.8, -5.0, 0.0)
        wm.observe(seg.segment(img, wm.labels), Pose(n, 0.8, -5.0, 0.0), 0.2 * i)
    return wm


def test_a_sign_on_a_pole_is_placed_where_it_stands(setup) -> None:  # type: ignore[no-untyped-def]
    cfg, _, rr, seg = setup
    intr, mount = camera_model(cfg.camera)
    k = 4
    for north, east, yaw in ((13.0, 0.8, 0.0), (14.5, -0.5, 0.3), (15.5, 2.0, -0.4)):
        img, _ = rr.render(north, east, -5.0, yaw)
        probs = seg.segment(img, ("grass", "sidewalk", "tree", "water", "stop_sign"))
        found = [
            f
            for f in find_raised(probs[..., k], 2.0, intr, mount, Pose(north, east, -5.0, yaw))
            if f.whole
        ]
        assert len(found) == 1
        assert math.dist((found[0].north_m, found[0].east_m), SIGN) < 0.2
        # on the ground instead, the same blob lands metres beyond the sign
        flat = find_raised(probs[..., k], 1e-6, intr, mount, Pose(north, east, -5.0, yaw))
        assert math.dist((flat[0].north_m, flat[0].east_m), SIGN) > 1.0


def test_an_approach_maps_the_sign_at_its_place(setup) -> None:  # type: ignore[no-untyped-def]
    wm = _approach(setup, {"stop_sign": 2.0})
    signs = wm.view.stop_signs
    assert len(signs) == 1 and math.dist(signs[0], SIGN) < 0.3
    # without the height the plate is projected onto the ground: no sign where it stands
    flat = _approach(setup, {})
    assert all(math.dist(s, SIGN) > 1.0 for s in flat.view.stop_signs)


def test_a_blob_cut_by_the_image_border_is_no_evidence(setup) -> None:  # type: ignore[no-untyped-def]
    cfg, _, rr, seg = setup
    intr, mount = camera_model(cfg.camera)
    # the approach frame where the plate enters at the top of the image
    for north in np.arange(2.0, 14.0, 0.1):
        img, lab = rr.render(north, 0.8, -5.0, 0.0)
        rows = np.nonzero((lab == 4).any(axis=1))[0]
        if len(rows) > 12 and rows[0] == 0:
            break
    else:
        raise AssertionError("no frame with the plate cut by the border")
    probs = seg.segment(img, ("grass", "sidewalk", "tree", "water", "stop_sign"))
    found = find_raised(probs[..., 4], 2.0, intr, mount, Pose(north, 0.8, -5.0, 0.0))
    assert found and not any(f.whole for f in found)


def test_a_tall_obstacle_is_mapped_from_where_it_meets_the_ground(setup) -> None:  # type: ignore[no-untyped-def]
    """A tree dome's top, projected onto the ground, lands metres behind the tree: with its
    blob cut at 2 m beyond its ground edge the mapped tree is nearer the true crown."""
    cfg, scene, rr, seg = setup

    def tree_error(depths: dict[str, float]) -> tuple[float, float]:
        c = cfg.model_copy(
            update={"map": cfg.map.model_copy(update={"tall_obstacle_depth_m": depths})}
        )
        wm = WorldModel(c, load_rules(c.rules_file), "normal")
        for i, n in enumerate(np.arange(2.0, 7.0, 0.25)):  # towards the tree at (10, 1.6)
            img, _ = rr.render(n, 1.6, -5.0, 0.0)
            wm.observe(seg.segment(img, wm.labels), Pose(n, 1.6, -5.0, 0.0), 0.2 * i)
        k = wm.labels.index("tree")
        tree = wm.sgrid.known & (wm.sgrid.probs[..., k] > 0.5)
        ii, jj = np.nonzero(tree)
        north = wm.grid.origin_n_m + (ii + 0.5) * wm.grid.resolution_m
        east = wm.grid.origin_e_m + (jj + 0.5) * wm.grid.resolution_m
        near = np.hypot(north - 10.0, east - 1.6) < 4.0
        beyond = (np.hypot(north - 10.0, east - 1.6) - 0.8)[near]
        return float(np.percentile(beyond, 95)), float(near.sum())

    full, _ = tree_error({})
    cut, cells = tree_error({"tree": 2.0})
    # the flat projection smears the dome beyond its crown (ellipse palette 1.09 m, colour
    # histogram 0.71 m); cut, the tree stays within 0.5 m of its crown and is still mapped
    assert full > cut + 0.2
    assert cut < 0.5 and cells > 20


def _run_bottoms(mask: np.ndarray) -> np.ndarray:
    """(H, W) the lowest row of each pixel's vertical run of `mask` in its column (a
    reversed cumulative minimum over the frame; where there is no run, the bottom row)."""
    h = mask.shape[0]
    below = np.zeros_like(mask)
    below[:-1] = mask[1:]
    idx = np.where(mask & ~below, np.arange(h)[:, None], h)
    return np.minimum(np.minimum.accumulate(idx[::-1], axis=0)[::-1], h - 1)


@pytest.mark.parametrize("seed", range(24))
def test_hidden_behind_is_the_whole_frames_projection_and_run_bottoms(seed: int) -> None:
    """The compiled pass against numpy's form: every pixel projected to the ground
    (`image_to_ground`, NaN above the horizon), each blob pixel's run bottom by a reversed
    cumulative minimum, hidden where the two ground points are more than the depth apart
    (or either is not on the ground). Frames with several runs per column, runs on the
    image's bottom row, single pixels, NaN probabilities, the horizon in view, and one
    label's channel of an (H, W, n) frame, as the flight passes it."""
    from agent.mapping.camera_model import Intrinsics, Mount, image_to_ground
    from agent.mapping.raised import PRESENT, hidden_behind

    rng = np.random.default_rng(seed)
    h, w = (int(x) for x in rng.integers(8, 90, 2))
    intr = Intrinsics(w, h, rng.uniform(40, 140), rng.uniform(40, 140), w / 2, h / 2)
    mount = Mount(float(rng.uniform(10, 80)))
    pose = Pose(*rng.uniform(-5, 5, 2), -rng.uniform(1, 8), rng.uniform(-3, 3))
    prob = np.zeros((h, w), np.float32)
    for _ in range(int(rng.integers(1, 6))):
        r, c = rng.integers(0, h), rng.integers(0, w)
        prob[r : r + rng.integers(1, h), c : c + rng.integers(1, w)] = rng.uniform(0.4, 1.0)
    prob[rng.random((h, w)) < 0.05] = np.nan
    prob[rng.random((h, w)) < 0.03] = 1.0
    vv, uu = np.mgrid[0:h, 0:w]
    uv = np.column_stack([uu.ravel(), vv.ravel()]).astype(np.float64)
    ground = image_to_ground(intr, mount, pose, uv).reshape(h, w, 2)
    mask = prob >= PRESENT
    d = ground - ground[_run_bottoms(mask), uu]
    with np.errstate(invalid="ignore"):
        want = mask & ~(np.sqrt(d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) <= 2.0)
    stacked = np.stack([rng.random((h, w)).astype(np.float32), prob], axis=2)
    for frame in (prob, stacked[..., 1]):
        assert np.array_equal(hidden_behind(frame, 2.0, intr, mount, pose), want)


def test_hidden_behind_hides_the_blob_only_beyond_its_depth() -> None:
    """A tall blob seen from above: its lower pixels stay, those far up its column (their
    ground point metres beyond its foot) are hidden, and nothing outside it is."""
    from agent.mapping.camera_model import Intrinsics, Mount
    from agent.mapping.raised import hidden_behind

    intr, mount = Intrinsics(160, 120, 140.0, 140.0, 80.0, 60.0), Mount(45.0)
    prob = np.zeros((120, 160))
    prob[20:110, 70:90] = 1.0
    hid = hidden_behind(prob, 2.0, intr, mount, Pose(0.0, 0.0, -5.0, 0.0))
    assert not hid[prob < 0.5].any()
    assert not hid[100:110, 70:90].any() and hid[20:30, 70:90].all()


@pytest.mark.parametrize("seed", range(10))
def test_any_at_least_finds_a_present_pixel_in_a_frame_or_a_channel(seed: int) -> None:
    from agent.mapping.raised import PRESENT, _any_at_least

    rng = np.random.default_rng(seed)
    h, w = rng.integers(1, 40, 2)
    prob = rng.random((h, w)).astype(np.float32) * rng.choice([0.6, 1.0, 2.0])
    prob[rng.random((h, w)) < 0.05] = np.nan  # not the label
    if seed % 3 == 0:
        prob[prob >= PRESENT] = 0.0  # no such object in view
    stacked = np.stack([rng.random((h, w)).astype(np.float32), prob], axis=2)
    for frame in (prob, stacked[..., 1]):
        assert _any_at_least(frame, PRESENT) == bool((prob >= PRESENT).any())
