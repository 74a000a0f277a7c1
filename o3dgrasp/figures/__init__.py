"""PNG figures for people who do not run the viewer: grids, heatmaps, grasps, Table-1 scatters.

Every function returns the PNG as bytes, which depend on the data only; the caller writes
them through :mod:`o3dgrasp._files`, so nothing is left half-written.  matplotlib is
imported only inside the functions that draw, so importing this package is instant; a
command calls :func:`require_matplotlib` before any work.

- :mod:`~o3dgrasp.figures.grasps`: the report of a grasp run (``grasp --report DIR``):
  :func:`report_pngs`, :func:`heatmaps_png`, :func:`grasps_png`.
- :mod:`~o3dgrasp.figures.lab`: the lab commands' figures: :func:`grid_png` (``grid``),
  :func:`scatter_png` (``evaluate``), :func:`fit_png` (``fit-weights``).
"""

from ._draw import require_matplotlib
from .grasps import grasps_png, heatmaps_png, is_report_file, report_pngs
from .lab import fit_png, grid_png, scatter_png

__all__ = [
    "fit_png",
    "grasps_png",
    "grid_png",
    "heatmaps_png",
    "is_report_file",
    "report_pngs",
    "require_matplotlib",
    "scatter_png",
]
