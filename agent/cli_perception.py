"""`safenav perception calibrate`: fit the colour segmenter's palette from labelled frames."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import cv2
import numpy as np
import typer

perception_app = typer.Typer(
    help="Calibrate and check the perception backends.", no_args_is_help=True
)


def _read_names(path: Path) -> list[str]:
    names = [ln.strip() for ln in path.read_text().splitlines() if ln.strip()]
    if not names:
        raise ValueError(f"{path}: no label names (one per line, line k = label index k)")
    return names


def _pairs(frames: Path, labels: Path) -> list[tuple[Path, Path]]:
    imgs = sorted(frames.glob("*.png"))
    if not imgs:
        raise ValueError(f"{frames}: no .png frames")
    pairs = []
    for f in imgs:
        lab = labels / f.name
        if not lab.exists():
            raise ValueError(f"{f}: no label image {lab}")
        pairs.append((f, lab))
    return pairs


def _load(pairs: list[tuple[Path, Path]]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    imgs, labs = [], []
    for f, lab in pairs:
        img = cv2.imread(str(f), cv2.IMREAD_COLOR)
        lb = cv2.imread(str(lab), cv2.IMREAD_UNCHANGED)
        if img is None or lb is None or lb.ndim != 2:
            raise ValueError(f"{f} / {lab}: expected a BGR image and a one-channel label image")
        imgs.append(img)
        labs.append(lb)
    return imgs, labs


@perception_app.command("calibrate")
def calibrate(
    frames: Annotated[Path, typer.Argument(help="folder of frames (*.png, BGR)")],
    labels: Annotated[Path, typer.Argument(help="folder of label images of the same names")],
    out: Annotated[Path, typer.Option(help="palette file to write (YAML)")],
    names: Annotated[
        Path | None, typer.Option(help="label names, one per line (default LABELS/names.txt)")
    ] = None,
    only: Annotated[
        str | None, typer.Option(help="comma-separated labels to fit (default: all seen)")
    ] = None,
) -> None:
    """Fit each label's colour (HSV mean and spread, and a colour histogram written beside
    it as FILE.hist.npz) from labelled frames; the agent loads them with
    `segmenter.palette: FILE`."""
    from .cli import _fail
    from .perception.calibrate import calibrate as fit
    from .perception.calibrate import write_palette

    try:
        label_names = _read_names(names or labels / "names.txt")
        pairs = _pairs(frames, labels)
        imgs, labs = _load(pairs)
        wanted = [w.strip() for w in only.split(",")] if only else None
        cal = fit(imgs, labs, label_names, wanted)
    except (ValueError, OSError) as e:
        raise _fail(e) from None
    write_palette(out, cal, f"{len(pairs)} labelled frames in {frames}")
    typer.echo(
        f"spreads: {cal.spread_k:g} standard deviations, hue at least {cal.min_hue_spread:g}"
    )
    for k, f in cal.fits.items():
        c = f.colour
        iou = cal.iou.get(k)
        typer.echo(
            f"{k}: bgr {c.bgr} hue +-{c.hue_spread:g} sat +-{c.sat_spread:g} "
            f"val +-{c.val_spread:g} ({f.pixels} px; IoU on these frames "
            f"{'n/a' if iou is None else f'{iou:.3f}'})"
        )
    if cal.histogram is not None and cal.histogram_iou is not None:
        ious = ", ".join(
            f"{k} {'n/a' if v is None else f'{v:.3f}'}" for k, v in cal.histogram_iou.items()
        )
        typer.echo(
            f"colour histogram (used by the segmenter): smoothing {cal.histogram.sigma_bins:g} "
            f"cells; IoU on these frames {ious}"
        )
    typer.echo(f"wrote {out}")
