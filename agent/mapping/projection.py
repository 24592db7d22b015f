"""Ground projection: a frame's per-label probabilities warped into a window of the world
grid, with a mask of the cells the frame actually saw (in front of the camera, inside the
image, within range; the horizon and beyond are excluded)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from numba import njit

from .camera_model import Intrinsics, Mount, Pose, camera_in_ned, ground_to_image, image_to_ground
from .grid import GridSpec, Window


@dataclass(frozen=True)
class Observation:
    window: Window
    probs: np.ndarray  # (h, w, n) float32 in the window
    valid: np.ndarray  # (h, w) bool


@lru_cache(maxsize=8)
def _border(w: int, h: int) -> np.ndarray:
    """(68, 2) pixels along the image's border, 17 a side (read-only, made once a size)."""
    edge = np.linspace(0, 1, 17)
    border = np.concatenate(
        [
            np.column_stack([edge * (w - 1), np.zeros_like(edge)]),
            np.column_stack([edge * (w - 1), np.full_like(edge, h - 1)]),
            np.column_stack([np.zeros_like(edge), edge * (h - 1)]),
            np.column_stack([np.full_like(edge, w - 1), edge * (h - 1)]),
        ]
    )
    border.setflags(write=False)
    return border


def _footprint_window(
    intr: Intrinsics, mount: Mount, pose: Pose, grid: GridSpec, max_range_m: float
) -> Window:
    pts = image_to_ground(intr, mount, pose, _border(intr.width_px, intr.height_px))
    _, c = camera_in_ned(mount, pose)
    ok = np.isfinite(pts).all(axis=1)
    if not ok.any():
        return Window.none()
    pts = pts[ok]
    # rays past the range limit (and those grazing the horizon) are cut at max_range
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


def project_frame(
    probs: np.ndarray,
    intr: Intrinsics,
    mount: Mount,
    pose: Pose,
    grid: GridSpec,
    max_range_m: float = 30.0,
    hidden: np.ndarray | None = None,
    zero_labels: tuple[int, ...] = (),
) -> Observation:
    """Warp `probs` (H, W, n) float32 into the grid cells the camera saw; `hidden` (H, W)
    bool marks pixels whose ground is not what they show (the top of a tree seen in front of
    the ground behind it): cells they fall on are not observed by this frame. The labels in
    `zero_labels` are projected as probability 0 (what the ground is not: the raised ones),
    without copying the frame to zero them."""
    if probs.ndim != 3 or probs.shape[:2] != (intr.height_px, intr.width_px):
        raise ValueError(
            f"probabilities must be ({intr.height_px}, {intr.width_px}, n), got {probs.shape}"
        )
    if probs.dtype != np.float32:
        raise ValueError(f"probabilities must be float32, got {probs.dtype}")
    if not pose.finite:
        raise ValueError(f"pose is not finite: {pose}")
    if -pose.down_m <= 0.1:
        return Observation(
            Window.none(), np.zeros((0, 0, probs.shape[2]), np.float32), np.zeros((0, 0), bool)
        )
    win = _footprint_window(intr, mount, pose, grid, max_range_m)
    n = probs.shape[2]
    if win.empty:
        return Observation(win, np.zeros((0, 0, n), np.float32), np.zeros((0, 0), bool))
    h, w = win.i1 - win.i0, win.j1 - win.j0
    G = grid.cell_to_world() @ np.array([[1.0, 0, win.j0], [0, 1.0, win.i0], [0, 0, 1.0]])
    M = ground_to_image(intr, mount, pose) @ G  # window cell (col, row) -> image pixel
    out = np.zeros((h, w, n), np.float32)  # the chunks of zeroed labels stay 0
    flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
    # OpenCV warps up to 4 channels at once (with more it interpolates differently): split
    # into chunks of 4 in one mixChannels pass (numpy's strided copies took 4x as long),
    # which fills the zeroed labels with 0; a chunk of zeroed labels only is not warped
    zero = set(zero_labels)
    starts = [k for k in range(0, n, 4) if not zero.issuperset(range(k, min(k + 4, n)))]
    chunks = [np.empty((*probs.shape[:2], min(4, n - k)), np.float32) for k in starts]
    pairs = [c for k in starts for c in range(k, min(k + 4, n))]
    src = np.ascontiguousarray(probs)  # a no-op for the segmenters' own output
    if chunks:
        cv2.mixChannels(
            [src], chunks, [x for d, c in enumerate(pairs) for x in (-1 if c in zero else c, d)]
        )
    for k, chunk in zip(starts, chunks, strict=True):
        warped = cv2.warpPerspective(
            chunk, M, (w, h), flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=0
        )
        out[:, :, k : k + 4] = warped.reshape(h, w, -1)
    # which cells were seen: in front of the camera, inside the image, within range
    _, c = camera_in_ned(mount, pose)
    valid = np.empty((h, w), np.bool_)
    seen_cells(
        M, win.i0, win.j0, intr.width_px, intr.height_px, 0.0,
        grid.origin_n_m, grid.origin_e_m, grid.resolution_m, c[0], c[1], max_range_m, valid,
    )  # fmt: skip
    if hidden is not None and hidden.any():
        shown = np.ascontiguousarray((~hidden).astype(np.float32))
        seen = cv2.warpPerspective(
            shown, M, (w, h), flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=1.0
        )
        valid &= seen >= 0.999
    return Observation(win, out, valid)


@njit(cache=True, error_model="numpy")
def seen_cells(
    M: np.ndarray, i0: int, j0: int, width_px: int, height_px: int, margin_px: float,
    origin_n_m: float, origin_e_m: float, res_m: float, cam_n_m: float, cam_e_m: float,
    max_range_m: float, out: np.ndarray,
) -> None:  # fmt: skip
    """out (h, w): the window cells (col j, row i) whose image point under the homography
    `M` ((u, v, 1) ~ M (j, i, 1), the third row the depth) is in front of the camera and
    `margin_px` inside the image, and whose centre is within `max_range_m` of the camera
    (inf: any range). Element for element the float64 numpy form it replaced (the window's
    meshgrid through M row by row, then hypot), in one pass."""
    h, w = out.shape
    u_hi, v_hi = width_px - 1 - margin_px, height_px - 1 - margin_px
    for i in range(h):
        fi = float(i)
        for j in range(w):
            fj = float(j)
            depth = M[2, 0] * fj + M[2, 1] * fi + M[2, 2]
            u = (M[0, 0] * fj + M[0, 1] * fi + M[0, 2]) / depth
            v = (M[1, 0] * fj + M[1, 1] * fi + M[1, 2]) / depth
            ok = depth > 1e-6 and margin_px <= u <= u_hi and margin_px <= v <= v_hi
            if ok and max_range_m < math.inf:
                north = origin_n_m + (i0 + fi + 0.5) * res_m
                east = origin_e_m + (j0 + fj + 0.5) * res_m
                ok = math.hypot(north - cam_n_m, east - cam_e_m) <= max_range_m
            out[i, j] = ok
