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
