"""Pinhole camera on the vehicle: intrinsics, mounting pitch and offset, vehicle pose -> the
homography between the ground plane (NED down = 0) and the image.

Frames: NED world; body x forward, y right, z down (the vehicle's yaw only: PX4 levels the
vehicle in slow flight, and ignoring roll/pitch is the stated approximation); camera as in
OpenCV, x right, y down, z along the optical axis, pitched `pitch_deg` below the horizon.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
from numba import njit


@dataclass(frozen=True)
class Intrinsics:
    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float

    @cached_property
    def K(self) -> np.ndarray:
        """The camera matrix (read-only: computed once per intrinsics)."""
        return _frozen(
            np.array(
                [[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]]
            )
        )

    @cached_property
    def K_inv(self) -> np.ndarray:
        return _frozen(np.linalg.inv(self.K))


@dataclass(frozen=True)
class Mount:
    pitch_deg: float = 60.0  # below the horizon; 90 looks straight down
    forward_m: float = 0.0
    right_m: float = 0.0
    down_m: float = 0.0


@dataclass(frozen=True)
class Pose:
    north_m: float
    east_m: float
    down_m: float  # negative above the ground
    yaw_rad: float

    @property
    def finite(self) -> bool:
        return all(math.isfinite(v) for v in (self.north_m, self.east_m, self.down_m, self.yaw_rad))


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@lru_cache(maxsize=16)
def r_body_cam(mount: Mount) -> np.ndarray:
    """Columns: the camera's x, y, z axes in body coordinates (read-only, cached: a mount
    is fixed, and building it cost more than the projection it serves)."""
    th = math.radians(mount.pitch_deg)
    z = np.array([math.cos(th), 0.0, math.sin(th)])
    x = np.array([0.0, 1.0, 0.0])
    y = np.cross(z, x)
    return _frozen(np.column_stack([x, y, z]))


def r_ned_body(yaw_rad: float) -> np.ndarray:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def camera_in_ned(mount: Mount, pose: Pose) -> tuple[np.ndarray, np.ndarray]:
    """(R_ned_cam, camera centre in NED)."""
    if not pose.finite:
        raise ValueError(f"pose is not finite: {pose}")
    r_nb = r_ned_body(pose.yaw_rad)
    centre = np.array([pose.north_m, pose.east_m, pose.down_m]) + r_nb @ np.array(
        [mount.forward_m, mount.right_m, mount.down_m]
    )
    return r_nb @ r_body_cam(mount), centre


def ground_to_image(intr: Intrinsics, mount: Mount, pose: Pose) -> np.ndarray:
    """3x3 H with (u, v, 1) ~ H (north, east, 1) for points on the ground; the third row gives
    the depth along the optical axis, positive in front of the camera."""
    r_nc, c = camera_in_ned(mount, pose)
    r_cn = r_nc.T
    m = np.column_stack([r_cn[:, 0], r_cn[:, 1], -r_cn @ c])
    return intr.K @ m


def project(
    intr: Intrinsics, mount: Mount, pose: Pose, points_ned: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (k, 2) of NED points (k, 3), and which are in front of the camera."""
    r_nc, c = camera_in_ned(mount, pose)
    pc = (np.asarray(points_ned, float) - c) @ r_nc  # camera coordinates
    depth = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = (intr.K @ pc.T).T
        uv = uv[:, :2] / uv[:, 2:3]
    return uv, depth > 1e-6


def image_to_ground(intr: Intrinsics, mount: Mount, pose: Pose, uv: np.ndarray) -> np.ndarray:
    """Ground points (k, 2) north/east seen at pixels uv (k, 2); NaN above the horizon."""
    r_nc, c = camera_in_ned(mount, pose)
    uv1 = np.column_stack([np.asarray(uv, float), np.ones(len(uv))])
    rays = (intr.K_inv @ uv1.T).T @ r_nc.T  # directions in NED
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -c[2] / rays[:, 2]
    pts = c[None, :2] + rays[:, :2] * t[:, None]
    pts[~(t > 0)] = np.nan
    return pts


@njit(cache=True, error_model="numpy")  # x / 0: inf or NaN, as numpy divides
def ground_point(
    u: float, v: float, k_inv: np.ndarray, r_nc: np.ndarray, c: np.ndarray
) -> tuple[float, float]:
    """`image_to_ground` of one pixel (u, v), for compiled loops: K^-1 (u, v, 1) turned into
    NED by `r_nc` and met with the ground from the camera centre `c`; (NaN, NaN) above the
    horizon."""
    x = k_inv[0, 0] * u + k_inv[0, 1] * v + k_inv[0, 2]
    y = k_inv[1, 0] * u + k_inv[1, 1] * v + k_inv[1, 2]
    z = k_inv[2, 0] * u + k_inv[2, 1] * v + k_inv[2, 2]
    r0 = x * r_nc[0, 0] + y * r_nc[0, 1] + z * r_nc[0, 2]
    r1 = x * r_nc[1, 0] + y * r_nc[1, 1] + z * r_nc[1, 2]
    r2 = x * r_nc[2, 0] + y * r_nc[2, 1] + z * r_nc[2, 2]
    t = -c[2] / r2
    if not t > 0:
        return math.nan, math.nan
    return c[0] + r0 * t, c[1] + r1 * t
