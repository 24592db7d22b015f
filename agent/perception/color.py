"""Colour segmenter: HSV rules and morphology, soft probabilities; a few ms per frame.

A 32x32x32 lookup table over quantised HSV holds each label's probability: with a fitted
colour histogram (`histogram.ColourHistogram`, from `safenav perception calibrate`) its
P(label | colour), with the palette's ellipses as the prior where the histogram saw little
or nothing; else a Gaussian of the normalised HSV distance to the label's palette
colour (hue wraps around). A small morphological opening then removes speckle from each
label. With the default 3x3 element, lookup and opening are one compiled pass streamed over
the image's rows (OpenCV's MORPH_OPEN bit for bit, without a full-frame intermediate).
"""

from __future__ import annotations

import cv2
import numpy as np
from numba import njit

from .histogram import BINS, ColourHistogram
from .palette import DEFAULT_PALETTE, LabelColour
from .segmenter import SegmenterError, check_frame

_PALETTE_LABELS = len(DEFAULT_PALETTE)  # the built-in palette's label count


@njit(cache=True)
def _look_up_row_of(hsv: np.ndarray, i: int, lut: np.ndarray, row: np.ndarray, n: int) -> None:
    """row[j * n + k] = lut[cell of hsv[i, j], k] for the n labels of `lut`."""
    for j in range(hsv.shape[1]):
        cell = (
            (np.uint16(hsv[i, j, 0] >> 3) << 10)
            | (np.uint16(hsv[i, j, 1] >> 3) << 5)
            | np.uint16(hsv[i, j, 2] >> 3)
        )
        for k in range(n):
            row[j * n + k] = lut[cell, k]


@njit(cache=True)
def _look_up_row(hsv: np.ndarray, i: int, lut: np.ndarray, row: np.ndarray) -> None:
    """Image row i's lookup, flat (W * n). With the built-in palette's label count
    the count is a constant the compiler unrolls the copy for (half the time)."""
    n = lut.shape[1]
    if n == _PALETTE_LABELS:
        _look_up_row_of(hsv, i, lut, row, _PALETTE_LABELS)
    else:
        _look_up_row_of(hsv, i, lut, row, n)


@njit(cache=True)
def _look_up(hsv: np.ndarray, lut: np.ndarray, out: np.ndarray) -> None:
    """out[i, j] = lut[cell of hsv[i, j]]: `histogram.colour_cells` and numpy's take in
    one pass (the same cells: each channel's top 5 bits, hue, saturation, value), row by
    row (`_look_up_row`); `out` (H, W, n) C-contiguous."""
    rows = hsv.shape[0]
    flat = out.reshape((rows, -1))
    for i in range(rows):
        _look_up_row(hsv, i, lut, flat[i])


@njit(cache=True)
def _cross_row(
    up: np.ndarray, c: np.ndarray, down: np.ndarray, n: int, low: bool, out: np.ndarray
) -> None:
    """out = the minimum (`low`) or maximum of each value of row `c` (flat (W * n), n labels
    a pixel), its left and right pixel's and the rows above and below (`up`, `down`: `c`
    itself where the image ends): one row of OpenCV's erosion or dilation by the 3x3 cross,
    whose border ignores the pixels outside the image. The interior's loop runs over slices
    indexed from 0 so that it vectorises."""
    w = c.shape[0]
    m = w - 2 * n  # values with a pixel on either side
    left, mid, right, u, d, o = (
        c[:m],
        c[n : n + m],
        c[2 * n :],
        up[n : n + m],
        down[n : n + m],
        out[n : n + m],
    )
    if low:
        for x in range(m):
            o[x] = min(min(min(u[x], d[x]), min(left[x], right[x])), mid[x])
    else:
        for x in range(m):
            o[x] = max(max(max(u[x], d[x]), max(left[x], right[x])), mid[x])
    for x in range(n):  # the first and the last pixel: one side only
        for y, side in ((x, x + n), (w - n + x, w - 2 * n + x)):
            if low:
                out[y] = min(min(up[y], down[y]), min(c[y], c[side]))
            else:
                out[y] = max(max(up[y], down[y]), max(c[y], c[side]))


@njit(cache=True)
def _look_up_open(hsv: np.ndarray, lut: np.ndarray, out: np.ndarray) -> None:
    """out = `_look_up`'s probabilities opened by the 3x3 cross (erosion, then dilation) as
    cv2.morphologyEx(MORPH_OPEN) would, in one streamed pass: row i is looked up, row i - 1
    eroded and row i - 2 dilated, in rings of three rows; only the output is written whole."""
    rows, cols, _ = hsv.shape
    n = lut.shape[1]
    width = cols * n
    looked = np.empty((3, width), np.float32)
    eroded = np.empty((3, width), np.float32)
    flat = out.reshape((rows, width))
    last = rows - 1
    for i in range(rows + 2):
        if i < rows:
            _look_up_row(hsv, i, lut, looked[i % 3])
        e = i - 1  # rows e - 1 .. e + 1 are looked up
        if 0 <= e < rows:
            up, down = looked[max(e - 1, 0) % 3], looked[min(e + 1, last) % 3]
            _cross_row(up, looked[e % 3], down, n, True, eroded[e % 3])
        d = i - 2  # rows d - 1 .. d + 1 are eroded
        if 0 <= d < rows:
            up, down = eroded[max(d - 1, 0) % 3], eroded[min(d + 1, last) % 3]
            _cross_row(up, eroded[d % 3], down, n, False, flat[d])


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
        self.open_px = open_px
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
        if self.open_px == 3:  # the default: lookup and opening by the 3x3 cross, in one pass
            _look_up_open(hsv, lut, probs)
            return probs
        _look_up(hsv, lut, probs)  # (H, W, n): lut[colour_cells(frame)], in one pass
        if self.kernel is not None:  # OpenCV opens each channel on its own, all in one call
            probs = cv2.morphologyEx(probs, cv2.MORPH_OPEN, self.kernel).reshape(probs.shape)
        return probs
