"""Perception accuracy against the simulator's truth: per-label IoU of a segmenter's output
against the renderer's label image, accumulated over a flight's frames (pure numpy)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numba import njit

PRESENT = 0.5  # a pixel shows label k when p_k is the largest and at least this


@njit(cache=True, nogil=True)
def _confusion(
    probs: np.ndarray, truth: np.ndarray, code: np.ndarray, present: float, out: np.ndarray
) -> None:
    """Add one frame to `out[p + 1, t + 1]`: p the pixel's predicted label (the first most
    probable, as numpy's argmax picks; -1 where it is under `present` or NaN), t its true one
    (`code[truth]`; -1: none, and for a truth value outside `code`). One pass over the
    pixels: numpy's argmax over a short last axis cost 2 ms a frame. Without the GIL: the
    simulator scores frames on a thread beside the flight."""
    rows, cols, n = probs.shape
    for i in range(rows):
        for j in range(cols):
            best, top = 0, probs[i, j, 0]
            if top == top:  # NaN wins argmax where it first appears
                for k in range(1, n):
                    p = probs[i, j, k]
                    if p != p:
                        best, top = k, p
                        break
                    if p > top:
                        best, top = k, p
            tv = truth[i, j]
            t = code[tv] if 0 <= tv < code.size else -1
            out[best + 1 if top >= present else 0, t + 1] += 1


@dataclass
class SegmentationScore:
    """Intersections and unions per label, summed over frames (IoU of the whole flight,
    not a mean of per-frame ratios, so frames without a label do not count as 0 or 1)."""

    labels: tuple[str, ...]
    inter: np.ndarray = field(init=False)
    union: np.ndarray = field(init=False)
    truth_px: np.ndarray = field(init=False)
    frames: int = 0

    def __post_init__(self) -> None:
        n = len(self.labels)
        self.inter = np.zeros(n, np.int64)
        self.union = np.zeros(n, np.int64)
        self.truth_px = np.zeros(n, np.int64)

    def add(self, probs: np.ndarray, truth: np.ndarray, truth_names: Sequence[str]) -> None:
        """One frame: `probs` (H, W, n) over `self.labels`, `truth` (H, W) indices into
        `truth_names` (other values: no label, e.g. the sky)."""
        if probs.shape[:2] != truth.shape or probs.shape[2] != len(self.labels):
            raise ValueError(
                f"probabilities {probs.shape} do not match truth {truth.shape} and "
                f"{len(self.labels)} labels"
            )
        code = np.full(len(truth_names), -1, np.int64)  # truth value -> index in self.labels
        for k, name in enumerate(self.labels):
            if name in truth_names:
                code[truth_names.index(name)] = k
        n = len(self.labels)
        conf = np.zeros((n + 1, n + 1), np.int64)
        _confusion(np.ascontiguousarray(probs), np.asarray(truth), code, PRESENT, conf)
        inter = np.diagonal(conf)[1:]
        truth_px, pred_px = conf[:, 1:].sum(axis=0), conf[1:, :].sum(axis=1)
        self.inter += inter
        self.union += pred_px + truth_px - inter
        self.truth_px += truth_px
        self.frames += 1

    def iou(self) -> dict[str, float | None]:
        """Per label; None for a label neither shown nor predicted in any frame."""
        return {
            name: (float(self.inter[k] / self.union[k]) if self.union[k] else None)
            for k, name in enumerate(self.labels)
        }


def map_accuracy(
    belief: np.ndarray,
    known: np.ndarray,
    labels: Sequence[str],
    truth: np.ndarray,
    truth_names: Sequence[str],
    obstacle_labels: Sequence[str],
    true_dist_o_m: np.ndarray,
    clearance_m: float,
    resolution_m: float,
    lethal: np.ndarray,
    trees_rc: Sequence[tuple[float, float, float]] = (),
) -> dict[str, object]:
    """The fused map against the scene's true map, both on the agent's grid: `belief`
    (rows, cols) label index (-1 unknown), `truth` (rows, cols) indices into `truth_names`,
    `true_dist_o_m` the true distance to the nearest obstacle per cell.

    - `iou`: per label over the cells the agent saw;
    - `false_free_in_buffer`: seen cells within `clearance_m` of a true obstacle that the
      cost map (`lethal`, the final mode's buffer with its margins) lets a route cross:
      the cells that can let a route break the buffer rule, count and share;
    - `obstacle_error_m`: per true tree (row, col, radius in cells) seen, the distance
      from its centre to the centroid of the mapped obstacle cells within its radius + 1 m
      (None where none was mapped there)."""
    seen = known & (belief >= 0)
    iou: dict[str, float | None] = {}
    for k, name in enumerate(labels):
        t = (truth == truth_names.index(name)) if name in truth_names else np.zeros_like(seen)
        p = belief == k
        union = int((seen & (p | t)).sum())
        iou[name] = float((seen & p & t).sum() / union) if union else None
    obstacle = np.isin(belief, [labels.index(n) for n in obstacle_labels if n in labels])
    in_buffer = seen & (true_dist_o_m < clearance_m)
    false_free = in_buffer & ~lethal
    errors: list[float | None] = []
    rows, cols = belief.shape
    ii, jj = np.mgrid[0:rows, 0:cols]
    for r, c, rad in trees_rc:
        near = np.hypot(ii - r, jj - c) <= rad + 1.0 / resolution_m
        if not (seen & near).any():
            continue  # never seen: nothing to measure
        m = near & obstacle & seen
        if not m.any():
            errors.append(None)
            continue
        errors.append(float(np.hypot(ii[m].mean() - r, jj[m].mean() - c) * resolution_m))
    measured = [e for e in errors if e is not None]
    return {
        "iou": iou,
        "seen_cells": int(seen.sum()),
        "false_free_in_buffer": int(false_free.sum()),
        "false_free_in_buffer_share": (
            float(false_free.sum() / in_buffer.sum()) if in_buffer.any() else None
        ),
        "trees_seen": len(errors),
        "trees_missed": sum(e is None for e in errors),
        "obstacle_error_m_mean": float(np.mean(measured)) if measured else None,
        "obstacle_error_m_max": float(np.max(measured)) if measured else None,
    }
