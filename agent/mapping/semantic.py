"""Semantic grid: per-label probabilities fused over time, world-fixed.

Fusion is a confidence-weighted average per cell: each observation adds weight `w` and the
cell's old weight first decays by exp(-decay_per_s * dt) (so moving things fade) and is capped
(so old evidence cannot freeze a cell). Unobserved cells have weight 0: unknown.

Copy on write: after a `snapshot()` (O(1): it shares the arrays of the moment) an update
replaces the arrays instead of writing into them, so a snapshot never changes; the planner
and the re-screening work on snapshots while perception keeps fusing frames. A grid no
snapshot shares (a raised label's own grid) is updated in place.

The arrays an update replaces are kept, with the windows updated since (`_Spare`): once
no snapshot holding them is alive, the next copy on write reuses them, bringing only those
windows up to date instead of copying the whole grid (a snapshot per frame, each dead by
the next frame's update: 0.37 ms a frame of copying on the paper flight's 100 m grid).
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .grid import GridSpec, Window
from .projection import Observation

_SPARE_WINDOWS = 16  # behind by more updates than this, the spare costs a whole copy anyway


@dataclass
class _Spare:
    """Arrays an update replaced: reusable once `holders` (the snapshots that share them)
    are all dead, after copying in the `behind` windows updated since."""

    probs: np.ndarray
    weight: np.ndarray
    holders: list[weakref.ref[SemanticGrid]]
    behind: list[Window] = field(default_factory=list)

    def free(self) -> bool:
        return all(h() is None for h in self.holders)


class SemanticGrid:
    def __init__(
        self,
        spec: GridSpec,
        labels: tuple[str, ...],
        decay_per_s: float = 0.0,
        max_weight: float = 20.0,
    ) -> None:
        self.spec = spec
        self.labels = labels
        self.decay_per_s = decay_per_s
        self.max_weight = max_weight
        self.probs = np.zeros((spec.rows, spec.cols, len(labels)), np.float32)
        self.weight = np.zeros(spec.shape, np.float32)
        self.t_last_s: float | None = None
        self._shared = False  # a snapshot holds the arrays: copy them before writing
        self._holders: list[weakref.ref[SemanticGrid]] = []  # the snapshots that do
        self._spare: _Spare | None = None

    def __getstate__(self) -> dict[str, object]:
        """Pickled or deep-copied without the spare and its snapshots (weak references)."""
        return {k: v for k, v in self.__dict__.items() if k not in ("_holders", "_spare")}

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        self._holders, self._spare = [], None

    @property
    def known(self) -> np.ndarray:
        return self.weight > 0

    def index(self, label: str) -> int:
        return self.labels.index(label)

    def update(self, obs: Observation, t_s: float, weight: float = 1.0) -> Window:
        """Fold in one observation; returns the window of cells that changed."""
        if obs.window.empty or not obs.valid.any():
            return Window.none()
        if obs.probs.shape[2] != len(self.labels):
            raise ValueError(
                f"observation has {obs.probs.shape[2]} labels, grid has {len(self.labels)}"
            )
        if not np.isfinite(obs.probs).all():
            raise ValueError("observation contains non-finite probabilities")
        lam = 1.0
        if self.t_last_s is not None and self.decay_per_s > 0:
            lam = math.exp(-self.decay_per_s * max(0.0, t_s - self.t_last_s))
        self.t_last_s = t_s
        if self._shared:  # copy on write: snapshots keep the old arrays
            self._copy_on_write()
        sl = obs.window.slices
        f32 = np.float32
        _fold(
            self.probs[sl], self.weight[sl], obs.probs, obs.valid, f32(lam), f32(weight),
            f32(self.max_weight),
        )  # fmt: skip
        if self._spare is not None:
            self._spare.behind.append(obs.window)
            if len(self._spare.behind) > _SPARE_WINDOWS:
                self._spare = None
        return obs.window

    def _copy_on_write(self) -> None:
        """New arrays for the updates to come, equal to the shared ones: the spare brought
        up to date where no snapshot holds it any more, else a copy. The shared arrays
        become the spare."""
        spare = self._spare
        if spare is not None and spare.free():
            probs, weight = spare.probs, spare.weight
            for w in spare.behind:
                probs[w.slices] = self.probs[w.slices]
                weight[w.slices] = self.weight[w.slices]
        else:
            probs, weight = self.probs.copy(), self.weight.copy()
        self._spare = _Spare(self.probs, self.weight, self._holders)
        self.probs, self.weight, self._holders = probs, weight, []
        self._shared = False

    def set_truth(self, label_index: np.ndarray) -> None:
        """Fill the grid with certain labels (tests, and maps known in advance)."""
        probs = np.zeros_like(self.probs)
        for k in range(len(self.labels)):
            probs[:, :, k] = label_index == k
        self.probs = probs
        self.weight = np.full_like(self.weight, self.max_weight)
        self._shared, self._holders, self._spare = False, [], None

    def snapshot(self) -> SemanticGrid:
        """The grid as it is now, unaffected by later updates (shares the arrays)."""
        self._shared = True
        snap = SemanticGrid.__new__(SemanticGrid)
        snap.__dict__.update(self.__dict__)
        snap._holders, snap._spare = [], None
        self._holders.append(weakref.ref(snap))
        return snap

    def probs_at(self, north_m: float, east_m: float) -> np.ndarray:
        i, j = self.spec.cell_of(north_m, east_m)
        if not (0 <= i < self.spec.rows and 0 <= j < self.spec.cols):
            return np.zeros(len(self.labels), np.float32)
        return self.probs[i, j].copy()


@njit(cache=True)
def _fold(
    P: np.ndarray,
    W: np.ndarray,
    probs: np.ndarray,
    valid: np.ndarray,
    lam: np.float32,
    weight: np.float32,
    max_weight: np.float32,
) -> None:
    """At each valid cell of the window: the old weight decays by `lam`, the observation's
    (clipped to [0, 1]) is averaged in with `weight`, the weight is capped. In float32 step
    by step, what the masked numpy form did (bit for bit), in one pass over the window."""
    h, w, n = probs.shape
    one, zero = np.float32(1.0), np.float32(0.0)
    for i in range(h):
        for j in range(w):
            if not valid[i, j]:
                continue
            w_old = W[i, j] * lam
            total = w_old + weight
            alpha = weight / total
            W[i, j] = min(total, max_weight)
            keep = one - alpha
            for k in range(n):
                x = min(max(probs[i, j, k], zero), one)
                P[i, j, k] = P[i, j, k] * keep + x * alpha
