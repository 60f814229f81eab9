"""The local grid's geometry: cells <-> metres in the vehicle frame.

Vehicle frame (REP-103): x forward, y left, origin at the front axle centre. Row ``r`` spans
x in [x_min + r*res, x_min + (r+1)*res); column ``c`` spans y in (y_max - (c+1)*res, y_max - c*res].
Row 0 is nearest the vehicle, column 0 is the leftmost, so an image drawn with row 0 at the bottom
shows the scene as the driver sees it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from augv.core.config import GridConfig


@dataclass(frozen=True)
class Grid:
    rows: int
    cols: int
    resolution_m: float
    x_min_m: float
    y_max_m: float

    @classmethod
    def from_config(cls, cfg: GridConfig) -> Grid:
        return cls(cfg.rows, cfg.cols, cfg.resolution_m, cfg.x_min_m, cfg.y_max_m)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.cols)

    @property
    def x_max_m(self) -> float:
        return self.x_min_m + self.rows * self.resolution_m

    @property
    def y_min_m(self) -> float:
        return self.y_max_m - self.cols * self.resolution_m

    def cell_centre(self, row: int, col: int) -> tuple[float, float]:
        """(x, y) in metres of a cell's centre."""
        res = self.resolution_m
        return (self.x_min_m + (row + 0.5) * res, self.y_max_m - (col + 0.5) * res)

    def cells_to_metres(self, cells: np.ndarray) -> np.ndarray:
        """(N, 2) integer (row, col) -> (N, 2) float (x, y) of the cell centres."""
        cells = np.asarray(cells, dtype=np.float64).reshape(-1, 2)
        res = self.resolution_m
        out = np.empty_like(cells)
        out[:, 0] = self.x_min_m + (cells[:, 0] + 0.5) * res
        out[:, 1] = self.y_max_m - (cells[:, 1] + 0.5) * res
        return out

    def cell_of(self, x_m: float, y_m: float) -> tuple[int, int] | None:
        """The cell containing point (x, y), or None when it lies outside the grid."""
        if not (math.isfinite(x_m) and math.isfinite(y_m)):
            return None
        r = math.floor((x_m - self.x_min_m) / self.resolution_m)
        c = math.floor((self.y_max_m - y_m) / self.resolution_m)
        if 0 <= r < self.rows and 0 <= c < self.cols:
            return (r, c)
        return None

    def cell_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Two (rows, cols) arrays: x and y of every cell centre."""
        res = self.resolution_m
        xs = self.x_min_m + (np.arange(self.rows) + 0.5) * res
        ys = self.y_max_m - (np.arange(self.cols) + 0.5) * res
        return np.meshgrid(xs, ys, indexing="ij")
