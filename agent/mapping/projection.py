"""Ground projection: a frame's per-label probabilities warped into a window of the world
grid, with a mask of the cells the frame actually saw (in front of the camera, inside the
image, within range; the horizon and beyond are excluded)."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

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


def window_pixels(
    M: np.ndarray, jj: np.ndarray, ii: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(u, v, depth) of window cells (col `jj`, row `ii`) under the homography `M`: the
    image pixel of each and its homogeneous depth (> 0 in front of the camera). Row by row
    of M, what `einsum("ab,bhw->ahw", M, stack([jj, ii, 1]))` gave, bit for bit, without
    building and summing the (3, h, w) stack."""
    depth = M[2, 0] * jj + M[2, 1] * ii + M[2, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = (M[0, 0] * jj + M[0, 1] * ii + M[0, 2]) / depth
        v = (M[1, 0] * jj + M[1, 1] * ii + M[1, 2]) / depth
    return u, v, depth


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
    jj, ii = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    u, v, depth = window_pixels(M, jj, ii)
    _, c = camera_in_ned(mount, pose)
    north = grid.origin_n_m + (win.i0 + ii + 0.5) * grid.resolution_m
    east = grid.origin_e_m + (win.j0 + jj + 0.5) * grid.resolution_m
    rng = np.hypot(north - c[0], east - c[1])
    valid = (
        (depth > 1e-6)
        & (u >= 0)
        & (u <= intr.width_px - 1)
        & (v >= 0)
        & (v <= intr.height_px - 1)
        & (rng <= max_range_m)
    )
    if hidden is not None and hidden.any():
        shown = np.ascontiguousarray((~hidden).astype(np.float32))
        seen = cv2.warpPerspective(
            shown, M, (w, h), flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=1.0
        )
        valid &= seen >= 0.999
    return Observation(win, out, valid)
