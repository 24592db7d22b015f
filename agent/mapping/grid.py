"""A world-fixed grid in the NED frame: row i runs north, column j runs east."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GridSpec:
    origin_n_m: float  # north of cell (0, 0)'s corner
    origin_e_m: float
    resolution_m: float
    rows: int
    cols: int

    @staticmethod
    def square(
        size_m: float, resolution_m: float, origin_n_m: float, origin_e_m: float
    ) -> GridSpec:
        n = int(round(size_m / resolution_m))
        if n < 2 or resolution_m <= 0:
            raise ValueError(f"grid of {size_m} m at {resolution_m} m is too small")
        return GridSpec(origin_n_m, origin_e_m, resolution_m, n, n)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.cols)

    def cell_of(self, north_m: float, east_m: float) -> tuple[int, int]:
        return (
            int(np.floor((north_m - self.origin_n_m) / self.resolution_m)),
            int(np.floor((east_m - self.origin_e_m) / self.resolution_m)),
        )

    def inside(self, north_m: float, east_m: float) -> bool:
        i, j = self.cell_of(north_m, east_m)
        return 0 <= i < self.rows and 0 <= j < self.cols

    def centre(self, i: int, j: int) -> tuple[float, float]:
        r = self.resolution_m
        return (self.origin_n_m + (i + 0.5) * r, self.origin_e_m + (j + 0.5) * r)

    def cell_to_world(self) -> np.ndarray:
        """3x3 matrix: (col, row, 1) -> (north, east, 1) of the cell centre."""
        r = self.resolution_m
        return np.array(
            [
                [0.0, r, self.origin_n_m + 0.5 * r],
                [r, 0.0, self.origin_e_m + 0.5 * r],
                [0.0, 0.0, 1.0],
            ]
        )


@dataclass(frozen=True)
class Window:
    """Rows [i0, i1) and columns [j0, j1) of a grid: what an update touched."""

    i0: int
    i1: int
    j0: int
    j1: int

    @property
    def empty(self) -> bool:
        return self.i1 <= self.i0 or self.j1 <= self.j0

    @property
    def slices(self) -> tuple[slice, slice]:
        return (slice(self.i0, self.i1), slice(self.j0, self.j1))

    def grow(self, cells: int, shape: tuple[int, int]) -> Window:
        return Window(
            max(0, self.i0 - cells),
            min(shape[0], self.i1 + cells),
            max(0, self.j0 - cells),
            min(shape[1], self.j1 + cells),
        )

    @staticmethod
    def none() -> Window:
        return Window(0, 0, 0, 0)
