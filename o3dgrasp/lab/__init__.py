"""Lab tooling: measurement grids, pressure files, heatmap sampling, Table-1 statistics.

The rig workflow of paper 5.1-5.2: :func:`grid_points` places measurement points on a
regular grid over one view of the part; the rig sets the gripper down on each and records
the vacuum pressure a few times; :func:`read_measurements` reads that file back;
:func:`evaluate` samples a heatmap at the measured points and correlates it with the
mean pressure (paper Table 1); :func:`fit_weights` fits the weights of H_c to it.

Frames and units:

* points in files (grid CSV, measurement CSV) are in the **part file's own frame and
  units** (``x, y, z``), the frame the grasps JSON uses;
* inside, everything is in mm: object-frame points ``points_mm`` and view pixel-frame
  coordinates ``pixel_xy_mm``, where pixel ``(row, col)`` has its centre at
  ``((col + 0.5) * px, (row + 0.5) * px)`` (see :mod:`o3dgrasp.projection`).  Object
  points map into a view with :meth:`~o3dgrasp.projection.View.object_to_pixel_xy`.

Modules: :mod:`.grid` (the grid and its CSV), :mod:`.measurements` (the CSV reader),
:mod:`.sampling` (points into a view, bilinear sampling), :mod:`.evaluate` (statistics and
Table 1), :mod:`.tables` (Table 1 as text, Markdown, CSV, JSON), :mod:`.fitting` (weights
of H_c).  Figures of these results are drawn by :mod:`o3dgrasp.figures`.

Examples
--------
>>> from o3dgrasp import lab
>>> m = lab.read_measurements("samples/measurements/hex_plate_pad_small.csv")
>>> e = lab.evaluate(result, m, view="+z", heatmap="H_o")      # doctest: +SKIP
>>> print(lab.format_table([e.row()], "md"))                    # doctest: +SKIP
"""

from __future__ import annotations

from .evaluate import (
    HEATMAPS,
    TABLE_SCALE,
    Correlation,
    Evaluation,
    HeatmapChoice,
    correlate,
    evaluate,
    find_gripper,
    find_view,
)
from .fitting import FITTABLE, FitSet, WeightFit, correlations, fit_set, fit_weights
from .grid import GRID_COLUMNS, GridPoints, grid_csv, grid_points, part_extent_mm
from .measurements import Measurements, read_measurements
from .sampling import bilinear, locate
from .tables import CSV_COLUMNS, TABLE_FORMATS, average_row, format_table

__all__ = [
    "CSV_COLUMNS",
    "FITTABLE",
    "GRID_COLUMNS",
    "HEATMAPS",
    "TABLE_FORMATS",
    "TABLE_SCALE",
    "Correlation",
    "Evaluation",
    "FitSet",
    "GridPoints",
    "HeatmapChoice",
    "Measurements",
    "WeightFit",
    "average_row",
    "bilinear",
    "correlate",
    "correlations",
    "evaluate",
    "find_gripper",
    "find_view",
    "fit_set",
    "fit_weights",
    "format_table",
    "grid_csv",
    "grid_points",
    "locate",
    "part_extent_mm",
    "read_measurements",
]
