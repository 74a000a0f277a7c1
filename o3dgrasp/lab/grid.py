"""Measurement points on a regular grid over one view of the part (paper 5.1), and their CSV.

Takes a :class:`~o3dgrasp.projection.View`; the grid is regular in the view's pixel frame
(mm, pixel ``(row, col)`` centred at ``((col + 0.5) * px, (row + 0.5) * px)``) and the
points it gives back are in the object frame (the part file's axes), mm.  The CSV text is
in the part file's own units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .. import _checks

if TYPE_CHECKING:
    from ..projection import View

__all__ = ["GRID_COLUMNS", "GridPoints", "grid_csv", "grid_points", "part_extent_mm"]

#: The grid CSV's header (docs/lab.md).
GRID_COLUMNS = ("id", "x", "y", "z", "approach_x", "approach_y", "approach_z")


@dataclass(frozen=True, slots=True)
class GridPoints:
    """Measurement points on one view, in the order the rig should visit them.

    Attributes
    ----------
    view : str
        The view the grid lies on (``+z`` ...).
    spacing_mm : float
        Distance between neighbouring points, mm.
    index : (n, 2) int64
        Grid steps ``(i, j)`` along the view's image x and y axes.
    pixel_xy_mm : (n, 2) float64
        The points in the view's pixel frame, mm.
    points_mm : (n, 3) float64
        The surface points in the object frame (the part file's axes), mm.
    approach : (n, 3) float64
        Unit approach direction (minus the surface normal, into the part), object frame.
    skipped : int
        Grid points on material that were left out by ``exclude`` (e.g. collisions).
    """

    view: str
    spacing_mm: float
    index: np.ndarray
    pixel_xy_mm: np.ndarray
    points_mm: np.ndarray
    approach: np.ndarray
    skipped: int = 0

    def __len__(self) -> int:
        return len(self.index)


def _axis_points(lo_mm: float, hi_mm: float, spacing_mm: float) -> np.ndarray:
    """Grid coordinates centred on ``[lo, hi]``, at least half a spacing from either end."""
    length = hi_mm - lo_mm
    # A spacing that divides the extent exactly leaves half a spacing at each end, not a
    # point on the very edge (1e-5 absorbs the float32 round-off of mesh files).
    count = max(1, math.floor(length / spacing_mm + 1e-5))
    first = lo_mm + 0.5 * (length - (count - 1) * spacing_mm)
    return first + np.arange(count) * spacing_mm


def part_extent_mm(view: View, vertices_mm: np.ndarray) -> tuple[tuple[float, float], ...]:
    """The part's extent in *view*'s pixel frame: ``((x_min, x_max), (y_min, y_max))``, mm."""
    xy = view.object_to_pixel_xy(vertices_mm)
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    return (float(lo[0]), float(hi[0])), (float(lo[1]), float(hi[1]))


def grid_points(
    view: View,
    *,
    spacing_mm: float,
    extent_mm: tuple[tuple[float, float], tuple[float, float]] | None = None,
    exclude: np.ndarray | None = None,
) -> GridPoints:
    """Points of a regular grid over *view* where the gripper's anchor is on material.

    The grid is axis-aligned in the view's pixel frame, ``spacing_mm`` apart in both
    directions and centred on the part's extent, with as many points per direction as
    fit at least half a spacing inside it.  A point is on material when the pixel
    containing it is on the part (``view.mask``).  The points are ordered row by row,
    alternating direction (a short path for a linear-axis rig).

    Parameters
    ----------
    view : o3dgrasp.projection.View
    spacing_mm : float
        Grid spacing, mm, > 0.
    extent_mm : ((x_min, x_max), (y_min, y_max)), optional
        The part's extent in the view's pixel frame (:func:`part_extent_mm`); default the
        pixel grid's, which may be up to a pixel larger.
    exclude : (H, W) bool, optional
        Pixels to leave out although on material (e.g. where the pad would collide).

    Returns
    -------
    GridPoints
    """
    px = view.pixel_size_mm
    spacing_mm = _checks.positive("spacing_mm", spacing_mm)
    h, w = view.shape
    (x_lo, x_hi), (y_lo, y_hi) = extent_mm or ((0.0, w * px), (0.0, h * px))
    xs = _axis_points(x_lo, x_hi, spacing_mm)
    ys = _axis_points(y_lo, y_hi, spacing_mm)
    j, i = np.mgrid[0 : len(ys), 0 : len(xs)]
    # Serpentine order: even grid rows left to right, odd rows right to left.
    i = np.where(j % 2 == 1, len(xs) - 1 - i, i)
    i, j = i.ravel(), j.ravel()
    x, y = xs[i], ys[j]
    cols = np.floor(x / px).astype(np.int64)
    rows = np.floor(y / px).astype(np.int64)
    inside = (cols >= 0) & (cols < w) & (rows >= 0) & (rows < h)
    cols, rows = np.clip(cols, 0, w - 1), np.clip(rows, 0, h - 1)
    on = inside & view.mask[rows, cols]
    keep = on.copy()
    if exclude is not None:
        exclude = _checks.array_2d("`exclude`", np.asarray(exclude, dtype=bool), shape=view.shape)
        keep &= ~exclude[rows, cols]
    rows, cols, x, y = rows[keep], cols[keep], x[keep], y[keep]
    local = np.stack([x, y, view.height_mm[rows, cols].astype(np.float64)], axis=1)
    r, t = view.object_from_pixel[:3, :3], view.object_from_pixel[:3, 3]
    approach = -view.normals[rows, cols].astype(np.float64)
    approach /= np.linalg.norm(approach, axis=1, keepdims=True)
    return GridPoints(
        view=view.name,
        spacing_mm=spacing_mm,
        index=np.stack([i[keep], j[keep]], axis=1),
        pixel_xy_mm=np.stack([x, y], axis=1),
        points_mm=local @ r.T + t,
        approach=approach,
        skipped=int(np.count_nonzero(on & ~keep)),
    )


def _number_text(values: np.ndarray, decimals: int) -> list[str]:
    # Rounded, so the float32 noise of mesh files never shows; + 0.0 turns -0 into 0.
    return [f"{v:.12g}" for v in (np.round(np.asarray(values, dtype=np.float64), decimals) + 0.0)]


def grid_csv(grid: GridPoints, *, mm_per_unit: float = 1.0) -> str:
    """The grid as CSV text for the rig: ``id,x,y,z,approach_x,approach_y,approach_z``.

    Positions are in the part file's units (``mm_per_unit`` mm each), rounded to 0.1 µm;
    the approach is a unit vector rounded to 1e-6; both in the part file's frame.
    """
    mm_per_unit = _checks.positive("mm_per_unit", mm_per_unit)
    decimals = 4 + max(0, round(math.log10(mm_per_unit)))
    columns = [_number_text(grid.points_mm[:, k] / mm_per_unit, decimals) for k in range(3)]
    columns += [_number_text(grid.approach[:, k], 6) for k in range(3)]
    lines = [",".join(GRID_COLUMNS)]
    for n, row in enumerate(zip(*columns, strict=True), start=1):
        lines.append(",".join([str(n), *row]))
    return "\n".join(lines) + "\n"
