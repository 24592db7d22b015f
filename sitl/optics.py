"""The simulator's own camera: a lens (pinhole with optional Brown radial distortion) and
the rays of its pixels in the world, written from the scene's geometry and not from the
agent's camera model (`agent.mapping.camera_model`), so a test of one against the other can
catch a wrong projection in either.

Conventions: world NED; the camera looks along its boresight `f`, pitched down from the
horizontal by `pitch_deg` and turned by the vehicle's yaw (clockwise from north); image u
grows to the camera's right `r`, image v downwards, along `f x r`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Lens:
    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    k1: float = 0.0  # radial distortion: x_d = x (1 + k1 r^2 + k2 r^4)
    k2: float = 0.0

    def distort(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r2 = x * x + y * y
        g = 1.0 + self.k1 * r2 + self.k2 * r2 * r2
        return x * g, y * g

    def undistort(self, xd: np.ndarray, yd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Inverse of `distort` by fixed-point iteration (converges for the mild lenses a
        drone camera has: |k1| r^2 well under 1)."""
        x, y = xd.copy(), yd.copy()
        for _ in range(20):
            r2 = x * x + y * y
            g = 1.0 + self.k1 * r2 + self.k2 * r2 * r2
            x, y = xd / g, yd / g
        return x, y

    def pixel_rays(self) -> np.ndarray:
        """(H, W, 2): the undistorted normalised image coordinates of each pixel centre."""
        u = np.arange(self.width_px, dtype=np.float64)
        v = np.arange(self.height_px, dtype=np.float64)
        uu, vv = np.meshgrid(u, v)
        xd = (uu - self.cx_px) / self.fx_px
        yd = (vv - self.cy_px) / self.fy_px
        x, y = self.undistort(xd, yd) if (self.k1 or self.k2) else (xd, yd)
        return np.stack([x, y], axis=-1)


@dataclass(frozen=True)
class CameraPose:
    """Where the camera is and where it looks, in NED."""

    centre_ned_m: np.ndarray  # (3,)
    forward: np.ndarray  # unit boresight
    right: np.ndarray  # unit, image +u
    down: np.ndarray  # unit, image +v

    @staticmethod
    def of_vehicle(
        north_m: float,
        east_m: float,
        down_m: float,
        yaw_rad: float,
        pitch_deg: float,
        offset_frd_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> CameraPose:
        """A camera fixed to a level vehicle (yaw only), pitched `pitch_deg` below the
        horizon, mounted `offset_frd_m` (forward, right, down) from the vehicle's origin."""
        cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
        heading = np.array([cy, sy, 0.0])  # the vehicle's nose
        side = np.array([-sy, cy, 0.0])  # its right wing
        p = math.radians(pitch_deg)
        forward = math.cos(p) * heading + np.array([0.0, 0.0, math.sin(p)])
        down = np.cross(forward, side)
        fwd_m, right_m, dn_m = offset_frd_m
        centre = np.array([north_m, east_m, down_m]) + fwd_m * heading + right_m * side
        centre = centre + np.array([0.0, 0.0, dn_m])
        return CameraPose(centre, forward, side, down)

    def world_rays(self, normalised: np.ndarray) -> np.ndarray:
        """(..., 3) NED directions (not unit) of normalised image coordinates (..., 2)."""
        x, y = normalised[..., 0:1], normalised[..., 1:2]
        return self.forward + x * self.right + y * self.down

    def world_rays_xy(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """The same for flat float32 arrays of normalised x and y: (k, 3) float32 (three
        multiply-adds per axis; a (k, 3) x (3, 3) matrix product is slower for small k)."""
        out = np.empty((x.size, 3), np.float32)
        for i in range(3):
            np.multiply(x, np.float32(self.right[i]), out=out[:, i])
            out[:, i] += np.float32(self.down[i]) * y
            out[:, i] += np.float32(self.forward[i])
        return out

    def to_pixels(self, lens: Lens, points_ned: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Pixels (k, 2) of NED points (k, 3), through the lens (distortion included), and
        which points are in front of the camera."""
        d = np.asarray(points_ned, float) - self.centre_ned_m
        z = d @ self.forward
        with np.errstate(divide="ignore", invalid="ignore"):
            x, y = (d @ self.right) / z, (d @ self.down) / z
        xd, yd = lens.distort(x, y)
        return np.column_stack([lens.cx_px + lens.fx_px * xd, lens.cy_px + lens.fy_px * yd]), z > 0
