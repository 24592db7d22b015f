"""What the agent believes, as the map view the signals read: the active cost map's distance
field, the semantic grid's label probabilities, the stop signs found in it."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numba import njit
from scipy import ndimage

from .costmap import CostMap, stop_signs
from .semantic import SemanticGrid

HOLE_FILL_CELLS = 3  # closing window: fills misclassified cells up to about 2 cells wide


@njit(cache=True)
def _closing_at(
    probs: np.ndarray, weight: np.ndarray, k: int, i: int, j: int, h: int
) -> np.float32:
    """The grey closing (max over a (2h+1)^2 window, then min over one) of label k's layer
    at cell (i, j), unseen cells and those beyond the grid 0: the numpy sliding-window
    closing of the 4h+1 patch around it, in one pass (max and min are exact: the same
    float32 value; a NaN anywhere gives NaN, as numpy's reductions do)."""
    rows, cols = weight.shape
    zero = np.float32(0.0)
    best = np.float32(np.inf)
    for u in range(2 * h + 1):
        for v in range(2 * h + 1):
            top = np.float32(-np.inf)
            for a in range(2 * h + 1):
                r = i - 2 * h + u + a
                for b in range(2 * h + 1):
                    c = j - 2 * h + v + b
                    x = (
                        probs[r, c, k]
                        if 0 <= r < rows and 0 <= c < cols and weight[r, c] > 0
                        else zero
                    )
                    if x != x:
                        return np.float32(np.nan)
                    if x > top:
                        top = x
            if top < best:
                best = top
    return best


class BeliefView:
    """Label probabilities are read from a grey-scale *closing* of each label's layer over
    the seen cells (`HOLE_FILL_CELLS`): a few cells of a sidewalk misread as grass are not
    a way off it. Raw, they were: 8 of 79 samples of a crossing read "off the sidewalk",
    each satisfied the exit rule's F[0,5] anew, and routes were screened across a ring that
    takes 7.5 s to cross under a 5 s rule. A closing keeps the band's width."""

    def __init__(
        self,
        costmap: CostMap,
        grid: SemanticGrid,
        stops: Sequence[tuple[float, float]] | None = None,
    ) -> None:
        """`stops`: the grid's stop signs when the caller knows them unchanged (found anew
        otherwise: a labelling pass over the whole grid)."""
        self.costmap = costmap
        self.grid = grid
        self._stops = (
            stop_signs(grid.probs, grid.known, grid.spec, grid.labels) if stops is None else stops
        )

    def _closed_at(self, k: int, i: int, j: int) -> float:
        """The closing of label k's layer (unseen cells 0) at cell (i, j), from the cells
        around it only: a view lives for one frame, and closing the whole grid per view cost
        more than every lookup of a flight together."""
        grid = self.grid
        if not grid.weight[i, j] > 0:
            return 0.0
        return float(_closing_at(grid.probs, grid.weight, k, i, j, HOLE_FILL_CELLS // 2))

    def dist_o_m(self, north_m: float, east_m: float) -> float:
        return self.costmap.dist_o_point(north_m, east_m)

    def label_probability(self, label: str, north_m: float, east_m: float) -> float:
        if label not in self.grid.labels:
            return 0.0
        i, j = self.grid.spec.cell_of(north_m, east_m)
        if not (0 <= i < self.grid.spec.rows and 0 <= j < self.grid.spec.cols):
            return 0.0
        return self._closed_at(self.grid.index(label), i, j)

    def seen(self, north_m: float, east_m: float) -> bool:
        """Whether the camera has seen the cell (its label probabilities are evidence)."""
        i, j = self.grid.spec.cell_of(north_m, east_m)
        inside = 0 <= i < self.grid.spec.rows and 0 <= j < self.grid.spec.cols
        return bool(inside and self.grid.weight[i, j] > 0)

    # -- the same reads for many points at once (`signals.signals_along`) ------------------
    def _cells(self, north_m: np.ndarray, east_m: np.ndarray) -> tuple[np.ndarray, ...]:
        spec = self.grid.spec
        i = np.floor((np.asarray(north_m, float) - spec.origin_n_m) / spec.resolution_m)
        j = np.floor((np.asarray(east_m, float) - spec.origin_e_m) / spec.resolution_m)
        inside = (i >= 0) & (i < spec.rows) & (j >= 0) & (j < spec.cols)
        return i.astype(np.int64), j.astype(np.int64), inside

    def dist_o_m_many(self, north_m: np.ndarray, east_m: np.ndarray) -> np.ndarray:
        return np.asarray(self.costmap.dist_o_at(north_m, east_m), float)

    def seen_many(self, north_m: np.ndarray, east_m: np.ndarray) -> np.ndarray:
        i, j, inside = self._cells(north_m, east_m)
        out = np.zeros(len(i), bool)
        out[inside] = self.grid.weight[i[inside], j[inside]] > 0
        return out

    def label_probability_many(
        self, label: str, north_m: np.ndarray, east_m: np.ndarray
    ) -> np.ndarray:
        """`label_probability` at every point: the closing computed once over the box the
        points span (plus the window's reach), the same values as cell by cell."""
        i, j, inside = self._cells(north_m, east_m)
        out = np.zeros(len(i), float)
        if label not in self.grid.labels or not inside.any():
            return out
        grid, h = self.grid, HOLE_FILL_CELLS // 2
        ii, jj = i[inside], j[inside]
        # the layer (unseen cells and beyond the grid 0) over the points' box plus the
        # closing's reach (2h): values near the box's edge are wrong but never read
        r0, r1 = int(ii.min()) - 2 * h, int(ii.max()) + 2 * h + 1
        c0, c1 = int(jj.min()) - 2 * h, int(jj.max()) + 2 * h + 1
        ga, gb = max(r0, 0), min(r1, grid.spec.rows)
        gc, gd = max(c0, 0), min(c1, grid.spec.cols)
        box = np.zeros((r1 - r0, c1 - c0), np.float32)
        known = grid.weight[ga:gb, gc:gd] > 0
        box[ga - r0 : gb - r0, gc - c0 : gd - c0] = np.where(
            known, grid.probs[ga:gb, gc:gd, grid.index(label)], 0.0
        )
        closed = ndimage.minimum_filter(
            ndimage.maximum_filter(box, size=2 * h + 1, mode="constant", cval=0.0),
            size=2 * h + 1,
            mode="constant",
            cval=0.0,
        )
        vals = closed[ii - r0, jj - c0].astype(float)
        vals[~(grid.weight[ii, jj] > 0)] = 0.0
        out[inside] = vals
        return out

    @property
    def stop_signs(self) -> Sequence[tuple[float, float]]:
        return self._stops
