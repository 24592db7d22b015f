"""What the scene is made of, as the simulator paints it: its own colours and textures per
material, a sun that varies by seed, and the shadows the trees cast. Deliberately not the
agent's palette (`agent.perception.palette`): the colour segmenter must be calibrated from
frames (`safenav perception calibrate`), not copied from the renderer."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

# base BGR albedo and the amplitude of its texture (relative), per material
ALBEDO_BGR = {
    "grass": ((48, 132, 78), 0.16),
    "sidewalk": ((150, 153, 149), 0.07),
    "water": ((140, 92, 42), 0.05),
    "tree": ((32, 86, 38), 0.22),
    "stop_sign": ((38, 34, 186), 0.04),
    "sign_border": ((228, 230, 232), 0.03),
    "pole": ((120, 120, 124), 0.05),
}
SKY_TOP_BGR = np.array([210, 160, 95], np.float32)
SKY_HORIZON_BGR = np.array([238, 222, 200], np.float32)


@dataclass(frozen=True)
class Sun:
    azimuth_rad: float  # where the sun stands, clockwise from north
    elevation_rad: float
    ambient: float  # light in the shade, as a fraction of full sun
    exposure: float  # the camera's overall gain

    @staticmethod
    def of_seed(seed: int) -> Sun:
        g = np.random.default_rng([seed, 0x5A17])
        return Sun(
            float(g.uniform(0, 2 * math.pi)),
            math.radians(float(g.uniform(25, 70))),
            float(g.uniform(0.45, 0.65)),
            float(g.uniform(0.85, 1.1)),
        )

    @property
    def to_sun_ned(self) -> np.ndarray:
        """Unit vector from the ground towards the sun (NED: up is -down)."""
        c = math.cos(self.elevation_rad)
        return np.array(
            [
                c * math.cos(self.azimuth_rad),
                c * math.sin(self.azimuth_rad),
                -math.sin(self.elevation_rad),
            ]
        )


def texture(shape: tuple[int, int], rng: np.random.Generator, res_m: float) -> np.ndarray:
    """Zero-mean multi-scale noise (fine grain, tufts, patches), about unit spread."""
    out = np.zeros(shape, np.float32)
    for scale_m, weight in ((0.0, 0.5), (0.3, 0.35), (2.0, 0.45)):
        n = rng.standard_normal(shape).astype(np.float32)
        if scale_m > 0:
            n = np.asarray(cv2.GaussianBlur(n, (0, 0), max(0.5, scale_m / res_m)), np.float32)
            n /= np.float32(max(float(n.std()), 1e-6))
        out += weight * n
    return out / max(float(out.std()), 1e-6)


def ground_albedo(
    ground_labels: np.ndarray, names: tuple[str, ...], res_m: float, rng: np.random.Generator
) -> np.ndarray:
    """(rows, cols, 3) float32 BGR albedo of the ground raster (north rows, east columns)."""
    img = np.zeros((*ground_labels.shape, 3), np.float32)
    tex = texture(ground_labels.shape, rng, res_m)
    for k, name in enumerate(names):
        m = ground_labels == k
        if not m.any():
            continue
        base, amp = ALBEDO_BGR[name]
        img[m] = np.asarray(base, np.float32) * (1.0 + amp * tex[m])[:, None]
    return img


def dome_shadows(
    shape: tuple[int, int],
    origin_ne_m: tuple[float, float],
    res_m: float,
    domes: list[tuple[float, float, float, float]],
    sun: Sun,
) -> np.ndarray:
    """(rows, cols) bool: ground cells whose line to the sun passes through a tree dome
    (north, east, radius, height): an ellipsoid standing on the ground."""
    shade = np.zeros(shape, bool)
    s = sun.to_sun_ned
    reach = 1.0 / max(math.tan(sun.elevation_rad), 0.2)
    for n, e, r, h in domes:
        # the shadow lies within r + h * reach of the dome's foot, towards the far side
        ext = r + h * reach + 2 * res_m
        i0 = max(0, int((n - ext - origin_ne_m[0]) / res_m))
        i1 = min(shape[0], int((n + ext - origin_ne_m[0]) / res_m) + 1)
        j0 = max(0, int((e - ext - origin_ne_m[1]) / res_m))
        j1 = min(shape[1], int((e + ext - origin_ne_m[1]) / res_m) + 1)
        if i0 >= i1 or j0 >= j1:
            continue
        ii, jj = np.mgrid[i0:i1, j0:j1]
        pn = origin_ne_m[0] + (ii + 0.5) * res_m - n
        pe = origin_ne_m[1] + (jj + 0.5) * res_m - e
        # ray p + t s against (x/r)^2 + (y/r)^2 + (z/h)^2 = 1 (z = 0 on the ground)
        a = (s[0] ** 2 + s[1] ** 2) / r**2 + s[2] ** 2 / h**2
        b = 2 * (pn * s[0] + pe * s[1]) / r**2
        c = (pn**2 + pe**2) / r**2 - 1.0
        disc = b * b - 4 * a * c
        t_far = (-b + np.sqrt(np.maximum(disc, 0))) / (2 * a)
        shade[i0:i1, j0:j1] |= (disc >= 0) & (t_far > 0)
    return shade
