"""End to end: rendered frames -> real MJPEG stream -> OpenCV frame source -> colour
segmenter -> projection -> semantic grid -> per-mode cost maps and dist_o_m."""

from __future__ import annotations

import numpy as np

from agent.mapping.camera_model import Intrinsics, Mount, Pose
from agent.mapping.costmap import CostParams, build_costmap
from agent.mapping.grid import GridSpec
from agent.mapping.projection import project_frame
from agent.mapping.semantic import SemanticGrid
from agent.perception.camera import FrameSource
from agent.perception.color import ColorSegmenter
from agent.perception.palette import DEFAULT_PALETTE
from agent.rules import load_rules
from sitl.mjpeg import MjpegServer
from sitl.render import render

LABELS = ("grass", "sidewalk", "tree", "water", "stop_sign")


def scene() -> tuple[np.ndarray, GridSpec]:
    spec = GridSpec.square(40, 0.1, -5, -20)
    raster = np.zeros((*spec.shape, 3), np.uint8)
    raster[:] = DEFAULT_PALETTE["grass"].bgr
    ii, jj = np.mgrid[0 : spec.rows, 0 : spec.cols]
    north = spec.origin_n_m + (ii + 0.5) * 0.1
    east = spec.origin_e_m + (jj + 0.5) * 0.1
    raster[(east > -3.5) & (east < -1.5)] = DEFAULT_PALETTE["sidewalk"].bgr
    raster[np.hypot(north - 10.0, east - 2.0) < 0.6] = DEFAULT_PALETTE["tree"].bgr
    return raster, spec


def test_stream_to_cost_maps():
    raster, spec = scene()
    intr = Intrinsics(320, 240, 250, 250, 160, 120)
    mount = Mount(pitch_deg=50)
    pose = Pose(0.0, 0.0, -7.0, 0.0)
    rng = np.random.default_rng(1)
    server = MjpegServer(
        lambda: render(raster, spec, intr, mount, pose, noise_std=4, rng=rng), port=0, fps=15
    ).start()
    grid = GridSpec.square(40, 0.25, -5, -20)
    sg = SemanticGrid(grid, LABELS)
    seg = ColorSegmenter()
    try:
        with FrameSource(server.url) as src:
            seq = -1
            for _ in range(6):
                f = src.wait_newer(seq, 10.0)
                assert f is not None
                seq = f.seq
                probs = seg.segment(f.image_bgr, LABELS)
                sg.update(project_frame(probs, intr, mount, pose, grid), f.t_s)
    finally:
        server.stop()
    rules = load_rules("config/rules.yaml")
    maps = {
        m: build_costmap(
            grid,
            sg.probs,
            sg.known,
            CostParams.from_mode(rules.modes[m], LABELS, rules.obstacle_labels, 2.0),
        )
        for m in ("normal", "low_battery")
    }
    # the tree (0.6 m radius at (10, 2)) is an obstacle; 1.4 m from its edge the vehicle is
    # outside the normal buffer but inside the low-battery one
    for cm in maps.values():
        assert cm.lethal[grid.cell_of(10.0, 2.0)]
    p = (10.0, 4.0)
    assert not maps["normal"].lethal[grid.cell_of(*p)]
    assert maps["low_battery"].lethal[grid.cell_of(*p)]
    d = maps["normal"].dist_o_at(np.array([p[0]]), np.array([p[1]]))[0]
    assert abs(d - 1.4) < 0.35  # distance to the crown's cells: within a cell and a half
    # the sidewalk strip is seen and dearer than grass in normal mode only (rule 5)
    side, grass = grid.cell_of(8.0, -2.5), grid.cell_of(8.0, 6.0)
    assert maps["normal"].cost[side] > maps["normal"].cost[grass] + 1.0
    assert abs(maps["low_battery"].cost[side] - maps["low_battery"].cost[grass]) < 0.3
    assert sg.known[grid.cell_of(8.0, 0.0)] and not sg.known[grid.cell_of(-4.0, 0.0)]
