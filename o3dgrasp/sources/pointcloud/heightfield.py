"""A one-sided scan's points -> a height-field triangle mesh the ray caster can project.

The points are binned into a square grid in the scan's own plane (normal to its dominant
surface normal, the *height axis*, which points towards the sensor), with the grid's
axes along the sides of the points' minimum-area rectangle and centred on it, so the
grid is fixed to the part and moves with it (:mod:`o3dgrasp.sources.pointcloud._grid`).  Each cell
on the part becomes one quad (two triangles); nothing is built over the other cells, so
the part's holes stay open.

* Outline: where the point density, smoothed with a Gaussian of 1.5 point spacings,
  reaches half the density inside the part.  That is where a straight edge lies, so the
  outline has no bias; sampling dropouts narrower than two spacings are filled, stray
  pieces smaller than 1 % of the part dropped.
* Levels, heights and slopes: each cell's level, its surface and the plane through its
  points (:mod:`o3dgrasp.sources.pointcloud._levels`).
* Quads: each cell's quad lies in its plane, so a ray through the pixel centre gets the
  same height and normal whichever of its two triangles it hits.  Across a step a
  vertical wall joins the two cells' edges.  The sensor never saw the walls; they keep
  the surface in one piece and give the area-weighted centre of gravity the weight of
  the part's bends.

Everything here is in millimetres, in the frame of the input points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._grid import Grid, Points, lay_grid
from ._levels import Surfaces, fit_surfaces

__all__ = ["HeightField", "heightfield_mesh"]

# Standard deviation of the Gaussian the point density is smoothed with, in point
# spacings: wide enough that a sampling gap inside the part rarely drops below half the
# density, narrow enough to keep holes a few spacings wide.
_DENSITY_SPACINGS = 1.5
# Enclosed gaps narrower than this many spacings are sampling dropouts, not holes.
_PINHOLE_SPACINGS = 2.0
# A point with no other this many spacings around it is isolated.
_ISOLATION_SPACINGS = 1.5
# Pieces smaller than this fraction of the largest are stray points, not part.
_MIN_PIECE_FRACTION = 0.01


@dataclass(frozen=True, slots=True)
class HeightField:
    """The mesh and what it took to build it.

    Attributes
    ----------
    vertices_mm : (N, 3) float64
        Input frame, mm.
    triangles : (M, 3) int64
    cells : int
        Grid cells on the part (each two triangles).
    filled_cells : int
        Of those, cells without a point of their own (sampling gaps).
    dropped_points : int
        Points away from the part (stray pieces).
    step_mm : float
        Height difference above which neighbouring cells are a step, not one surface.
    noise_mm : float
        Robust estimate of the cell medians' noise before smoothing.
    """

    vertices_mm: np.ndarray
    triangles: np.ndarray
    cells: int
    filled_cells: int
    dropped_points: int
    step_mm: float
    noise_mm: float


def heightfield_mesh(
    points_mm: np.ndarray, height_axis: np.ndarray, *, cell_mm: float, spacing_mm: float
) -> HeightField:
    """Triangulate a one-sided scan as a height field over its own plane.

    Parameters
    ----------
    points_mm : (N, 3) float
        The scan's points (outliers removed), mm.
    height_axis : (3,) float
        Unit normal of the scan's plane, pointing towards the sensor.
    cell_mm : float
        Grid cell edge, normally the projection pixel size.
    spacing_mm : float
        Typical distance between neighbouring points (sets the density smoothing, the
        dropout filling and the height smoothing).

    Returns
    -------
    HeightField
    """
    from ...frames import min_area_rectangle_axis

    p = np.asarray(points_mm, dtype=np.float64)
    h = np.asarray(height_axis, dtype=np.float64)
    h = h / np.linalg.norm(h)
    s = float(cell_mm)
    d = float(spacing_mm)
    blur_cells = _DENSITY_SPACINGS * d / s
    pad = max(2, math.ceil(3.0 * blur_cells))
    pinhole_cells = math.pi * (0.5 * _PINHOLE_SPACINGS * d / s) ** 2

    # Pass 1 finds the part (its pieces, without stray points); pass 2 lays the grid on
    # the rectangle of the points inside the part, so a stray point beside an edge can
    # never move the grid, while every point near the part still counts for the density.
    u = min_area_rectangle_axis(p, h)
    v = np.cross(h, u)
    a, b = p @ u, p @ v
    grid = lay_grid(a, b, s, pad=pad)
    rows, cols = grid.cells(a, b)
    count = grid.counts(rows, cols)
    part = _occupancy(count, blur_cells, pinhole_cells)
    # Inside the outline: on the part, where the density at the point itself (not just at
    # its cell's centre) reaches half the part's.
    density, level = _density(count, blur_cells)
    at = ((a - grid.a0) / s - 0.5, (b - grid.b0) / s - 0.5)
    core = part[rows, cols] & (_bilinear(density, *at) >= 0.5 * level)
    near = _dilate(part, pad)[rows, cols]
    dropped = int(np.count_nonzero(~near))

    outline = np.flatnonzero(core)[_outline_points(p[core], h, d)]
    u = min_area_rectangle_axis(p[outline], h)
    v = np.cross(h, u)
    grid = lay_grid(p[outline] @ u, p[outline] @ v, s, pad=pad)
    p = p[near]
    points = Points(p @ u, p @ v, p @ h)
    count = grid.counts(*grid.cells(points.a, points.b))
    rectangle = np.zeros(grid.shape, bool)
    rectangle[pad:-pad, pad:-pad] = True
    occupied = _occupancy(count, blur_cells, pinhole_cells, inside=rectangle)
    surfaces = fit_surfaces(points, grid, occupied=occupied, spacing_mm=d)
    vertices_abz, triangles = _mesh(surfaces, grid)
    vertices = vertices_abz[:, :1] * u + vertices_abz[:, 1:2] * v + vertices_abz[:, 2:3] * h
    return HeightField(
        vertices,
        triangles,
        int(occupied.sum()),
        int(surfaces.filled.sum()),
        dropped,
        surfaces.step_mm,
        surfaces.noise_mm,
    )


def _outline_points(p: np.ndarray, h: np.ndarray, spacing: float) -> np.ndarray:
    """The points that may define the part's extent: a convex hull peeled of stray points.

    The grid (and with it the pixel frame and the grasp grid) is laid on the extent, so
    a single stray point beside an edge would move it.  (The points passed in are already
    inside the outline's density, which keeps out most stray points.)  Hull vertices that
    are isolated (no other point within 1.5 spacings) or off the surface around them
    (further than four robust noise deviations from their neighbours' median height) are
    peeled off until the hull holds none.  Returns the indices of the hull's points.
    """
    from scipy.spatial import ConvexHull, QhullError, cKDTree

    helper = np.eye(3)[int(np.argmin(np.abs(h)))]
    e1 = np.cross(helper, h)
    e1 /= np.linalg.norm(e1)
    xy = np.stack([p @ e1, p @ np.cross(h, e1)], axis=1)
    z = p @ h
    tree = cKDTree(xy)
    radius = _ISOLATION_SPACINGS * spacing
    # The points' own noise about their neighbourhood (a fixed subset, so it moves with them).
    sample = np.arange(0, len(p), max(1, len(p) // 2048))
    around = tree.query_ball_point(xy[sample], radius)
    residual = [
        z[i] - np.median(z[nb]) for i, nb in zip(sample, around, strict=True) if len(nb) > 2
    ]
    noise = 1.4826 * float(np.median(np.abs(residual))) if residual else 0.0
    keep = np.ones(len(p), bool)
    while True:
        alive = np.flatnonzero(keep)
        if len(alive) < 3:
            return alive
        try:
            hull = alive[ConvexHull(xy[alive]).vertices]
        except QhullError:  # collinear leftovers: nothing left to peel
            return alive
        stray = []
        for i, nb in zip(hull, tree.query_ball_point(xy[hull], radius), strict=True):
            nb = [j for j in nb if j != i and keep[j]]
            if len(nb) < 1 or abs(z[i] - np.median(z[nb])) > 4.0 * noise + 1e-9:
                stray.append(i)
        if not stray:
            return hull
        keep[stray] = False


def _dilate(mask: np.ndarray, radius: int) -> np.ndarray:
    import cv2

    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))
    grown = cv2.dilate(mask.astype(np.uint8), kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return grown > 0


def _density(count: np.ndarray, blur_cells: float) -> tuple[np.ndarray, float]:
    """Point count blurred with a Gaussian, and the part's own level of it (0 if none)."""
    import cv2

    density = cv2.GaussianBlur(
        count.astype(np.float64), (0, 0), blur_cells, borderType=cv2.BORDER_CONSTANT
    )
    peak = float(density.max())
    some = density[density > 1e-3 * peak]
    if peak <= 0 or not len(some):
        return density, 0.0
    # The median over the cells that are mostly on the part.
    first = float(np.median(some))
    return density, float(np.median(some[some >= 0.5 * first]))


def _bilinear(image: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """*image* at fractional (row, col) positions (cell centres at integers), 0 outside."""
    from scipy.ndimage import map_coordinates

    return map_coordinates(image, [rows, cols], order=1, mode="constant", cval=0.0)


def _occupancy(
    count: np.ndarray, blur_cells: float, pinhole_cells: float, *, inside: np.ndarray | None = None
) -> np.ndarray:
    """Cells on the part: where the smoothed point density is at least half the part's.

    The density is the point count blurred with a Gaussian of *blur_cells*.  A straight
    edge lies where it falls to half the density inside the part, whatever the
    sampling, so the outline comes out without bias (a morphological closing pulls it
    inwards wherever the random sampling leaves a gap along an edge); a stray point
    beside an edge stays far below the threshold.  Enclosed gaps smaller than
    *pinhole_cells* are sampling dropouts and are filled; larger holes stay open.
    Pieces much smaller than the largest are dropped.  *inside* limits the part to the
    points' rectangle.
    """
    import cv2

    density, level = _density(count, blur_cells)
    if level <= 0:
        return np.zeros(count.shape, bool)
    occupied = density >= 0.5 * level
    if inside is not None:
        occupied &= inside
    _, labels, stats, _ = cv2.connectedComponentsWithStats((~occupied).astype(np.uint8), 4)
    rows, cols = occupied.shape
    x, y, w, hgt, area = (stats[:, k] for k in range(5))
    enclosed = (x > 0) & (y > 0) & (x + w < cols) & (y + hgt < rows)
    pinhole = enclosed & (area < pinhole_cells)
    pinhole[0] = False
    occupied |= pinhole[labels] & ~occupied
    return _kept_pieces(occupied)


def _kept_pieces(occupied: np.ndarray) -> np.ndarray:
    import cv2

    n, labels, stats, _ = cv2.connectedComponentsWithStats(occupied.astype(np.uint8), 8)
    if n <= 1:
        return occupied.copy()
    areas = stats[1:, cv2.CC_STAT_AREA]
    keep = np.concatenate([[False], areas >= _MIN_PIECE_FRACTION * areas.max()])
    return keep[labels]


def _mesh(surfaces: Surfaces, grid: Grid) -> tuple[np.ndarray, np.ndarray]:
    """One planar quad per cell on the part, and walls at steps.

    Each quad lies in its cell's fitted plane (:func:`o3dgrasp.sources.pointcloud._levels.fit_surfaces`),
    so both triangles share one normal: a ray through the pixel centre, which lies on the
    quad's diagonal, gets the same height and normal whichever triangle it hits.  Cells of
    one surface meet along their edges up to the curvature (hundredths of a millimetre,
    invisible from the sensor's side); across a step a vertical wall joins the two cells'
    edges.

    Returns vertices as (a, b, height) and triangles.
    """
    height, slope_a, slope_b = surfaces.height, surfaces.slope_a, surfaces.slope_b
    labels = surfaces.labels
    s = grid.cell_mm
    kept = np.isfinite(height)
    ci, cj = np.nonzero(kept)
    hc, ga, gb = height[ci, cj], slope_a[ci, cj], slope_b[ci, cj]
    corners = ((0, 0), (1, 0), (1, 1), (0, 1))  # counter-clockwise seen from the sensor
    vertices = np.empty((len(ci), 4, 3))
    for k, (di, dj) in enumerate(corners):
        vertices[:, k, 0] = grid.a0 + (ci + di) * s
        vertices[:, k, 1] = grid.b0 + (cj + dj) * s
        vertices[:, k, 2] = hc + ga * (di - 0.5) + gb * (dj - 0.5)
    vid = np.arange(4 * len(ci)).reshape(-1, 4)
    tris = [vid[:, [0, 1, 2]], vid[:, [0, 2, 3]]]

    index = np.full(height.shape, -1, dtype=np.int64)
    index[ci, cj] = np.arange(len(ci))
    for axis, (near, far) in enumerate((((1, 2), (0, 3)), ((3, 2), (0, 1)))):
        # The neighbour along a (axis 0) shares this cell's corners 10, 11 as its 00, 01;
        # along b (axis 1) this cell's 01, 11 as its 00, 10.
        ni, nj = (ci + 1, cj) if axis == 0 else (ci, cj + 1)
        inside = (ni < height.shape[0]) & (nj < height.shape[1])
        pair = np.zeros(len(ci), bool)
        pair[inside] = kept[ni[inside], nj[inside]]
        ni, nj = ni[pair], nj[pair]
        wall = labels[ni, nj] != labels[ci[pair], cj[pair]]
        a_row = np.flatnonzero(pair)[wall]
        b_row = index[ni[wall], nj[wall]]
        c1, c2 = vid[a_row, near[0]], vid[a_row, near[1]]
        n1, n2 = vid[b_row, far[0]], vid[b_row, far[1]]
        tris += [np.stack([c1, c2, n2], axis=1), np.stack([c1, n2, n1], axis=1)]
    return vertices.reshape(-1, 3), np.concatenate(tris).astype(np.int64)
