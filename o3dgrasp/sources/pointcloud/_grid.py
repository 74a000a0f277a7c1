"""The height field's grid: square cells in the scan's own plane, and the points in it.

The grid's axes *a*, *b* lie along the sides of the points' minimum-area rectangle (found
by :func:`o3dgrasp.sources.pointcloud.heightfield.heightfield_mesh`); the grid is centred on the
rectangle, so it is fixed to the part and moves with it.  Cell ``(i, j)`` spans
``a0 + [i, i + 1) * cell_mm`` along *a* and ``b0 + [j, j + 1) * cell_mm`` along *b*.

Everything here is in millimetres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Grid", "Points", "lay_grid"]

# Cells of an extent this fraction of a cell over a whole number are dropped.
_EXTENT_TOLERANCE = 0.25


@dataclass(frozen=True, slots=True)
class Grid:
    """Square cells over the scan's plane.

    Attributes
    ----------
    a0, b0 : float
        Where the first cell starts along *a* and *b*, mm.
    shape : (int, int)
        Cells along *a* and *b*, margins included.
    cell_mm : float
        Cell edge, mm.
    pad : int
        Cells of margin on every side of the points' rectangle.
    """

    a0: float
    b0: float
    shape: tuple[int, int]
    cell_mm: float
    pad: int

    def cells(self, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each point's cell; points beyond the grid's margin go to its outermost cells."""
        rows = np.floor((a - self.a0) / self.cell_mm).astype(np.int64)
        cols = np.floor((b - self.b0) / self.cell_mm).astype(np.int64)
        return np.clip(rows, 0, self.shape[0] - 1), np.clip(cols, 0, self.shape[1] - 1)

    def counts(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """The number of points in each cell, from the points' cells."""
        lin = rows * self.shape[1] + cols
        return np.bincount(lin, minlength=self.shape[0] * self.shape[1]).reshape(self.shape)

    def centres(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """(n, 2) positions (a, b) of the cells' centres, mm."""
        return np.stack(
            [self.a0 + (rows + 0.5) * self.cell_mm, self.b0 + (cols + 0.5) * self.cell_mm], axis=1
        )


@dataclass(frozen=True, slots=True)
class Points:
    """The scan's points in the grid's axes, mm.

    Attributes
    ----------
    a, b : (N,) float64
        Along the grid's axes.
    z : (N,) float64
        Along the height axis (towards the sensor).
    """

    a: np.ndarray
    b: np.ndarray
    z: np.ndarray


def lay_grid(a: np.ndarray, b: np.ndarray, cell_mm: float, *, pad: int) -> Grid:
    """Cells of *cell_mm* over the points' rectangle, centred on it (so the cells do not
    depend on the signs of the axes), with *pad* cells of margin on every side."""
    s = cell_mm
    shape, starts = [], []
    for coord in (a, b):
        lo, hi = float(coord.min()), float(coord.max())
        # A hair over whole cells is a tilt or rounding, not another cell: it would put
        # the part's edges (and its steps on whole millimetres) on cell centres.
        n = max(1, math.ceil((hi - lo) / s - _EXTENT_TOLERANCE))
        starts.append(0.5 * (lo + hi) - 0.5 * n * s - pad * s)
        shape.append(n + 2 * pad)
    return Grid(starts[0], starts[1], (shape[0], shape[1]), s, pad)
