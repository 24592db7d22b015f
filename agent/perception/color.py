"""Colour segmenter: HSV rules and morphology, soft probabilities; a few ms per frame.

A 32x32x32 lookup table over quantised HSV holds each label's probability: with a fitted
colour histogram (`histogram.ColourHistogram`, from `safenav perception calibrate`) its
P(label | colour), with the palette's ellipses as the prior where the histogram saw little
or nothing; else a Gaussian of the normalised HSV distance to the label's palette
colour (hue wraps around). The per-pixel lookup is one compiled pass. A small
morphological opening then removes speckle from each label.
"""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit

from .histogram import BINS, ColourHistogram
from .palette import DEFAULT_PALETTE, LabelColour
from .segmenter import SegmenterError, check_frame


@njit(cache=True)
def _look_up(hsv: np.ndarray, lut: np.ndarray, out: np.ndarray) -> None:
    """out[i, j] = lut[cell of hsv[i, j]]: `histogram.colour_cells` and numpy's take in
    one pass (the same cells: each channel's top 5 bits, hue, saturation, value)."""
    rows, cols, _ = hsv.shape
    n = lut.shape[1]
    for i in range(rows):
        for j in range(cols):
            cell = (
                (np.uint16(hsv[i, j, 0] >> 3) << 10)
                | (np.uint16(hsv[i, j, 1] >> 3) << 5)
                | np.uint16(hsv[i, j, 2] >> 3)
            )
            for k in range(n):
                out[i, j, k] = lut[cell, k]


class ColorSegmenter:
    name = "color"

    def __init__(
        self,
        palette: dict[str, LabelColour] | None = None,
        open_px: int = 3,
        histogram: ColourHistogram | None = None,
    ) -> None:
        self.palette = dict(palette or DEFAULT_PALETTE)
        self.histogram = histogram
        self.kernel = (
            cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (open_px, open_px))
            if open_px > 1
            else None
        )
        self._luts: dict[tuple[str, ...], np.ndarray] = {}  # by label set: (BINS**3, n)

    def _lut(self, labels: tuple[str, ...]) -> np.ndarray:
        """(n, BINS**3) probabilities of `labels` per HSV cell (built anew: `_lut_by_cell`
        keeps the table the segmenter looks up)."""
        if self.histogram is not None:
            missing = [lab for lab in labels if lab not in self.histogram.labels]
            if missing:
                fitted = list(self.histogram.labels)
                raise SegmenterError(f"colour histogram has no label {missing}; fitted: {fitted}")
            # the palette's ellipses as the prior: where the fitting frames never showed a
            # colour (a stop sign in a brighter sun than any fitted), the ellipses decide
            prior = self._ellipses(labels) if all(lab in self.palette for lab in labels) else None
            return self.histogram.lut(labels, prior)
        return self._ellipses(labels)

    def _lut_by_cell(self, labels: tuple[str, ...]) -> np.ndarray:
        """(BINS**3, n): `_lut` with a cell's labels side by side (one row per lookup),
        built once per label set."""
        if labels not in self._luts:
            self._luts[labels] = np.ascontiguousarray(self._lut(labels).T)
        return self._luts[labels]

    def _ellipses(self, labels: tuple[str, ...]) -> np.ndarray:
        """(n, BINS**3) probabilities from each label's palette colour and spread."""
        missing = [lab for lab in labels if lab not in self.palette]
        if missing:
            raise SegmenterError(
                f"colour segmenter has no colour for {missing}; known: {sorted(self.palette)}"
            )
        centres = (np.arange(BINS) + 0.5) * (256 / BINS)
        h = centres * (180 / 256)
        hh, ss, vv = np.meshgrid(h, centres, centres, indexing="ij")
        lut = np.zeros((BINS, BINS, BINS, len(labels)), np.float32)
        for k, lab in enumerate(labels):
            c = self.palette[lab]
            ch, cs, cv = c.hsv
            dh = np.abs(hh - ch)
            # a spread of 90 or more: any hue (grey, white), so hue adds no distance
            dh = np.minimum(dh, 180 - dh) / c.hue_spread if c.hue_spread < 90 else 0.0 * dh
            d2 = dh**2 + ((ss - cs) / c.sat_spread) ** 2 + ((vv - cv) / c.val_spread) ** 2
            lut[..., k] = np.exp(-0.5 * d2)
        total = lut.sum(axis=3, keepdims=True)
        lut /= np.maximum(total, 1.0)  # probabilities of exclusive labels sum to at most 1
        return np.ascontiguousarray(lut.reshape(BINS**3, len(labels)).T)  # (n, BINS^3)

    def segment(self, frame_bgr: np.ndarray, labels: tuple[str, ...]) -> np.ndarray:
        frame = check_frame(frame_bgr)
        lut = self._lut_by_cell(tuple(labels))
        hsv = np.asarray(cv2.cvtColor(frame, cv2.COLOR_BGR2HSV_FULL), np.uint8)
        probs = np.empty((*hsv.shape[:2], lut.shape[1]), np.float32)
        _look_up(hsv, lut, probs)  # (H, W, n): lut[colour_cells(frame)], in one pass
        if self.kernel is not None:  # OpenCV opens each channel on its own, all in one call
            opened = cv2.morphologyEx(probs, cv2.MORPH_OPEN, self.kernel)
            probs = opened.reshape(probs.shape)
        return probs
