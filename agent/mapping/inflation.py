"""Distance transform and inflation: pure functions of an obstacle mask (nav2 keeps this
framework-free too)."""

from __future__ import annotations

import cv2
import numpy as np


def distance_to_obstacles(obstacle: np.ndarray, resolution_m: float) -> np.ndarray:
    """Euclidean distance (m) from each cell centre to the nearest obstacle cell centre;
    0 on obstacles, +inf when there is none."""
    if not obstacle.any():
        return np.full(obstacle.shape, np.inf, np.float32)
    free = (~obstacle).astype(np.uint8)
    d = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return d.astype(np.float32) * np.float32(resolution_m)


def inflate(obstacle: np.ndarray, resolution_m: float, radius_m: float) -> np.ndarray:
    """Cells closer than `radius_m` to an obstacle (the obstacles included)."""
    return distance_to_obstacles(obstacle, resolution_m) < radius_m
