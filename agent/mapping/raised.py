"""Objects that stand above the ground (a stop sign's plate on its pole): found as blobs of
their label in the frame, placed where the ray through each blob's centre meets the
object's known height, and fused as discs of that label in a grid of their own. Projected
onto the ground like the terrain, a plate 2 m up seen from 5 m would land 1.7x its distance
away and move as the vehicle moves."""

from __future__ import annotations

import dataclasses
import math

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
    image_to_ground,
)
from .grid import GridSpec, Window
from .projection import Observation, seen_cells

MIN_BLOB_PX = 12
CUT_BLOB_SLACK_M = 1.5  # around a blob cut by the border: no evidence either way
PRESENT = 0.5


@dataclasses.dataclass(frozen=True)
class Raised:
    north_m: float
    east_m: float
    probability: float
    whole: bool = True  # False: cut by the image border, its place only roughly known


def find_raised(
    prob: np.ndarray,
    height_m: float,
    intr: Intrinsics,
    mount: Mount,
    pose: Pose,
    min_px: int = MIN_BLOB_PX,
) -> list[Raised]:
    """Each blob of `prob` (H, W) >= 0.5 placed at `height_m`. A blob cut by the image
    border has a biased centre: it comes back with `whole=False`, to be left for a later
    frame (and not taken as evidence that nothing is there)."""
    out: list[Raised] = []
    raised_pose = dataclasses.replace(pose, down_m=pose.down_m + height_m)
    if -raised_pose.down_m <= 0.1:
        return out  # the camera is not above that height
    if not _any_at_least(prob, PRESENT):
        return out  # most frames: no such object in view (the labelling pass is the cost)
    mask = (prob >= PRESENT).astype(np.uint8)
    n, lab, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    h, w = prob.shape
    for k in range(1, n):
        x, y, bw, bh, area = stats[k]
        if area < min_px:
            continue
        whole = not (x == 0 or y == 0 or x + bw >= w or y + bh >= h)
        ne = image_to_ground(intr, mount, raised_pose, centroids[k][None, :])[0]
        if np.isfinite(ne).all():
            p = float(prob[lab == k].mean())
            out.append(Raised(float(ne[0]), float(ne[1]), p, whole))
    return out


def seen_at_height(
    intr: Intrinsics,
    mount: Mount,
    pose: Pose,
    height_m: float,
    grid: GridSpec,
    win: Window,
    margin_px: int = 2,
) -> np.ndarray:
    """(h, w) bool over the window: cells whose point `height_m` above the ground the frame
    shows whole (inside the image by `margin_px`, in front of the camera): where an object of
    that height would have been seen, so seeing none there is evidence there is none."""
    raised_pose = dataclasses.replace(pose, down_m=pose.down_m + height_m)
    if win.empty or -raised_pose.down_m <= 0.1:
        return np.zeros((max(win.i1 - win.i0, 0), max(win.j1 - win.j0, 0)), bool)
    G = grid.cell_to_world() @ np.array([[1.0, 0, win.j0], [0, 1.0, win.i0], [0, 0, 1.0]])
    M = ground_to_image(intr, mount, raised_pose) @ G
    out = np.empty((win.i1 - win.i0, win.j1 - win.j0), np.bool_)
    seen_cells(
        M, win.i0, win.j0, intr.width_px, intr.height_px, float(margin_px),
        grid.origin_n_m, grid.origin_e_m, grid.resolution_m, 0.0, 0.0, math.inf, out,
    )  # fmt: skip
    return out


def raised_observation(
    win: Window,
    found: list[Raised],
    grid: GridSpec,
    radius_m: float,
    seen: np.ndarray,
) -> Observation:
    """The frame's evidence about one raised label over `win`, for a grid of its own (its
    own weights: the ground under a sign says nothing about the sign): the found objects'
    probabilities on a disc of `radius_m` each; 0 where the frame would have shown such an
    object (`seen`) and none was found; no evidence elsewhere, nor within
    `CUT_BLOB_SLACK_M` of a blob cut by the image border."""
    h, w = max(win.i1 - win.i0, 0), max(win.j1 - win.j0, 0)
    probs = np.zeros((h, w, 1), np.float32)
    valid = seen.copy()
    if win.empty or not found:
        return Observation(win, probs, valid)  # most frames: none found, seen is the evidence
    ii, jj = np.mgrid[win.i0 : win.i1, win.j0 : win.j1]
    north = grid.origin_n_m + (ii + 0.5) * grid.resolution_m
    east = grid.origin_e_m + (jj + 0.5) * grid.resolution_m
    for f in found:
        if not f.whole:
            valid &= np.hypot(north - f.north_m, east - f.east_m) > CUT_BLOB_SLACK_M
    for f in found:
        if f.whole:
            disc = np.hypot(north - f.north_m, east - f.east_m) <= radius_m
            probs[disc, 0] = f.probability
            valid |= disc
    return Observation(win, probs, valid)


def hidden_behind(
    prob: np.ndarray, depth_m: float, intr: Intrinsics, mount: Mount, pose: Pose
) -> np.ndarray:
    """(H, W) bool: pixels of a tall obstacle's blob (`prob` >= 0.5) whose ground point lies
    more than `depth_m` beyond the nearest edge of that blob in their image column (the run
    of the label that ends lowest in the image below them, where the obstacle meets the
    ground). Projected onto the ground they would put the obstacle's top, and its shadow,
    metres behind it; what they show is the obstacle, what is on the ground there is hidden.
    One compiled pass (`_hidden_pixels`) projects only the blob's pixels."""
    r_nc, c = camera_in_ned(mount, pose)
    out = np.zeros(prob.shape, bool)
    _hidden_pixels(prob, PRESENT, intr.K_inv, r_nc, c, float(depth_m), out)
    return out


@njit(cache=True)
def _hidden_pixels(
    prob: np.ndarray, present: float, k_inv: np.ndarray, r_nc: np.ndarray, c: np.ndarray,
    depth_m: float, out: np.ndarray,
) -> None:  # fmt: skip
    """`hidden_behind`'s pixels into `out`: walking each column bottom up, a run's first
    pixel is its bottom; every pixel of the run is hidden unless its ground point
    (`camera_model.ground_point`: NaN where the ray misses the ground) is within
    `depth_m` of the bottom's."""
    h, w = prob.shape
    base_n, base_e = np.empty(w), np.empty(w)
    in_run = np.zeros(w, np.bool_)
    for v in range(h - 1, -1, -1):  # bottom up, a row at a time (the frame's memory order)
        for u in range(w):
            if not prob[v, u] >= present:
                in_run[u] = False
                continue
            n, e = ground_point(u, v, k_inv, r_nc, c)
            if not in_run[u]:
                in_run[u] = True
                base_n[u], base_e[u] = n, e
            dn, de = n - base_n[u], e - base_e[u]
            out[v, u] = not (math.sqrt(dn * dn + de * de) <= depth_m)


@njit(cache=True)
def _any_at_least(prob: np.ndarray, present: float) -> bool:
    """Whether some pixel of `prob` (H, W) is >= `present`, stopping at the first."""
    h, w = prob.shape
    for v in range(h):
        for u in range(w):
            if prob[v, u] >= present:
                return True
    return False
