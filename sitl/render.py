"""Camera renderer: the perspective view of the ground plane from the vehicle's pose, warped
from the scene's top-down raster with the same camera model the agent uses."""

from __future__ import annotations

import math

import cv2
import numpy as np

from agent.mapping.camera_model import Intrinsics, Mount, Pose, ground_to_image
from agent.mapping.grid import GridSpec

SKY_BGR = (235, 206, 135)


def render(
    raster_bgr: np.ndarray,
    spec: GridSpec,
    intr: Intrinsics,
    mount: Mount,
    pose: Pose,
    noise_std: float = 0.0,
    blur_px: float = 0.0,
    rng: np.random.Generator | None = None,
) -> np.ndarray:
    """The camera image (height, width, 3) uint8 BGR of the raster seen from `pose`."""
    M = ground_to_image(intr, mount, pose) @ spec.cell_to_world()  # raster px -> image px
    out = cv2.warpPerspective(
        raster_bgr,
        M,
        (intr.width_px, intr.height_px),
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=(90, 110, 90),
    )
    # above the horizon (the vehicle is level, so it is a row): sky
    horizon_v = intr.cy_px - intr.fy_px * math.tan(math.radians(mount.pitch_deg))
    if horizon_v > 0:
        out[: int(min(intr.height_px, math.ceil(horizon_v + 1)))] = SKY_BGR
    if blur_px > 0:
        out = cv2.GaussianBlur(out, (0, 0), blur_px)
    if noise_std > 0:
        rng = rng or np.random.default_rng()
        pos, neg = _noise_bank(out.shape, noise_std)[int(rng.integers(0, _BANK))]
        out = cv2.subtract(cv2.add(out, pos), neg)  # saturating, a fraction of a millisecond
    return out


_BANK = 8
_banks: dict[tuple[tuple[int, ...], float], list[tuple[np.ndarray, np.ndarray]]] = {}


def _noise_bank(shape: tuple[int, ...], std: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """A few frames of Gaussian sensor noise, made once and reused (drawing fresh noise
    for every pixel of every frame cost 13 ms at 640x480)."""
    key = (tuple(shape), float(std))
    if key not in _banks:
        g = np.random.default_rng(12345)
        bank = []
        for _ in range(_BANK):
            n = np.rint(g.normal(0.0, std, shape))
            bank.append((np.clip(n, 0, 255).astype(np.uint8), np.clip(-n, 0, 255).astype(np.uint8)))
        _banks[key] = bank
    return _banks[key]
