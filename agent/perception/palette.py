"""Label colours: what the simulator paints and what the colour segmenter looks for.

Each label has a base BGR colour and a spread per HSV channel (OpenCV's ranges: H 0-179,
S and V 0-255); a grey label ignores hue. Real scenes need their own palette, which is why
the colour backend is a fallback for the model.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class LabelColour:
    bgr: tuple[int, int, int]
    hue_spread: float = 8.0  # >= 90 ignores hue
    sat_spread: float = 45.0
    val_spread: float = 55.0

    @property
    def hsv(self) -> tuple[float, float, float]:
        px = np.array([[self.bgr]], np.uint8)
        h, s, v = cv2.cvtColor(px, cv2.COLOR_BGR2HSV)[0, 0]
        return float(h), float(s), float(v)


DEFAULT_PALETTE: dict[str, LabelColour] = {
    "grass": LabelColour((60, 150, 70), hue_spread=10, val_spread=40),
    "sidewalk": LabelColour((165, 165, 160), hue_spread=90, sat_spread=20, val_spread=45),
    "tree": LabelColour((25, 70, 20), hue_spread=12, val_spread=30),
    "water": LabelColour((170, 95, 30), hue_spread=8),
    "stop_sign": LabelColour((35, 30, 200), hue_spread=7),
}
