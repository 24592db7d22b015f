"""Perception (I/O and models): frame sources, and segmenters turning a BGR frame into
per-label probabilities (H, W, n) float32 in [0, 1]."""
