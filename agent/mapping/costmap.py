"""Cost map per mode: C = S . c (the paper's equation) plus a base cost per metre, the
obstacle buffer (rule 2) as lethal cells within the mode's clearance, the configured cost for
unknown cells. Rebuilding for a new mode is a pure function of the same semantic grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import cv2
import numpy as np

from .constants import LETHAL, OBSTACLE_PROBABILITY
from .grid import GridSpec, Window
from .inflation import distance_to_obstacles

STOP_SIGN = "stop_sign"  # the label whose blobs are stop signs

if TYPE_CHECKING:
    from ..rules import ModeRules


@dataclass(frozen=True)
class CostParams:
    labels: tuple[str, ...]
    label_costs: dict[str, float]  # per metre, for probability 1 of the label
    base_cost_per_m: float
    clearance_m: float
    obstacle_labels: tuple[str, ...]
    unknown_cost_per_m: float
    mode: str = ""

    @staticmethod
    def from_mode(
        mode: ModeRules,
        labels: tuple[str, ...],
        obstacle_labels: tuple[str, ...],
        unknown_cost_per_m: float,
    ) -> CostParams:
        return CostParams(
            labels,
            dict(mode.label_costs),
            mode.base_cost_per_m,
            mode.clearance_m,
            obstacle_labels,
            unknown_cost_per_m,
            mode.name,
        )

    @property
    def cost_vector(self) -> np.ndarray:
        return np.array([self.label_costs.get(lab, 0.0) for lab in self.labels], np.float32)


@dataclass(frozen=True)
class CostMap:
    spec: GridSpec
    cost: np.ndarray  # (rows, cols) float32 cost per metre; LETHAL = inf
    dist_o_m: np.ndarray  # distance to the nearest obstacle cell (m)
    obstacle: np.ndarray  # bool
    known: np.ndarray  # bool
    params: CostParams

    @property
    def lethal(self) -> np.ndarray:
        return ~np.isfinite(self.cost)

    def _ij(
        self, north_m: np.ndarray, east_m: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r = self.spec.resolution_m
        i = np.floor((np.asarray(north_m) - self.spec.origin_n_m) / r).astype(int)
        j = np.floor((np.asarray(east_m) - self.spec.origin_e_m) / r).astype(int)
        inside = (i >= 0) & (i < self.spec.rows) & (j >= 0) & (j < self.spec.cols)
        return np.clip(i, 0, self.spec.rows - 1), np.clip(j, 0, self.spec.cols - 1), inside

    def cost_at(self, north_m: np.ndarray, east_m: np.ndarray) -> np.ndarray:
        """Cost per metre at points; outside the grid is lethal."""
        i, j, inside = self._ij(north_m, east_m)
        return np.where(inside, self.cost[i, j], LETHAL)

    def dist_o_at(self, north_m: np.ndarray, east_m: np.ndarray) -> np.ndarray:
        """Distance to the nearest obstacle, bilinear in the distance field (0 outside)."""
        r = self.spec.resolution_m
        fi = (np.asarray(north_m, float) - self.spec.origin_n_m) / r - 0.5
        fj = (np.asarray(east_m, float) - self.spec.origin_e_m) / r - 0.5
        inside = (
            (fi >= -0.5)
            & (fi <= self.spec.rows - 0.5)
            & (fj >= -0.5)
            & (fj <= self.spec.cols - 0.5)
        )
        i0 = np.clip(np.floor(fi).astype(int), 0, self.spec.rows - 1)
        j0 = np.clip(np.floor(fj).astype(int), 0, self.spec.cols - 1)
        i1 = np.clip(i0 + 1, 0, self.spec.rows - 1)
        j1 = np.clip(j0 + 1, 0, self.spec.cols - 1)
        a = np.clip(fi - i0, 0, 1)
        b = np.clip(fj - j0, 0, 1)
        d = self.dist_o_m
        with np.errstate(invalid="ignore"):
            val = (
                (1 - a) * (1 - b) * d[i0, j0]
                + (1 - a) * b * d[i0, j1]
                + a * (1 - b) * d[i1, j0]
                + a * b * d[i1, j1]
            )
        val = np.where(np.isnan(val), np.inf, val)
        return np.where(inside, val, 0.0)

    def dist_o_point(self, north_m: float, east_m: float) -> float:
        """`dist_o_at` at one point, the same arithmetic in plain floats: numpy's cost per
        call (0.2 ms here) was paid at every setpoint by the guard and every sample by the
        signals."""
        sp, r = self.spec, self.spec.resolution_m
        fi = (float(north_m) - sp.origin_n_m) / r - 0.5
        fj = (float(east_m) - sp.origin_e_m) / r - 0.5
        if not (-0.5 <= fi <= sp.rows - 0.5 and -0.5 <= fj <= sp.cols - 0.5):
            return 0.0  # outside, or NaN
        i0 = min(max(math.floor(fi), 0), sp.rows - 1)
        j0 = min(max(math.floor(fj), 0), sp.cols - 1)
        i1, j1 = min(i0 + 1, sp.rows - 1), min(j0 + 1, sp.cols - 1)
        a, b = min(max(fi - i0, 0.0), 1.0), min(max(fj - j0, 0.0), 1.0)
        d = self.dist_o_m
        val = (
            (1 - a) * (1 - b) * float(d[i0, j0])
            + (1 - a) * b * float(d[i0, j1])
            + a * (1 - b) * float(d[i1, j0])
            + a * b * float(d[i1, j1])
        )
        return math.inf if math.isnan(val) else val


def obstacle_mask(
    probs: np.ndarray, known: np.ndarray, labels: tuple[str, ...], obstacle_labels: tuple[str, ...]
) -> np.ndarray:
    idx = [labels.index(lab) for lab in obstacle_labels if lab in labels]
    if not idx:
        return np.zeros(known.shape, bool)
    return (probs[:, :, idx].max(axis=2) > OBSTACLE_PROBABILITY) & known


def build_costmap(spec: GridSpec, probs: np.ndarray, known: np.ndarray, p: CostParams) -> CostMap:
    """The whole cost map from the semantic grid (a mode switch rebuilds with this)."""
    obstacle = obstacle_mask(probs, known, p.labels, p.obstacle_labels)
    dist = distance_to_obstacles(obstacle, spec.resolution_m)
    cost = np.float32(p.base_cost_per_m) + probs @ p.cost_vector
    cost[~known] = np.float32(p.unknown_cost_per_m)
    cost[dist < p.clearance_m] = np.float32(LETHAL)
    return CostMap(spec, cost.astype(np.float32), dist, obstacle, known.copy(), p)


def update_costmap(
    prev: CostMap, probs: np.ndarray, known: np.ndarray, window: Window
) -> tuple[CostMap, Window]:
    """Update `prev` after the semantic grid changed inside `window` (two phases, as nav2's
    layers: grow the window by the buffer, then write costs only inside it). Returns the new
    map and the window of cells whose cost may have changed."""
    if window.empty:
        return prev, window
    p, spec = prev.params, prev.spec
    sl = window.slices
    obstacle = prev.obstacle.copy()
    obstacle[sl] = obstacle_mask(probs[sl], known[sl], p.labels, p.obstacle_labels)
    changed = obstacle[sl] != prev.obstacle[sl]
    if changed.any():
        dist = distance_to_obstacles(obstacle, spec.resolution_m)
        reach = int(np.ceil(p.clearance_m / spec.resolution_m)) + 1
        dirty = window.grow(reach, spec.shape)
    else:
        dist, dirty = prev.dist_o_m, window
    cost = prev.cost.copy()
    dsl = dirty.slices
    c = np.float32(p.base_cost_per_m) + probs[dsl] @ p.cost_vector
    c[~known[dsl]] = np.float32(p.unknown_cost_per_m)
    c[dist[dsl] < p.clearance_m] = np.float32(LETHAL)
    cost[dsl] = c
    new_known = prev.known.copy()
    new_known[sl] = known[sl]
    return CostMap(spec, cost, dist, obstacle, new_known, p), dirty


def stop_sign_cells(
    probs: np.ndarray, known: np.ndarray, labels: tuple[str, ...], label: str = STOP_SIGN
) -> np.ndarray:
    """The cells (of any window of the grid) that read as a stop sign."""
    if label not in labels:
        return np.zeros(known.shape, bool)
    return np.asarray((probs[..., labels.index(label)] > 0.5) & known)


def stop_signs(
    probs: np.ndarray,
    known: np.ndarray,
    spec: GridSpec,
    labels: tuple[str, ...],
    label: str = STOP_SIGN,
    min_cells: int = 2,
) -> list[tuple[float, float]]:
    """Centres (north, east) of the connected components of the stop-sign label."""
    if label not in labels:
        return []
    mask = stop_sign_cells(probs, known, labels, label).astype(np.uint8)
    n, _, stats, centroids = cv2.connectedComponentsWithStats(mask, connectivity=8)
    out = []
    for k in range(1, n):
        if stats[k, cv2.CC_STAT_AREA] >= min_cells:
            cj, ci = centroids[k]  # (x = column, y = row)
            out.append(
                (
                    spec.origin_n_m + (ci + 0.5) * spec.resolution_m,
                    spec.origin_e_m + (cj + 0.5) * spec.resolution_m,
                )
            )
    return out
