"""Colour-segmenter calibration: each label's colour fitted from labelled frames (pixels of
that label in HSV: robust centre and spread, median and median absolute deviation, of hue
about its circular mean, of saturation and of value), written as a palette file the colour
segmenter loads (`segmenter.palette`).

A label seen mostly unsaturated (a pavement grey) ignores hue, whose mean means nothing
there. Spreads are `SPREAD_K` standard deviations, floored so a flat-coloured label still
tolerates sensor noise.

The same frames also fit a colour histogram (`histogram.py`: P(label | colour), the
smoothing chosen by IoU as well), written beside the palette (`NAME.hist.npz`) and used by
the segmenter instead of the palette's ellipses when the palette file names it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import yaml

from ..yamlio import FileError, load_yaml
from .histogram import ColourHistogram, fit_histogram
from .palette import LabelColour
from .segmenter import Segmenter

SPREAD_K = 2.0
GREY_SATURATION = 40.0  # mean saturation (0-255) under which hue is ignored
MIN_SPREAD = {"hue": 3.0, "sat": 10.0, "val": 12.0}
MAX_PIXELS_PER_FRAME = 20_000
SPREAD_KS = (2.0, 2.5, 3.0, 4.0, 5.0)
HUE_FLOORS = (3.0, 6.0)
HISTOGRAM_SIGMAS = (0.5, 1.0)  # smoothing of the colour histogram, in cells


class PaletteError(FileError):
    """A palette file that cannot be used."""


@dataclass(frozen=True)
class Fit:
    colour: LabelColour
    pixels: int
    hsv_mean: tuple[float, float, float]


def _hsv_to_bgr(h: float, s: float, v: float) -> tuple[int, int, int]:
    px = np.array([[[round(h) % 180, round(s), round(v)]]], np.uint8)
    b, g, r = cv2.cvtColor(px, cv2.COLOR_HSV2BGR)[0, 0]
    return int(b), int(g), int(r)


def fit_palette(
    frames: Iterable[np.ndarray],
    labels: Iterable[np.ndarray],
    names: Sequence[str],
    wanted: Sequence[str] | None = None,
    seed: int = 0,
    spread_k: float = SPREAD_K,
    min_hue_spread: float = MIN_SPREAD["hue"],
) -> dict[str, Fit]:
    """Fit the wanted labels from frames (H, W, 3) uint8 BGR and their label images (H, W)
    of indices into `names` (other values, e.g. 255 for the sky, are no label). A wanted
    label seen in fewer than 50 pixels is an error (its colour cannot be guessed); without
    `wanted`, every named label seen that often is fitted."""
    explicit = wanted is not None
    wanted = list(wanted) if wanted is not None else list(names)
    unknown = [w for w in wanted if w not in names]
    if unknown:
        raise ValueError(f"labels {unknown} are not among the label names {list(names)}")
    g = np.random.default_rng(seed)
    samples: dict[str, list[np.ndarray]] = {w: [] for w in wanted}
    n_frames = 0
    for frame, lab in zip(frames, labels, strict=True):
        n_frames += 1
        if frame.shape[:2] != lab.shape:
            raise ValueError(f"frame {n_frames}: image {frame.shape[:2]} but labels {lab.shape}")
        hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV).reshape(-1, 3)
        flat = lab.reshape(-1)
        for w in wanted:
            idx = np.flatnonzero(flat == names.index(w))
            if len(idx) > MAX_PIXELS_PER_FRAME:
                idx = g.choice(idx, MAX_PIXELS_PER_FRAME, replace=False)
            samples[w].append(hsv[idx].astype(np.float64))
    out: dict[str, Fit] = {}
    for w in wanted:
        px = np.concatenate(samples[w]) if samples[w] else np.zeros((0, 3))
        if len(px) < 50:
            if not explicit:
                continue
            raise ValueError(f"label {w!r}: {len(px)} pixels in {n_frames} frames; need 50")
        out[w] = _fit_one(px, spread_k, min_hue_spread)
    if not out:
        raise ValueError(f"no label has 50 pixels in {n_frames} frames")
    return out


def _robust(x: np.ndarray) -> tuple[float, float]:
    """Median and standard deviation from the median absolute deviation: a label's main
    colour, not dragged by a minority of other pixels (a stop sign's white rim)."""
    med = float(np.median(x))
    return med, 1.4826 * float(np.median(np.abs(x - med)))


def _fit_one(px: np.ndarray, k: float, min_hue: float) -> Fit:
    ang = px[:, 0] * (2 * math.pi / 180)
    c, s = float(np.cos(ang).mean()), float(np.sin(ang).mean())
    centre = math.atan2(s, c) * 180 / (2 * math.pi)  # circular mean, in OpenCV hue units
    # hue about that centre, unwrapped to (-90, 90], then robust like the others
    rel = (px[:, 0] - centre + 90.0) % 180.0 - 90.0
    h_off, h_std = _robust(rel)
    h = (centre + h_off) % 180.0
    sat, s_std = _robust(px[:, 1])
    val, v_std = _robust(px[:, 2])
    hue_spread = 90.0 if sat < GREY_SATURATION else max(k * h_std, min_hue)
    colour = LabelColour(
        _hsv_to_bgr(h, sat, val),
        hue_spread=round(min(hue_spread, 90.0), 2),
        sat_spread=round(max(k * s_std, MIN_SPREAD["sat"]), 2),
        val_spread=round(max(k * v_std, MIN_SPREAD["val"]), 2),
    )
    return Fit(colour, len(px), (round(h, 2), round(sat, 2), round(val, 2)))


@dataclass(frozen=True)
class Calibration:
    fits: dict[str, Fit]
    spread_k: float
    min_hue_spread: float
    iou: dict[str, float | None]  # on the calibration frames, with the chosen spreads
    histogram: ColourHistogram | None = None
    histogram_iou: dict[str, float | None] | None = None


def _mean_iou(iou: dict[str, float | None]) -> float:
    return float(np.mean([v for v in iou.values() if v is not None] or [0.0]))


def _score(seg: Segmenter, frames: Sequence[np.ndarray], labels: Sequence[np.ndarray],
           names: Sequence[str], fitted: tuple[str, ...]) -> dict[str, float | None]:  # fmt: skip
    from ..evaluation.perception import SegmentationScore

    score = SegmentationScore(fitted)
    for img, lab in zip(frames, labels, strict=True):
        score.add(seg.segment(img, fitted), lab, names)
    return score.iou()


def calibrate(
    frames: Sequence[np.ndarray],
    labels: Sequence[np.ndarray],
    names: Sequence[str],
    wanted: Sequence[str] | None = None,
) -> Calibration:
    """Fit the palette, choosing how wide each colour is (`spread_k` standard deviations,
    the hue floor) by the mean per-label IoU the colour segmenter then reaches on these
    frames: the widths are fitted too, not guessed. Then the colour histogram of the same
    labels, its smoothing chosen the same way."""
    from .color import ColorSegmenter

    best: Calibration | None = None
    for k in SPREAD_KS:
        for hue in HUE_FLOORS:
            fits = fit_palette(frames, labels, names, wanted, spread_k=k, min_hue_spread=hue)
            fitted = tuple(fits)
            seg = ColorSegmenter({n: f.colour for n, f in fits.items()})
            iou = _score(seg, frames, labels, names, fitted)
            if best is None or _mean_iou(iou) > _mean_iou(best.iou):
                best = Calibration(fits, k, hue, iou)
    assert best is not None
    fitted = tuple(best.fits)
    counted = fit_histogram(frames, labels, names, fitted)
    hist, hist_iou = None, None
    for sigma in HISTOGRAM_SIGMAS:
        h = ColourHistogram(counted.labels, counted.counts, sigma)
        iou = _score(ColorSegmenter(histogram=h), frames, labels, names, fitted)
        if hist_iou is None or _mean_iou(iou) > _mean_iou(hist_iou):
            hist, hist_iou = h, iou
    return dataclasses.replace(best, histogram=hist, histogram_iou=hist_iou)


def histogram_path(palette: Path) -> Path:
    return palette.with_name(palette.stem + ".hist.npz")


def write_palette(path: Path, cal: Calibration, source: str) -> None:
    fits = cal.fits
    doc = {
        "fitted_from": source,
        "spread_k": cal.spread_k,
        "min_hue_spread": cal.min_hue_spread,
        "iou_on_these_frames": {
            k: (None if v is None else round(v, 4)) for k, v in cal.iou.items()
        },
        "labels": {
            k: {
                "bgr": list(f.colour.bgr),
                "hue_spread": f.colour.hue_spread,
                "sat_spread": f.colour.sat_spread,
                "val_spread": f.colour.val_spread,
                "pixels": f.pixels,
                "hsv_mean": list(f.hsv_mean),
            }
            for k, f in fits.items()
        },
    }
    if cal.histogram is not None:
        hp = histogram_path(path)
        cal.histogram.save(hp)
        doc["histogram"] = {
            "file": hp.name,
            "sigma_bins": cal.histogram.sigma_bins,
            "iou_on_these_frames": {
                k: (None if v is None else round(v, 4))
                for k, v in (cal.histogram_iou or {}).items()
            },
        }
    path.parent.mkdir(parents=True, exist_ok=True)
    head = "# colour palette written by `safenav perception calibrate` (README, Perception)\n"
    path.write_text(head + yaml.safe_dump(doc, sort_keys=False))


def load_palette(path: str | Path) -> dict[str, LabelColour]:
    """A palette file as written by `write_palette`; a bad entry is a `PaletteError` naming
    the file, line and field."""
    data, marks = load_yaml(path, PaletteError)
    labels = data.get("labels") if isinstance(data, dict) else None
    if not isinstance(labels, dict) or not labels:
        raise PaletteError(path, marks.line(()), "labels", "a mapping of label -> colour")
    out: dict[str, LabelColour] = {}
    for name, entry in labels.items():
        loc = ("labels", name)
        if not isinstance(entry, dict):
            raise PaletteError(path, marks.line(loc), f"labels.{name}", "a mapping")
        bgr = entry.get("bgr")
        if not (
            isinstance(bgr, list)
            and len(bgr) == 3
            and all(isinstance(v, int) and 0 <= v <= 255 for v in bgr)
        ):
            raise PaletteError(
                path, marks.line((*loc, "bgr")), f"labels.{name}.bgr", "three integers 0-255"
            )
        spreads = {}
        for key in ("hue_spread", "sat_spread", "val_spread"):
            v = entry.get(key)
            if not isinstance(v, int | float) or not v > 0:
                raise PaletteError(
                    path, marks.line((*loc, key)), f"labels.{name}.{key}", "a positive number"
                )
            spreads[key] = float(v)
        out[str(name)] = LabelColour((bgr[0], bgr[1], bgr[2]), **spreads)
    return out


def load_histogram(path: str | Path) -> ColourHistogram | None:
    """The colour histogram a palette file names (`histogram.file`, relative to the palette),
    None when it names none; a bad entry or file is a `PaletteError`."""
    data, marks = load_yaml(path, PaletteError)
    entry = data.get("histogram") if isinstance(data, dict) else None
    if entry is None:
        return None
    if not isinstance(entry, dict) or not isinstance(entry.get("file"), str):
        raise PaletteError(path, marks.line(("histogram",)), "histogram.file", "a file name")
    sigma = entry.get("sigma_bins", 0.5)
    if not isinstance(sigma, int | float) or not sigma >= 0:
        line = marks.line(("histogram", "sigma_bins"))
        raise PaletteError(path, line, "histogram.sigma_bins", "a number >= 0")
    file = Path(path).parent / entry["file"]
    try:
        return ColourHistogram.load(file, float(sigma))
    except ValueError as e:
        raise PaletteError(
            path, marks.line(("histogram", "file")), "histogram.file", str(e)
        ) from None
