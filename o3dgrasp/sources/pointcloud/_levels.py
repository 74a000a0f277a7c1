"""A height field's cell levels and surfaces: which level each grid cell takes, and the
plane through its points.

* Levels: the median of each cell's points.  Surfaces are the cells joined without a
  step (neighbouring medians closer than the step threshold); cells without points
  take the level of the points nearest to them, and one-cell notches in a step are
  straightened, so ribs and flanges keep sharp, straight edges.  A cell beside a step
  takes the upper level when the step, placed from the points around the cell, leaves
  two of its quarter points on it: as the projection decides a CAD pixel.
* Heights and slopes: a least-squares plane through the points of each cell's own
  surface in a window around it, sized to keep the noise tilt of a quad (a grasp's
  approach) near half a degree.

:func:`fit_surfaces` does both for :func:`o3dgrasp.sources.pointcloud.heightfield.heightfield_mesh`,
which lays the grid, finds the part's outline and builds the quads.  Everything here is
in millimetres, in the grid's axes (:mod:`o3dgrasp.sources.pointcloud._grid`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ._grid import Grid, Points

__all__ = ["Surfaces", "fit_surfaces"]

# The plane-fit window is sized so that noise tilts a cell's quad by about this much...
_TILT_DEG = 0.5
# ... but never wider than this (a wider window flattens real curvature).
_MAX_WINDOW_MM = 25.0
# Prior spread of a surface's slope about the scan's plane, for the plane fit.
_PRIOR_SLOPE_DEG = 1.0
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
class Surfaces:
    """Each grid cell's level, surface and plane.

    Attributes
    ----------
    height : (H, W) float64
        The plane's height at the cell's centre, mm; NaN off the part.
    slope_a, slope_b : (H, W) float64
        The plane's slopes along the grid's rows (*a*) and columns (*b*), mm per cell.
    labels : (H, W) int64
        The cell's surface (cells joined without a step), -1 off the part.
    filled : (H, W) bool
        Cells on the part without a point of their own (sampling gaps).
    step_mm : float
        Height difference above which neighbouring cells are a step, not one surface.
    noise_mm : float
        Robust estimate of the cell medians' noise before smoothing.
    """

    height: np.ndarray
    slope_a: np.ndarray
    slope_b: np.ndarray
    labels: np.ndarray
    filled: np.ndarray
    step_mm: float
    noise_mm: float


@dataclass(frozen=True, slots=True)
class _Levels:
    """Each cell's level (*median*, NaN off the part) and its surface (*labels*, -1 off the
    part): neighbours whose levels differ by less than *step* share a surface."""

    median: np.ndarray
    labels: np.ndarray
    step: float

    @classmethod
    def of(cls, median: np.ndarray, step: float) -> _Levels:
        return cls(median, _surfaces(median, step), step)


def fit_surfaces(
    points: Points, grid: Grid, *, occupied: np.ndarray, spacing_mm: float
) -> Surfaces:
    """The levels, surfaces and planes of the *occupied* cells of *grid*.

    Parameters
    ----------
    points : Points
        The scan's points (those near the part) in the grid's axes, mm.
    grid : Grid
    occupied : (H, W) bool
        The cells on the part.
    spacing_mm : float
        Typical distance between neighbouring points (sets the plane-fit window).

    Returns
    -------
    Surfaces
    """
    a, b, z = points.a, points.b, points.z
    s = grid.cell_mm
    d = float(spacing_mm)
    rows, cols = grid.cells(a, b)
    lin = rows * grid.shape[1] + cols
    count = grid.counts(rows, cols)
    median = _cell_medians(lin, z, count)
    noise = _median_noise(median)
    step = 4.0 * math.sqrt(2.0) * noise + s
    filled = occupied & (count == 0)
    median = np.where(occupied, _fill_gaps(median, filled, points, grid=grid), np.nan)
    levels = _Levels.of(median, step)
    levels = _drop_specks(levels, radius=grid.pad)
    levels = _straighten_steps(levels)
    levels = _place_steps(levels, points, grid)
    levels = _straighten_steps(levels)
    median, labels = levels.median, levels.labels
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
    height, slope_a, slope_b = _plane_fit(inliers, total, labels, size=max(side, 3), ridge=ridge)
    height = np.where(np.isfinite(height), height, median)
    return Surfaces(height, slope_a, slope_b, labels, filled, step, noise)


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


def _fill_gaps(median: np.ndarray, gaps: np.ndarray, points: Points, *, grid: Grid) -> np.ndarray:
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
    centres = grid.centres(rows, cols)
    k = min(_GAP_NEIGHBOURS, len(points.z))
    _, nearest = cKDTree(np.stack([points.a, points.b], axis=1)).query(centres, k=k)
    heights = np.sort(points.z[nearest.reshape(len(rows), k)], axis=1)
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


def _drop_specks(levels: _Levels, *, radius: int) -> _Levels:
    """Surfaces of fewer than _MIN_SURFACE_CELLS cells are spikes or pits of stray points:
    their cells take their neighbours' median height (from within *radius* cells)."""
    median, labels = levels.median, levels.labels
    sizes = np.bincount(labels[labels >= 0])
    speck = (labels >= 0) & (sizes[np.maximum(labels, 0)] < _MIN_SURFACE_CELLS)
    if not speck.any() or speck.sum() == (labels >= 0).sum():
        return levels
    refilled = _fill_medians(np.where(speck, np.nan, median), speck, radius)
    refilled = np.where(speck & np.isnan(refilled), median, refilled)
    return _Levels.of(refilled, levels.step)


def _straighten_steps(levels: _Levels) -> _Levels:
    """A cell whose two neighbours along a row (or a column) both lie on one other surface
    joins that surface: a one-cell notch or bump in a step is sampling, not shape.

    A step that crosses its cells off their edges (the grid is laid on the part's
    outline, not on its bends) leaves cells of mixed points whose level flips from one
    to the next; every flip would add two short walls, which weigh on the centre of
    gravity like a real bend.
    """
    median, labels = levels.median, levels.labels
    out = median.copy()
    flip = np.zeros(labels.shape, bool)
    target = np.full(median.shape, np.nan)
    for axis in (0, 1):
        before = _shifted(median, axis, -1, fill=np.nan)
        after = _shifted(median, axis, 1, fill=np.nan)
        lab_before = _shifted(labels, axis, -1, fill=-1)
        lab_after = _shifted(labels, axis, 1, fill=-1)
        notch = (
            (labels >= 0)
            & (lab_before >= 0)
            & (lab_after >= 0)
            & (lab_before == lab_after)
            & (lab_before != labels)
            & ~flip
        )
        target[notch] = 0.5 * (before[notch] + after[notch])
        flip |= notch
    if not flip.any():
        return levels
    out[flip] = target[flip]
    return _Levels.of(out, levels.step)


def _place_steps(levels: _Levels, points: Points, grid: Grid) -> _Levels:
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

    median, labels, step = levels.median, levels.labels, levels.step
    a, b, z = points.a, points.b, points.z
    s = grid.cell_mm
    other = np.full(labels.shape, -1)
    ambiguous = np.zeros(labels.shape, bool)
    for axis in (0, 1):
        for k in (-1, 1):
            lab = _shifted(labels, axis, k, fill=-1)
            beside = (labels >= 0) & (lab >= 0) & (lab != labels)
            ambiguous |= beside & (other >= 0) & (other != lab)
            other = np.where(beside & (other < 0), lab, other)
    rows, cols = np.nonzero((other >= 0) & ~ambiguous)
    if not len(rows) or len(z) < _STEP_NEIGHBOURS:
        return levels
    # Each surface's level near the cell: the cell's own median, and the median of its
    # first 4-neighbour on the other surface.
    own = median[rows, cols]
    near = np.full(len(rows), np.nan)
    for axis in (0, 1):
        for k in (-1, 1):
            shifted = _shifted(median, axis, k, fill=np.nan)[rows, cols]
            lab = _shifted(labels, axis, k, fill=-1)[rows, cols]
            near = np.where(np.isnan(near) & (lab == other[rows, cols]), shifted, near)
    centres = grid.centres(rows, cols)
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
        return levels
    out = median.copy()
    out[rows[change], cols[change]] = near[change]
    return _Levels.of(out, levels.step)


def _shifted(values: np.ndarray, axis: int, k: int, *, fill: float) -> np.ndarray:
    """values[i + k] along *axis* at cell i, *fill* where i + k is off the grid."""
    out = np.full(values.shape, fill)
    n = values.shape[axis]
    src = [slice(None)] * 2
    dst = [slice(None)] * 2
    if abs(k) < n:
        src[axis] = slice(max(k, 0), n + min(k, 0))
        dst[axis] = slice(max(-k, 0), n + min(-k, 0))
        out[tuple(dst)] = values[tuple(src)]
    return out


def _plane_fit(
    count: np.ndarray, total: np.ndarray, labels: np.ndarray, *, size: int, ridge: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares plane through the points of each cell's surface in a window around it.

    Every surface is fitted on its own, so a window never mixes a rib's top with the
    sheet beside it; at a surface's edge the window is one-sided, which a plane (unlike
    a mean) handles without bias on a slope.  Points count at their cell's centre;
    *count* and *total* are each cell's number of points and sum of their heights.  The
    window is *size* cells square (odd).  *ridge* (points x cells²) pulls slopes towards
    the scan's plane where the points say little about them: across a rib's top only a
    few cells wide, the noise alone would tilt the plane by degrees.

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
