"""The segmenter protocol and the checks every backend applies to its input and output."""

from __future__ import annotations

from typing import Protocol

import numpy as np


class SegmenterError(RuntimeError):
    """A segmenter that cannot run: missing or incomplete model, bad configuration."""


class Segmenter(Protocol):
    name: str

    def segment(self, frame_bgr: np.ndarray, labels: tuple[str, ...]) -> np.ndarray:
        """Per-label probabilities (H, W, n) float32 in [0, 1] for the label names."""
        ...


def check_frame(frame: object) -> np.ndarray:
    """A frame must be a uint8 (H, W, 3) BGR image; anything else is a clear error."""
    if not isinstance(frame, np.ndarray):
        raise ValueError(f"frame must be a numpy array, got {type(frame).__name__}")
    if frame.dtype != np.uint8:
        raise ValueError(f"frame must be uint8 BGR, got dtype {frame.dtype}")
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.shape[0] < 8 or frame.shape[1] < 8:
        raise ValueError(f"frame must be (H, W, 3) BGR, got shape {frame.shape}")
    return frame
