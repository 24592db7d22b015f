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

from .camera_model import (
    Intrinsics,
    Mount,
    Pose,
    camera_in_ned,
    ground_point,
    ground_to_image,
)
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
    """The grid window that holds the ground the image's border sees, its rays cut at
    `max_range_m` (`_footprint`, compiled: numpy paid more for its dozen calls than for
    the 68 points)."""
    r_nc, c = camera_in_ned(mount, pose)
    out = np.empty(4, np.int64)
    ok = _footprint(
        _border(intr.width_px, intr.height_px), intr.K_inv, r_nc, c, float(max_range_m),
        float(grid.origin_n_m), float(grid.origin_e_m), float(grid.resolution_m), out,
    )  # fmt: skip
    if not ok:
        return Window.none()
    i0, i1, j0, j1 = out.tolist()
    return Window(max(0, i0), min(grid.rows, i1), max(0, j0), min(grid.cols, j1))


@njit(cache=True)
def _footprint(
    border: np.ndarray, k_inv: np.ndarray, r_nc: np.ndarray, c: np.ndarray, max_range_m: float,
    origin_n_m: float, origin_e_m: float, res_m: float, out: np.ndarray,
) -> bool:  # fmt: skip
    """The cells (i0, i1, j0, j1) in `out`, not yet clipped to the grid, that hold the
    ground points of the `border` pixels (k, 2) that see the ground; a point farther than
    `max_range_m` from the camera is cut back to that range along its ray. False when no
    pixel sees the ground."""
    lo_n, lo_e, hi_n, hi_e = math.inf, math.inf, -math.inf, -math.inf
    for k in range(border.shape[0]):
        n, e = ground_point(border[k, 0], border[k, 1], k_inv, r_nc, c)
        if not (math.isfinite(n) and math.isfinite(e)):
            continue
        dn, de = n - c[0], e - c[1]
        dist = math.sqrt(dn * dn + de * de)
        if dist > max_range_m:
            n, e = c[0] + dn / dist * max_range_m, c[1] + de / dist * max_range_m
        lo_n, hi_n = min(lo_n, n), max(hi_n, n)
        lo_e, hi_e = min(lo_e, e), max(hi_e, e)
    if lo_n > hi_n:
        return False
    out[0] = math.floor((lo_n - origin_n_m) / res_m)
    out[1] = math.ceil((hi_n - origin_n_m) / res_m) + 1
    out[2] = math.floor((lo_e - origin_e_m) / res_m)
    out[3] = math.ceil((hi_e - origin_e_m) / res_m) + 1
    return True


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
