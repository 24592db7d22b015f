"""What the agent believes, as the map view the signals read: the active cost map's distance
field, the semantic grid's label probabilities, the stop signs found in it."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .costmap import CostMap, stop_signs
from .semantic import SemanticGrid


class BeliefView:
    def __init__(self, costmap: CostMap, grid: SemanticGrid) -> None:
        self.costmap = costmap
        self.grid = grid
        self._stops = stop_signs(grid.probs, grid.known, grid.spec, grid.labels)

    def dist_o_m(self, north_m: float, east_m: float) -> float:
        return float(self.costmap.dist_o_at(np.array([north_m]), np.array([east_m]))[0])

    def label_probability(self, label: str, north_m: float, east_m: float) -> float:
        if label not in self.grid.labels:
            return 0.0
        return float(self.grid.probs_at(north_m, east_m)[self.grid.index(label)])

    def seen(self, north_m: float, east_m: float) -> bool:
        """Whether the camera has seen the cell (its label probabilities are evidence)."""
        i, j = self.grid.spec.cell_of(north_m, east_m)
        inside = 0 <= i < self.grid.spec.rows and 0 <= j < self.grid.spec.cols
        return bool(inside and self.grid.weight[i, j] > 0)

    @property
    def stop_signs(self) -> Sequence[tuple[float, float]]:
        return self._stops
