"""The tiny CLIPSeg checkpoint the tests build (real architecture, few layers, small sizes)."""

from __future__ import annotations

from pathlib import Path

from bench.clipseg_models import tiny


def build_tiny_clipseg(folder: Path, image_size: int = 352, **kw: object) -> Path:
    return tiny(folder, image_size, **kw)  # type: ignore[arg-type]
