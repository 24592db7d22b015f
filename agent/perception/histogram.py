"""Colour histograms fitted from labelled frames: P(label | colour) as the colour
segmenter's lookup table.

Each label's pixels are counted in the segmenter's own 32x32x32 HSV cells (full-range hue,
as `ColorSegmenter.segment` indexes them), with one more row for every pixel of no fitted
label (sky, poles), smoothed by a Gaussian of `sigma_bins` cells (hue wraps around), and
divided by the smoothed total plus a pseudo-count whose weight goes to a prior (the
palette's ellipses, in the colour segmenter): a colour seldom seen is not a confident
label, and a colour never seen (a stop sign brighter than any in the fitting frames:
campaign seed 153 flew past a sign it never mapped) is what the ellipses say rather than
nothing. Unlike one HSV ellipse per label, a histogram keeps the several looks of a label
(lit and shadowed grass) and the boundaries between labels that overlap: on held-out
frames, grass 0.93 -> 0.99 IoU and tree 0.92 -> 0.87 (the tree label loses lit crown edges
and no longer takes shadowed grass; docs/BENCHMARKS.md).

The file (`.npz`) holds the integer counts, so a re-fit is compared exactly.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.ndimage import gaussian_filter

BINS = 32
PSEUDO_COUNT = 1.0


def colour_cells(frame_bgr: np.ndarray) -> np.ndarray:
    """(H, W) index of each pixel's HSV cell (the segmenter's table index; uint16, as the
    32^3 cells fit and the narrower arrays halve the time)."""
    hsv = np.asarray(cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2HSV_FULL), np.uint8)
    q = np.right_shift(hsv, 3).astype(np.uint16)
    out: np.ndarray = (q[..., 0] << 10) | (q[..., 1] << 5) | q[..., 2]
    return out


@dataclass(frozen=True)
class ColourHistogram:
    labels: tuple[str, ...]
    counts: np.ndarray  # (len(labels) + 1, BINS**3) int64; the last row: no fitted label
    sigma_bins: float = 0.5

    def lut(self, labels: tuple[str, ...], prior: np.ndarray | None = None) -> np.ndarray:
        """(n, BINS**3) float32 probabilities of `labels` (each must be fitted) per cell
        (the colour segmenter caches it per label set). `prior` ((n, BINS**3), e.g. the
        palette's ellipses) is what a cell holds before any count: the pseudo-count's weight
        goes to it, so a colour never seen takes the prior and a colour seen often its
        counts; without a prior a colour never seen is no label."""
        smooth = np.stack(
            [
                gaussian_filter(
                    c.reshape(BINS, BINS, BINS).astype(np.float64),
                    self.sigma_bins,
                    mode=("wrap", "nearest", "nearest"),
                ).reshape(-1)
                for c in self.counts
            ]
        )
        total = smooth.sum(axis=0) + PSEUDO_COUNT
        rows = [self.labels.index(lab) for lab in labels]
        num = smooth[rows]
        if prior is not None:
            prior = np.asarray(prior, np.float64)
            if prior.shape != num.shape:
                raise ValueError(f"prior has shape {prior.shape}; expected {num.shape}")
            num = num + PSEUDO_COUNT * prior
        return np.ascontiguousarray((num / total).astype(np.float32))

    def save(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        with path.open("wb") as f:  # a file object: numpy adds no suffix of its own
            np.savez_compressed(f, labels=np.array(self.labels), counts=self.counts)

    @classmethod
    def load(cls, path: Path, sigma_bins: float) -> ColourHistogram:
        """Raises ValueError naming what is wrong with the file."""
        try:
            with np.load(path, allow_pickle=False) as z:
                labels = tuple(str(x) for x in z["labels"])
                counts = np.asarray(z["counts"])
        except (OSError, KeyError, ValueError) as e:
            raise ValueError(f"{path}: not a colour histogram file ({e})") from None
        if counts.shape != (len(labels) + 1, BINS**3) or counts.dtype.kind not in "iu":
            raise ValueError(
                f"{path}: counts {counts.shape} {counts.dtype}; expected integer counts "
                f"({len(labels) + 1}, {BINS**3})"
            )
        return cls(labels, counts.astype(np.int64), sigma_bins)


def fit_histogram(
    frames: Iterable[np.ndarray],
    labels: Iterable[np.ndarray],
    names: Sequence[str],
    wanted: Sequence[str],
    sigma_bins: float = 0.5,
) -> ColourHistogram:
    """Count every pixel of the frames by label (index into `names`; other values and
    labels not wanted go to the last row)."""
    idx = [names.index(w) for w in wanted]
    counts = np.zeros((len(wanted) + 1, BINS**3), np.int64)
    for frame, lab in zip(frames, labels, strict=True):
        cells = colour_cells(frame).reshape(-1)
        flat = lab.reshape(-1)
        rest = np.ones(flat.shape, bool)
        for k, i in enumerate(idx):
            sel = flat == i
            rest &= ~sel
            counts[k] += np.bincount(cells[sel], minlength=BINS**3)
        counts[-1] += np.bincount(cells[rest], minlength=BINS**3)
    return ColourHistogram(tuple(wanted), counts, sigma_bins)
