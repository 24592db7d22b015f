"""Camera model and ground projection: known points land where they should."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from agent.mapping.camera_model import (
    Intrinsics,
    Mount,
    Pose,
    ground_to_image,
    image_to_ground,
    project,
)
from agent.mapping.grid import GridSpec
from agent.mapping.projection import project_frame

INTR = Intrinsics(352, 352, 300.0, 300.0, 176.0, 176.0)


def test_nadir_camera_sees_the_point_below_at_the_centre():
    pose = Pose(10.0, -4.0, -5.0, 0.3)
    uv, ok = project(INTR, Mount(pitch_deg=90), pose, np.array([[10.0, -4.0, 0.0]]))
    assert ok[0]
    np.testing.assert_allclose(uv[0], [176.0, 176.0], atol=1e-9)
    # 1 m forward (north at yaw 0) appears above the centre: image up = forward
    uv, _ = project(INTR, Mount(pitch_deg=90), Pose(0, 0, -5, 0.0), np.array([[1.0, 0.0, 0.0]]))
    np.testing.assert_allclose(uv[0], [176.0, 176.0 - 300.0 / 5.0], atol=1e-9)


@pytest.mark.parametrize("pitch", [30.0, 60.0, 90.0])
@pytest.mark.parametrize("yaw", [0.0, 1.0, -2.5])
def test_project_and_back_to_the_ground(pitch, yaw):
    mount = Mount(pitch_deg=pitch, forward_m=0.1, down_m=0.05)
    pose = Pose(3.0, 2.0, -6.0, yaw)
    rng = np.random.default_rng(0)
    uv = rng.uniform([0, 200], [351, 351], (50, 2))
    ground = image_to_ground(INTR, mount, pose, uv)
    ok = np.isfinite(ground).all(axis=1)
    assert ok.sum() > 40
    pts = np.column_stack([ground[ok], np.zeros(ok.sum())])
    back, front = project(INTR, mount, pose, pts)
    assert front.all()
    np.testing.assert_allclose(back, uv[ok], atol=1e-6)


def test_pitched_camera_landmark_pixel():
    """A landmark 10 m ahead of a camera 5 m up pitched so it looks at it: image centre."""
    pitch = math.degrees(math.atan2(5.0, 10.0))
    uv, ok = project(INTR, Mount(pitch_deg=pitch), Pose(0, 0, -5, 0), np.array([[10.0, 0.0, 0.0]]))
    assert ok[0]
    np.testing.assert_allclose(uv[0], [176.0, 176.0], atol=1e-9)


def test_projected_window_and_horizon_mask():
    grid = GridSpec.square(100, 0.25, -50, -50)
    probs = np.ones((352, 352, 2), np.float32)
    obs = project_frame(probs, INTR, Mount(pitch_deg=20), Pose(0, 0, -5, 0), grid, max_range_m=30)
    assert not obs.window.empty and obs.valid.any()
    i, j = np.nonzero(obs.valid)
    north = grid.origin_n_m + (obs.window.i0 + i + 0.5) * 0.25
    east = grid.origin_e_m + (obs.window.j0 + j + 0.5) * 0.25
    assert north.min() > 0  # only ahead of the camera
    assert np.hypot(north, east).max() <= 30.0 + 0.25
    assert np.all(obs.probs[obs.valid] > 0.99)


def test_bad_inputs():
    grid = GridSpec.square(20, 0.25, -10, -10)
    with pytest.raises(ValueError, match="float32"):
        project_frame(np.ones((352, 352, 2)), INTR, Mount(), Pose(0, 0, -5, 0), grid)
    with pytest.raises(ValueError, match="shape|\\(352"):
        project_frame(np.ones((10, 10, 2), np.float32), INTR, Mount(), Pose(0, 0, -5, 0), grid)
    with pytest.raises(ValueError, match="not finite"):
        project_frame(
            np.ones((352, 352, 2), np.float32), INTR, Mount(), Pose(math.nan, 0, -5, 0), grid
        )
    # on the ground: nothing is projected (not garbage)
    obs = project_frame(np.ones((352, 352, 2), np.float32), INTR, Mount(), Pose(0, 0, 0, 0), grid)
    assert obs.window.empty


def _warped_in_chunks_of_four(probs, mount, pose, grid, win):
    """The window's probabilities as OpenCV's mixChannels split and warpPerspective gave."""
    G = grid.cell_to_world() @ np.array([[1.0, 0, win.j0], [0, 1.0, win.i0], [0, 0, 1.0]])
    M = ground_to_image(INTR, mount, pose) @ G
    n, (h, w) = probs.shape[2], (win.i1 - win.i0, win.j1 - win.j0)
    chunks = [np.empty((*probs.shape[:2], min(4, n - k)), np.float32) for k in range(0, n, 4)]
    cv2.mixChannels([probs], chunks, [c for k in range(n) for c in (k, k)])
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    warped = [cv2.warpPerspective(c, M, (w, h), flags=flags).reshape(h, w, -1) for c in chunks]
    return np.concatenate(warped, axis=2)


@pytest.mark.parametrize("n", [2, 5, 9])
def test_zeroed_labels_project_as_a_zeroed_frame_and_the_split_as_opencvs(n: int) -> None:
    """`zero_labels` gives what zeroing those channels of a copy gave, bit for bit (a chunk
    of zeroed labels only is not warped), and the split into chunks of four warps
    as OpenCV's mixChannels split into them, bit for bit."""
    grid = GridSpec.square(100, 0.25, -50, -50)
    rng = np.random.default_rng(n)
    probs = rng.random((352, 352, n)).astype(np.float32)
    pose, mount = Pose(1.0, -2.0, -6.0, 0.4), Mount(pitch_deg=45)
    full = project_frame(probs, INTR, mount, pose, grid, max_range_m=12)
    want = _warped_in_chunks_of_four(probs, mount, pose, grid, full.window)
    assert full.probs.tobytes() == want.tobytes()
    for zero in [(n - 1,), (0, n - 1), tuple(range(4, n)), tuple(range(n))]:
        zeroed = probs.copy()
        zeroed[..., list(zero)] = 0.0
        want = project_frame(zeroed, INTR, mount, pose, grid, max_range_m=12)
        got = project_frame(probs, INTR, mount, pose, grid, max_range_m=12, zero_labels=zero)
        assert got.window == want.window and np.array_equal(got.valid, want.valid)
        assert got.probs.tobytes() == want.probs.tobytes()
    assert full.valid.any()


def _seen_by_numpy(M, win, grid, margin, centre, max_range_m, intr):
    """The numpy form `seen_cells` replaced: the window's meshgrid through M, then hypot."""
    jj, ii = np.meshgrid(
        np.arange(win.j1 - win.j0, dtype=np.float64), np.arange(win.i1 - win.i0, dtype=np.float64)
    )
    depth = M[2, 0] * jj + M[2, 1] * ii + M[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (M[0, 0] * jj + M[0, 1] * ii + M[0, 2]) / depth
        v = (M[1, 0] * jj + M[1, 1] * ii + M[1, 2]) / depth
    north = grid.origin_n_m + (win.i0 + ii + 0.5) * grid.resolution_m
    east = grid.origin_e_m + (win.j0 + jj + 0.5) * grid.resolution_m
    return (
        (depth > 1e-6)
        & (u >= margin)
        & (u <= intr.width_px - 1 - margin)
        & (v >= margin)
        & (v <= intr.height_px - 1 - margin)
        & (np.hypot(north - centre[0], east - centre[1]) <= max_range_m)
    )


def test_seen_cells_are_the_numpy_masks_bit_for_bit() -> None:
    """Random poses (looking down to past the horizon), windows about the camera, margins
    and ranges; most windows hold cells seen and cells not."""
    mixed = [_seen_cells_case(seed) for seed in range(40)]
    assert sum(mixed) >= 20


def _seen_cells_case(seed: int) -> bool:
    from agent.mapping.camera_model import camera_in_ned
    from agent.mapping.grid import Window
    from agent.mapping.projection import seen_cells

    rng = np.random.default_rng(seed)
    grid = GridSpec.square(100, 0.25, -50, -50)
    mount = Mount(pitch_deg=float(rng.uniform(-10, 90)))
    pose = Pose(*rng.uniform(-20, 20, 2), -float(rng.uniform(0.5, 12)), float(rng.uniform(-4, 4)))
    ci, cj = grid.cell_of(pose.north_m, pose.east_m)  # a window about the camera
    i0, j0 = ci - int(rng.integers(0, 60)), cj - int(rng.integers(0, 60))
    win = Window(i0, i0 + int(rng.integers(1, 120)), j0, j0 + int(rng.integers(1, 120)))
    G = grid.cell_to_world() @ np.array([[1.0, 0, win.j0], [0, 1.0, win.i0], [0, 0, 1.0]])
    intr = Intrinsics(320, 200, 260.0, 250.0, 150.0, 110.0)  # not square: width is not height
    M = ground_to_image(intr, mount, pose) @ G
    _, c = camera_in_ned(mount, pose)
    margin, max_range = float(rng.choice([0.0, 2.0])), float(rng.choice([12.0, 30.0, np.inf]))
    got = np.empty((win.i1 - win.i0, win.j1 - win.j0), np.bool_)
    seen_cells(
        M, win.i0, win.j0, intr.width_px, intr.height_px, margin,
        grid.origin_n_m, grid.origin_e_m, grid.resolution_m, c[0], c[1], max_range, got,
    )  # fmt: skip
    want = _seen_by_numpy(M, win, grid, margin, c, max_range, intr)
    assert np.array_equal(got, want)
    return bool(want.any() and not want.all())


def _footprint_by_numpy(intr, mount, pose, grid, max_range_m):  # type: ignore[no-untyped-def]
    """The numpy form `_footprint` replaced: the border's ground points, cut at the range
    along their rays, their extent in cells."""
    from agent.mapping.camera_model import camera_in_ned
    from agent.mapping.grid import Window
    from agent.mapping.projection import _border

    pts = image_to_ground(intr, mount, pose, _border(intr.width_px, intr.height_px))
    _, c = camera_in_ned(mount, pose)
    ok = np.isfinite(pts).all(axis=1)
    if not ok.any():
        return Window.none()
    pts = pts[ok]
    d = pts - c[None, :2]
    dist = np.linalg.norm(d, axis=1)
    far = dist > max_range_m
    pts[far] = c[None, :2] + d[far] / dist[far, None] * max_range_m
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    r = grid.resolution_m
    i0 = int(np.floor((lo[0] - grid.origin_n_m) / r))
    i1 = int(np.ceil((hi[0] - grid.origin_n_m) / r)) + 1
    j0 = int(np.floor((lo[1] - grid.origin_e_m) / r))
    j1 = int(np.ceil((hi[1] - grid.origin_e_m) / r)) + 1
    return Window(max(0, i0), min(grid.rows, i1), max(0, j0), min(grid.cols, j1))


def test_the_compiled_footprint_window_is_numpys() -> None:
    """Random poses, from looking down to looking above the horizon (no ground: the empty
    window), on a lens that is not square, with ranges that cut and that do not; windows
    inside the grid and clipped by its edge."""
    from agent.mapping.projection import _footprint_window

    intr = Intrinsics(320, 200, 260.0, 250.0, 150.0, 110.0)
    kinds = set()
    for seed in range(200):
        rng = np.random.default_rng(seed)
        grid = GridSpec.square(float(rng.choice([20, 100])), 0.25, -10, -10)
        mount = Mount(pitch_deg=float(rng.uniform(-30, 90)))
        pose = Pose(*rng.uniform(-20, 20, 2), -float(rng.uniform(0.5, 12)), rng.uniform(-4, 4))
        max_range = float(rng.choice([5.0, 12.0, 30.0, np.inf]))
        want = _footprint_by_numpy(intr, mount, pose, grid, max_range)
        assert _footprint_window(intr, mount, pose, grid, max_range) == want, seed
        edge = want.i0 == 0 or want.j0 == 0 or want.i1 == grid.rows or want.j1 == grid.cols
        kinds.add("none" if want.empty else "edge" if edge else "inside")
    assert kinds == {"none", "edge", "inside"}
