"""A one-sided scan's points -> a height-field triangle mesh the ray caster can project.

The points are binned into a square grid in the scan's own plane (normal to its dominant
surface normal, the *height axis*, which points towards the sensor), with the grid's
axes along the sides of the points' minimum-area rectangle and centred on it, so the
grid is fixed to the part and moves with it.  Each cell on the part becomes one quad
(two triangles); nothing is built over the other cells, so the part's holes stay open.

* Outline: where the point density, smoothed with a Gaussian of 1.5 point spacings,
  reaches half the density inside the part.  That is where a straight edge lies, so the
  outline has no bias; sampling dropouts narrower than two spacings are filled, stray
  pieces smaller than 1 % of the part dropped.
* Levels: the median of each cell's points.  Surfaces are the cells joined without a
  step (neighbouring medians closer than the step threshold); cells without points
  take the level of the points nearest to them, and one-cell notches in a step are
  straightened, so ribs and flanges keep sharp, straight edges.  A cell beside a step
  takes the upper level when the step, placed from the points around the cell, leaves
  two of its quarter points on it: as the projection decides a CAD pixel.
* Heights and slopes: a least-squares plane through the points of each cell's own
  surface in a window around it, sized to keep the noise tilt of a quad (a grasp's
  approach) near half a degree.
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

__all__ = ["HeightField", "heightfield_mesh"]

# Standard deviation of the Gaussian the point density is smoothed with, in point
# spacings: wide enough that a sampling gap inside the part rarely drops below half the
# density, narrow enough to keep holes a few spacings wide.
_DENSITY_SPACINGS = 1.5
# Enclosed gaps narrower than this many spacings are sampling dropouts, not holes.
_PINHOLE_SPACINGS = 2.0
# The plane-fit window is sized so that noise tilts a cell's quad by about this much...
_TILT_DEG = 0.5
# ... but never wider than this (a wider window flattens real curvature).
_MAX_WINDOW_MM = 25.0
# Prior spread of a surface's slope about the scan's plane, for the plane fit.
_PRIOR_SLOPE_DEG = 1.0
# Cells of an extent this fraction of a cell over a whole number are dropped.
_EXTENT_TOLERANCE = 0.25
# A point with no other this many spacings around it is isolated.
_ISOLATION_SPACINGS = 1.5
# Pieces smaller than this fraction of the largest are stray points, not part.
_MIN_PIECE_FRACTION = 0.01
# A cell without points takes the median height of this many nearest points (odd).
_GAP_NEIGHBOURS = 7
# Surfaces (cells joined without a step) smaller than this are spikes of stray points.
_MIN_SURFACE_CELLS = 9
# A step beside a cell is placed from this many points nearest the cell's centre...
_STEP_NEIGHBOURS = 32
# ... along the best of the directions this many degrees apart, this many cells at a time.
_STEP_ANGLE_DEG = 2.0
_STEP_CHUNK = 512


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


@dataclass(frozen=True, slots=True)
class _Grid:
    a0: float
    b0: float
    shape: tuple[int, int]
    cell_mm: float
    pad: int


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
    from ..frames import _min_area_rectangle_axis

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
    u = _min_area_rectangle_axis(p, h)
    v = np.cross(h, u)
    a, b = p @ u, p @ v
    grid = _grid(a, b, s, pad)
    rows, cols = _cells(a, b, grid)
    count = _counts(rows, cols, grid)
    part = _occupancy(count, blur_cells, pinhole_cells)
    # Inside the outline: on the part, where the density at the point itself (not just at
    # its cell's centre) reaches half the part's.
    density, level = _density(count, blur_cells)
    at = ((a - grid.a0) / s - 0.5, (b - grid.b0) / s - 0.5)
    core = part[rows, cols] & (_bilinear(density, *at) >= 0.5 * level)
    near = _dilate(part, pad)[rows, cols]
    dropped = int(np.count_nonzero(~near))

    outline = np.flatnonzero(core)[_outline_points(p[core], h, d)]
    u = _min_area_rectangle_axis(p[outline], h)
    v = np.cross(h, u)
    grid = _grid(p[outline] @ u, p[outline] @ v, s, pad)
    p = p[near]
    a, b, z = p @ u, p @ v, p @ h
    rows, cols = _cells(a, b, grid)
    lin = rows * grid.shape[1] + cols
    count = _counts(rows, cols, grid)
    median = _cell_medians(lin, z, count)
    rectangle = np.zeros(grid.shape, bool)
    rectangle[pad:-pad, pad:-pad] = True
    occupied = _occupancy(count, blur_cells, pinhole_cells, inside=rectangle)

    noise = _median_noise(median)
    step = 4.0 * math.sqrt(2.0) * noise + s
    filled = occupied & (count == 0)
    median = np.where(occupied, _fill_gaps(median, filled, a, b, z, grid), np.nan)
    labels = _surfaces(median, step)
    median, labels = _drop_specks(median, labels, step, pad)
    median, labels = _straighten_steps(median, labels, step)
    median, labels = _place_steps(median, labels, a, b, z, grid, step)
    median, labels = _straighten_steps(median, labels, step)
    # A cell across a step holds points of both levels: only those of its (final) level
    # count towards heights, so the level below never drags the one above down.
    level = np.abs(z - median.reshape(-1)[lin]) < step
    inliers = np.bincount(lin[level], minlength=count.size).reshape(grid.shape)
    total = np.bincount(lin[level], z[level], minlength=count.size).reshape(grid.shape)
    # Fit planes over a window wide enough that the noise tilts them (a quad's normal is
    # a grasp's approach) by about _TILT_DEG: a plane fitted to the N = (L / d)**2 points
    # of an L x L window with noise sigma has a slope error of sigma * sqrt(12 / N) / L.
    point_noise = noise * math.sqrt(max(float(np.median(count[count > 0])), 1.0))
    tilt = math.tan(math.radians(_TILT_DEG))
    side_mm = math.sqrt(point_noise * d * math.sqrt(12.0) / tilt)
    side = 2 * round(min(max(side_mm, 3.0 * s), _MAX_WINDOW_MM) / s / 2.0) + 1
    # Slopes are a priori within a few degrees of the scan's plane (it is the plane of
    # most normals): a Gaussian prior of _PRIOR_SLOPE_DEG is a ridge of noise² / prior².
    ridge = (point_noise / (s * math.tan(math.radians(_PRIOR_SLOPE_DEG)))) ** 2
    height, slope_a, slope_b = _plane_fit(inliers, total, labels, max(side, 3), ridge)
    height = np.where(np.isfinite(height), height, median)
    vertices_abz, triangles = _mesh(height, slope_a, slope_b, labels, grid)
    vertices = vertices_abz[:, :1] * u + vertices_abz[:, 1:2] * v + vertices_abz[:, 2:3] * h
    return HeightField(
        vertices, triangles, int(occupied.sum()), int(filled.sum()), dropped, step, noise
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


def _grid(a: np.ndarray, b: np.ndarray, s: float, pad: int) -> _Grid:
    """Cells of *s* over the points' rectangle, centred on it (so the cells do not depend
    on the signs of the axes), with *pad* cells of margin on every side."""
    shape, starts = [], []
    for coord in (a, b):
        lo, hi = float(coord.min()), float(coord.max())
        # A hair over whole cells is a tilt or rounding, not another cell: it would put
        # the part's edges (and its steps on whole millimetres) on cell centres.
        n = max(1, math.ceil((hi - lo) / s - _EXTENT_TOLERANCE))
        starts.append(0.5 * (lo + hi) - 0.5 * n * s - pad * s)
        shape.append(n + 2 * pad)
    return _Grid(starts[0], starts[1], (shape[0], shape[1]), s, pad)


def _cells(a: np.ndarray, b: np.ndarray, grid: _Grid) -> tuple[np.ndarray, np.ndarray]:
    """Each point's cell; points beyond the grid's margin go to its outermost cells."""
    rows = np.floor((a - grid.a0) / grid.cell_mm).astype(np.int64)
    cols = np.floor((b - grid.b0) / grid.cell_mm).astype(np.int64)
    return np.clip(rows, 0, grid.shape[0] - 1), np.clip(cols, 0, grid.shape[1] - 1)


def _counts(rows: np.ndarray, cols: np.ndarray, grid: _Grid) -> np.ndarray:
    lin = rows * grid.shape[1] + cols
    return np.bincount(lin, minlength=grid.shape[0] * grid.shape[1]).reshape(grid.shape)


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


def _cell_medians(lin: np.ndarray, z: np.ndarray, count: np.ndarray) -> np.ndarray:
    order = np.lexsort((z, lin))
    zs = z[order]
    flat = count.reshape(-1)
    starts = np.cumsum(flat) - flat
    has = flat > 0
    # The lower median: always one point's height, never the mean of two levels.
    median = np.full(flat.shape, np.nan)
    median[has] = zs[(starts + (flat - 1) // 2)[has]]
    return median.reshape(count.shape)


def _median_noise(median: np.ndarray) -> float:
    """Robust noise of the cell medians from differences between neighbouring cells."""
    diffs = [np.diff(median, axis=0).reshape(-1), np.diff(median, axis=1).reshape(-1)]
    d = np.abs(np.concatenate(diffs))
    d = d[np.isfinite(d)]
    return float(1.4826 * np.median(d) / math.sqrt(2.0)) if len(d) else 0.0


def _fill_gaps(
    median: np.ndarray,
    gaps: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    z: np.ndarray,
    grid: _Grid,
) -> np.ndarray:
    """Cells on the part without a point of their own take the median height of the
    seven points nearest to their centre, then the median of their 3 x 3 cells.

    Medians of actual heights: at a step the level with more points near the cell wins,
    so a gap on a narrow surface (a rib's top, a flange's) joins that surface rather
    than the wider one beside it, and no height between the two levels appears.
    """
    from scipy.spatial import cKDTree

    out = median.copy()
    rows, cols = np.nonzero(gaps)
    if not len(rows):
        return out
    centres = np.stack(
        [grid.a0 + (rows + 0.5) * grid.cell_mm, grid.b0 + (cols + 0.5) * grid.cell_mm], axis=1
    )
    k = min(_GAP_NEIGHBOURS, len(z))
    _, nearest = cKDTree(np.stack([a, b], axis=1)).query(centres, k=k)
    heights = np.sort(z[nearest.reshape(len(rows), k)], axis=1)
    out[rows, cols] = heights[:, (k - 1) // 2]
    # A sampling void beside a step can still tip the nearest points to the far level:
    # then the cell's neighbours outvote it (the median of its 3 x 3 cells on the part).
    padded = np.pad(out, 1, constant_values=np.nan)
    around = np.lib.stride_tricks.sliding_window_view(padded, (3, 3))[rows, cols]
    around = np.sort(around.reshape(len(rows), 9), axis=1)  # NaN last
    have = np.isfinite(around).sum(axis=1)
    index = np.arange(len(rows))
    low = around[index, (have - 1) // 2]
    high = around[index, have // 2]
    own = out[rows, cols]
    out[rows, cols] = np.where(np.abs(high - own) < np.abs(low - own), high, low)
    return out


def _fill_medians(median: np.ndarray, filled: np.ndarray, radius: int) -> np.ndarray:
    """Cells without points take the median of their nearest neighbours' medians.

    The window grows from 3 x 3 until it holds a median, so a gap in a narrow surface
    (a flange's edge, a rib's top) is filled from that surface, not from the wider one
    beside it.  Cells with no median within *radius* stay NaN.
    """
    out = median.copy()
    todo = filled.copy()
    for r in range(1, radius + 1):
        if not todo.any():
            break
        k = 2 * r + 1
        padded = np.pad(median, r, constant_values=np.nan)
        windows = np.lib.stride_tricks.sliding_window_view(padded, (k, k))
        rows, cols = np.nonzero(todo)
        around = np.sort(windows[rows, cols].reshape(len(rows), -1), axis=1)  # NaN last
        have = np.isfinite(around).sum(axis=1)
        found = have > 0
        # The lower median: one neighbour's height, never the mean of two levels, which
        # would bridge a step and merge the surfaces on either side.
        values = around[np.arange(len(rows)), np.maximum(have - 1, 0) // 2]
        out[rows[found], cols[found]] = values[found]
        todo[rows[found], cols[found]] = False
    return out


def _surfaces(median: np.ndarray, step: float) -> np.ndarray:
    """Label the cells of each continuous surface: neighbours whose medians differ by < step.

    Returns labels (H, W) int64, -1 off the part.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    ids = np.arange(median.size).reshape(median.shape)
    down = np.abs(median[:-1] - median[1:]) < step  # False where either is NaN
    right = np.abs(median[:, :-1] - median[:, 1:]) < step
    ia = np.concatenate([ids[:-1][down], ids[:, :-1][right]])
    ib = np.concatenate([ids[1:][down], ids[:, 1:][right]])
    graph = coo_matrix((np.ones(len(ia), np.int8), (ia, ib)), shape=(median.size, median.size))
    _, labels = connected_components(graph, directed=False)
    return np.where(np.isfinite(median), labels.reshape(median.shape), -1)


def _drop_specks(
    median: np.ndarray, labels: np.ndarray, step: float, radius: int
) -> tuple[np.ndarray, np.ndarray]:
    """Surfaces of fewer than _MIN_SURFACE_CELLS cells are spikes or pits of stray points:
    their cells take their neighbours' median height."""
    sizes = np.bincount(labels[labels >= 0])
    speck = (labels >= 0) & (sizes[np.maximum(labels, 0)] < _MIN_SURFACE_CELLS)
    if not speck.any() or speck.sum() == (labels >= 0).sum():
        return median, labels
    refilled = _fill_medians(np.where(speck, np.nan, median), speck, radius)
    refilled = np.where(speck & np.isnan(refilled), median, refilled)
    return refilled, _surfaces(refilled, step)


def _straighten_steps(
    median: np.ndarray, labels: np.ndarray, step: float
) -> tuple[np.ndarray, np.ndarray]:
    """A cell whose two neighbours along a row (or a column) both lie on one other surface
    joins that surface: a one-cell notch or bump in a step is sampling, not shape.

    A step that crosses its cells off their edges (the grid is laid on the part's
    outline, not on its bends) leaves cells of mixed points whose level flips from one
    to the next; every flip would add two short walls, which weigh on the centre of
    gravity like a real bend.
    """
    out = median.copy()
    flip = np.zeros(labels.shape, bool)
    target = np.full(median.shape, np.nan)
    for axis in (0, 1):
        before, ok_before = _shifted(median, labels, axis, -1, same=False)
        after, ok_after = _shifted(median, labels, axis, 1, same=False)
        lab_before = _shifted_labels(labels, axis, -1)
        lab_after = _shifted_labels(labels, axis, 1)
        notch = (
            (labels >= 0)
            & ok_before
            & ok_after
            & (lab_before == lab_after)
            & (lab_before != labels)
            & ~flip
        )
        target[notch] = 0.5 * (before[notch] + after[notch])
        flip |= notch
    if not flip.any():
        return median, labels
    out[flip] = target[flip]
    return out, _surfaces(out, step)


def _place_steps(
    median: np.ndarray,
    labels: np.ndarray,
    a: np.ndarray,
    b: np.ndarray,
    z: np.ndarray,
    grid: _Grid,
    step: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Cells beside a step take the level that covers two of their four quarter points.

    The projection gives a pixel crossed by a step the upper level when two of its
    quarter points (+-1/4, +-1/4 of a pixel) see it (``projection._resolve_steps``); a
    cell must do the same, but at about a point per cell its own points say little.  So
    the step is placed from the points around it: the _STEP_NEIGHBOURS points nearest the
    cell's centre are split by level into the two surfaces, the step is the widest gap
    between the two groups over directions _STEP_ANGLE_DEG apart, and it lies midway
    across that gap.  Where no straight line separates the groups (a corner, a curved
    step, a rib narrower than the points' reach) or the cell borders more than one other
    surface, the cell keeps its level.
    """
    from scipy.spatial import cKDTree

    s = grid.cell_mm
    other = np.full(labels.shape, -1)
    ambiguous = np.zeros(labels.shape, bool)
    for axis in (0, 1):
        for k in (-1, 1):
            lab = _shifted_labels(labels, axis, k)
            beside = (labels >= 0) & (lab >= 0) & (lab != labels)
            ambiguous |= beside & (other >= 0) & (other != lab)
            other = np.where(beside & (other < 0), lab, other)
    rows, cols = np.nonzero((other >= 0) & ~ambiguous)
    if not len(rows) or len(z) < _STEP_NEIGHBOURS:
        return median, labels
    # Each surface's level near the cell: the cell's own median, and the median of its
    # first 4-neighbour on the other surface.
    own = median[rows, cols]
    near = np.full(len(rows), np.nan)
    for axis in (0, 1):
        for k in (-1, 1):
            shifted = _shifted(median, labels, axis, k, same=False)[0][rows, cols]
            lab = _shifted_labels(labels, axis, k)[rows, cols]
            near = np.where(np.isnan(near) & (lab == other[rows, cols]), shifted, near)
    centres = np.stack([grid.a0 + (rows + 0.5) * s, grid.b0 + (cols + 0.5) * s], axis=1)
    _, nearest = cKDTree(np.stack([a, b], axis=1)).query(centres, k=_STEP_NEIGHBOURS)
    pa, pb, pz = a[nearest], b[nearest], z[nearest]  # (n, k)
    upper_level, lower_level = np.maximum(own, near), np.minimum(own, near)
    up = np.abs(pz - upper_level[:, None]) < 0.5 * step
    low = np.abs(pz - lower_level[:, None]) < 0.5 * step
    ok = (up.sum(axis=1) >= 3) & (low.sum(axis=1) >= 3)
    # The widest gap between the groups over the step's possible directions (its
    # normal, from the lower group to the upper), in chunks that bound the memory.
    angle = np.radians(np.arange(0.0, 360.0, _STEP_ANGLE_DEG))
    na_all, nb_all = np.cos(angle), np.sin(angle)
    best = np.zeros(len(rows), np.int64)
    gap, edge = np.zeros(len(rows)), np.zeros(len(rows))
    for c in range(0, len(rows), _STEP_CHUNK):
        sl = slice(c, c + _STEP_CHUNK)
        proj = pa[sl, None, :] * na_all[None, :, None] + pb[sl, None, :] * nb_all[None, :, None]
        lowest_up = np.where(up[sl, None, :], proj, np.inf).min(axis=2)  # (n, directions)
        highest_low = np.where(low[sl, None, :], proj, -np.inf).max(axis=2)
        widest = np.argmax(lowest_up - highest_low, axis=1)
        at = np.arange(len(widest))
        best[sl] = widest
        gap[sl] = (lowest_up - highest_low)[at, widest]
        edge[sl] = 0.5 * (lowest_up[at, widest] + highest_low[at, widest])
    ok &= gap > 0  # the two groups lie apart across a straight line
    na, nb = na_all[best], nb_all[best]
    quarters = np.array([(-1, -1), (1, -1), (-1, 1), (1, 1)], np.float64) * 0.25 * s
    qa = centres[:, :1] + quarters[None, :, 0]
    qb = centres[:, 1:] + quarters[None, :, 1]
    upper_quarters = (qa * na[:, None] + qb * nb[:, None] >= edge[:, None]).sum(axis=1)
    want_upper = upper_quarters >= 2
    is_upper = own >= near
    change = ok & (want_upper != is_upper)
    if not change.any():
        return median, labels
    out = median.copy()
    out[rows[change], cols[change]] = near[change]
    return out, _surfaces(out, step)


def _shifted(
    values: np.ndarray, labels: np.ndarray, axis: int, k: int, *, same: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """values[i + k] along *axis*, and whether that cell is on the part (on the same
    surface as cell i if *same*)."""
    shifted = np.full(values.shape, np.nan)
    lab = _shifted_labels(labels, axis, k)
    n = values.shape[axis]
    src = [slice(None)] * 2
    dst = [slice(None)] * 2
    if abs(k) < n:
        src[axis] = slice(max(k, 0), n + min(k, 0))
        dst[axis] = slice(max(-k, 0), n + min(-k, 0))
        shifted[tuple(dst)] = values[tuple(src)]
    ok = (lab >= 0) & ((lab == labels) if same else True)
    return shifted, ok


def _shifted_labels(labels: np.ndarray, axis: int, k: int) -> np.ndarray:
    out = np.full(labels.shape, -1)
    n = labels.shape[axis]
    src = [slice(None)] * 2
    dst = [slice(None)] * 2
    if abs(k) < n:
        src[axis] = slice(max(k, 0), n + min(k, 0))
        dst[axis] = slice(max(-k, 0), n + min(-k, 0))
        out[tuple(dst)] = labels[tuple(src)]
    return out


def _plane_fit(
    count: np.ndarray, total: np.ndarray, labels: np.ndarray, size: int, ridge: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares plane through the points of each cell's surface in a window around it.

    Every surface is fitted on its own, so a window never mixes a rib's top with the
    sheet beside it; at a surface's edge the window is one-sided, which a plane (unlike
    a mean) handles without bias on a slope.  Points count at their cell's centre.
    *ridge* (points x cells²) pulls slopes towards the scan's plane where the points
    say little about them: across a rib's top only a few cells wide, the noise alone
    would tilt the plane by degrees.

    Returns the plane's height at each cell's centre and its slopes along rows and
    columns (height per cell); NaN off the part.
    """
    import cv2
    from scipy import ndimage

    height = np.full(count.shape, np.nan)
    slope_r = np.zeros(count.shape)
    slope_c = np.zeros(count.shape)
    half = size // 2
    rows, cols = count.shape
    box = {"normalize": False, "borderType": cv2.BORDER_CONSTANT}
    for label, where in enumerate(ndimage.find_objects(labels + 1)):
        if where is None:
            continue
        r0, r1 = max(where[0].start - half, 0), min(where[0].stop + half, rows)
        c0, c1 = max(where[1].start - half, 0), min(where[1].stop + half, cols)
        inside = labels[r0:r1, c0:c1] == label
        n = np.where(inside, count[r0:r1, c0:c1], 0).astype(np.float64)
        t = np.where(inside, total[r0:r1, c0:c1], 0.0)
        # Moments about each cell's own centre: with window sums S(f) of f * n, the sum of
        # (i - i0) * n is S(i) - i0 * S(1), and so on.
        i, j = np.mgrid[0 : r1 - r0, 0 : c1 - c0].astype(np.float64)
        s = {
            name: cv2.boxFilter(value, -1, (size, size), **box)
            for name, value in {
                "n": n,
                "i": i * n,
                "j": j * n,
                "ii": i * i * n,
                "jj": j * j * n,
                "ij": i * j * n,
                "z": t,
                "iz": i * t,
                "jz": j * t,
            }.items()
        }
        si = s["i"] - i * s["n"]
        sj = s["j"] - j * s["n"]
        sii = s["ii"] - 2 * i * s["i"] + i * i * s["n"]
        sjj = s["jj"] - 2 * j * s["j"] + j * j * s["n"]
        sij = s["ij"] - i * s["j"] - j * s["i"] + i * j * s["n"]
        siz = s["iz"] - i * s["z"]
        sjz = s["jz"] - j * s["z"]
        ok = inside & (s["n"] > 0.5)
        damp = ridge + 1e-9 * s["n"][ok]
        a = np.stack(
            [
                np.stack([s["n"][ok], si[ok], sj[ok]], -1),
                np.stack([si[ok], sii[ok] + damp, sij[ok]], -1),
                np.stack([sj[ok], sij[ok], sjj[ok] + damp], -1),
            ],
            -2,
        )
        rhs = np.stack([s["z"][ok], siz[ok], sjz[ok]], -1)
        solution = np.linalg.solve(a, rhs[..., None])[..., 0]
        sub_h, sub_r, sub_c = (x[r0:r1, c0:c1] for x in (height, slope_r, slope_c))
        sub_h[ok], sub_r[ok], sub_c[ok] = solution[:, 0], solution[:, 1], solution[:, 2]
    return height, slope_r, slope_c


def _mesh(
    height: np.ndarray,
    slope_a: np.ndarray,
    slope_b: np.ndarray,
    labels: np.ndarray,
    grid: _Grid,
) -> tuple[np.ndarray, np.ndarray]:
    """One planar quad per cell on the part, and walls at steps.

    Each quad lies in its cell's fitted plane (:func:`_plane_fit`), so both triangles
    share one normal: a ray
    through the pixel centre, which lies on the quad's diagonal, gets the same height
    and normal whichever triangle it hits.  Cells of one surface meet along their
    edges up to the curvature (hundredths of a millimetre, invisible from the sensor's
    side); across a step a vertical wall joins the two cells' edges.

    Returns vertices as (a, b, height) and triangles.
    """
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
