"""From a combined heatmap to discrete, ranked 6-DoF grasps (paper 4.2).

Works on one view's image grid (row, col); positions and poses come out in the object
frame, mm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .projection import View

__all__ = [
    "Grasp",
    "cell_maxima",
    "grasp_poses",
    "quaternion_xyzw",
    "spacing_filter",
    "tcp_rotation",
]


@dataclass(frozen=True, slots=True)
class Grasp:
    """One grasp: where the TCP goes and how it is oriented, in the object frame (mm).

    Attributes
    ----------
    rank : int
        1 = best, among the grasps of the same gripper.
    score : float
        The combined heatmap H_c at the grasp pixel.
    view : str
        The view the grasp was found in.
    pixel : (int, int)
        (row, col) of the grasp pixel in that view.
    object_from_tcp : (4, 4) float64
        T_o^g: TCP frame in the object frame; z = approach (into the part), x = the
        view's image x axis made orthogonal to z; translation = contact point, mm.
    overlap_gripper, overlap_workpiece : float
        Un-normalised fractions H_og, H_ow at the grasp.
    cog, smoothness : float
        Normalised heatmaps H~_cog, H~_s at the grasp.
    roughness_mm : float
        The raw smoothness measure (RMS plane residual, or the paper's mean difference).
    angle_deg : float
        Rotation of the TCP x axis about the approach axis from the view's image x axis,
        the gripper's best orientation at this pixel.
    pad_overlaps : tuple of float
        Per pad, the fraction of its area in contact: over material within the gripper's
        compliance of the contact point's height.
    pads_on : tuple of bool
        Per pad, whether it should be switched on (``pad_overlaps >= pad_min_overlap``).
    holding_force_n, safety_factor : float
        See :mod:`o3dgrasp.holding`.
    holds : bool
        ``safety_factor >= min_safety``.
    """

    rank: int
    score: float
    view: str
    pixel: tuple[int, int]
    object_from_tcp: np.ndarray
    overlap_gripper: float
    overlap_workpiece: float
    cog: float
    smoothness: float
    roughness_mm: float
    angle_deg: float = 0.0
    pad_overlaps: tuple[float, ...] = ()
    pads_on: tuple[bool, ...] = ()
    holding_force_n: float = float("nan")
    safety_factor: float = float("nan")
    holds: bool = True

    @property
    def position_mm(self) -> np.ndarray:
        return self.object_from_tcp[:3, 3]

    @property
    def approach(self) -> np.ndarray:
        return self.object_from_tcp[:3, 2]


def cell_maxima(
    score: np.ndarray,
    candidates: np.ndarray,
    *,
    pixel_size_mm: float,
    grid_mm: tuple[float, float],
    center_mm: tuple[float, float],
    tolerance: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """The grasp pixel of every grid cell: the middle of the cell's near-best pixels.

    The grid of ``grid_mm = (g_w, g_h)`` cells is centred on *center_mm* (the centre of the
    view's part bounding box, pixel frame): one cell is centred there, so a part that is
    turned half a turn, or seen in a mirrored view, gets the same cells.

    A cell's *near-best* pixels are its candidates scoring within *tolerance* of the
    cell's best.  Each weighs ``1 - (best - score) / tolerance`` (1 at the best, 0 at the
    tolerance; all 1 if *tolerance* is 0, when only exact ties are near-best), and the
    pick is the near-best pixel nearest their weighted centroid; ties go to the higher
    score, then the lowest (row, col).  On a plateau or a ridge of equal scores the pick
    is then its middle, not its first corner in raster order, and it moves little when
    noise reshapes the scores (a weight fades in from 0 at the tolerance).

    Parameters
    ----------
    score : (H, W) float
    candidates : (H, W) bool
    tolerance : float
        >= 0, in units of *score*.

    Returns
    -------
    rows, cols : (n,) int64
        One pixel per non-empty cell, in cell order.
    """
    rows, cols = np.nonzero(candidates)
    if len(rows) == 0:
        return rows, cols
    cell = grid_cells(rows, cols, pixel_size_mm=pixel_size_mm, grid_mm=grid_mm, center_mm=center_mm)
    s = np.asarray(score, dtype=np.float64)[rows, cols]
    n_cells = int(cell.max()) + 1
    best = np.full(n_cells, -np.inf)
    np.maximum.at(best, cell, s)
    if tolerance > 0:
        weight = 1.0 - (best[cell] - s) / tolerance
    else:
        weight = np.where(s == best[cell], 1.0, 0.0)
    near = weight > 0
    rows, cols, cell, weight = rows[near], cols[near], cell[near], weight[near]
    total = np.bincount(cell, weight, minlength=n_cells)
    total = np.where(total > 0, total, 1.0)  # cells without candidates
    mid_r = np.bincount(cell, weight * rows, minlength=n_cells) / total
    mid_c = np.bincount(cell, weight * cols, minlength=n_cells) / total
    # Rounded so that pixels equidistant from the centroid tie exactly, whatever the
    # rounding of the sums; then the higher score wins, which a mirrored view (whose
    # (row, col) order runs the other way) agrees with.
    d2 = np.round((rows - mid_r[cell]) ** 2 + (cols - mid_c[cell]) ** 2, 9)
    linear = rows * score.shape[1] + cols
    order = np.lexsort((linear, -s[near], d2, cell))
    first = np.ones(len(order), bool)
    first[1:] = cell[order][1:] != cell[order][:-1]
    pick = order[first]
    return rows[pick], cols[pick]


def grid_cells(
    rows: np.ndarray,
    cols: np.ndarray,
    *,
    pixel_size_mm: float,
    grid_mm: tuple[float, float],
    center_mm: tuple[float, float],
) -> np.ndarray:
    """Cell number (n,) int64 of each pixel in the grid of :func:`cell_maxima` (from 0)."""
    g_w, g_h = grid_mm
    cell_x = np.floor(((cols + 0.5) * pixel_size_mm - center_mm[0]) / g_w + 0.5).astype(np.int64)
    cell_y = np.floor(((rows + 0.5) * pixel_size_mm - center_mm[1]) / g_h + 0.5).astype(np.int64)
    cell_x -= cell_x.min()
    cell_y -= cell_y.min()
    return cell_y * (int(cell_x.max()) + 1) + cell_x


def bbox_center_mm(mask: np.ndarray, pixel_size_mm: float) -> tuple[float, float]:
    """Centre (x, y) in mm of the bounding box of a mask's pixels, pixel frame."""
    rows, cols = np.nonzero(mask)
    if len(rows) == 0:
        return 0.0, 0.0
    return (
        (cols.min() + cols.max() + 1) / 2 * pixel_size_mm,
        (rows.min() + rows.max() + 1) / 2 * pixel_size_mm,
    )


def spacing_filter(xy_mm: np.ndarray, scores: np.ndarray, *, min_distance_mm: float) -> np.ndarray:
    """The paper's two-step filtration: sort by score, then drop every point closer than
    *min_distance_mm* to a better point that was kept.

    Parameters
    ----------
    xy_mm : (n, 2) float
    scores : (n,) float

    Returns
    -------
    (k,) int64
        Indices of the kept points, best first (ties: lower index first).
    """
    from scipy.spatial import cKDTree

    xy_mm = np.asarray(xy_mm, dtype=np.float64).reshape(-1, 2)
    order = np.lexsort((np.arange(len(scores)), -np.asarray(scores)))
    # Pairs closer than the limit (query_pairs includes the limit itself, so ask for the
    # next float below it); then one greedy pass over the points, best first.
    pairs = cKDTree(xy_mm).query_pairs(np.nextafter(min_distance_mm, 0.0), output_type="ndarray")
    neighbours: list[list[int]] = [[] for _ in range(len(xy_mm))]
    for a, b in pairs.tolist():
        neighbours[a].append(b)
        neighbours[b].append(a)
    dropped = bytearray(len(xy_mm))
    kept = []
    for i in order.tolist():
        if not dropped[i]:
            kept.append(i)
            for j in neighbours[i]:
                dropped[j] = 1
    return np.asarray(kept, dtype=np.int64)


def tcp_rotation(approach: np.ndarray, image_x: np.ndarray) -> np.ndarray:
    """Rotations (..., 3, 3) with columns x, y, z: z = approach, x = image_x made orthogonal to z."""
    z = np.asarray(approach, dtype=np.float64)
    z = z / np.linalg.norm(z, axis=-1, keepdims=True)
    image_x = np.broadcast_to(np.asarray(image_x, dtype=np.float64), z.shape)
    x = image_x - np.sum(image_x * z, axis=-1, keepdims=True) * z
    # An approach along the image x axis (a grazing side face): fall back to image y.
    degenerate = np.linalg.norm(x, axis=-1) < 1e-6
    x = np.where(degenerate[..., None], np.cross(z, image_x), x)
    x = x / np.linalg.norm(x, axis=-1, keepdims=True)
    return np.stack([x, np.cross(z, x), z], axis=-1)


def quaternion_xyzw(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) as (x, y, z, w) of rotation matrices (..., 3, 3), w >= 0."""
    m = np.asarray(rotation, dtype=np.float64)
    m00, m11, m22 = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    # Shepperd's method: build q from the largest of w, x, y, z for numerical stability.
    diag = np.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], -1
    )
    pick = np.argmax(diag, axis=-1)
    s = 2.0 * np.sqrt(np.maximum(np.take_along_axis(diag, pick[..., None], -1)[..., 0], 1e-300))
    a, b, c = m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]
    d, e, f = m[..., 0, 1] + m[..., 1, 0], m[..., 0, 2] + m[..., 2, 0], m[..., 1, 2] + m[..., 2, 1]
    candidates = np.stack(
        [
            np.stack([a, b, c, s * s / 4], -1),
            np.stack([s * s / 4, d, e, a], -1),
            np.stack([d, s * s / 4, f, b], -1),
            np.stack([e, f, s * s / 4, c], -1),
        ],
        -2,
    )
    q = np.take_along_axis(candidates, pick[..., None, None], -2)[..., 0, :] / s[..., None]
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., 3:4] < 0, -q, q)


def grasp_poses(
    view: View, rows: np.ndarray, cols: np.ndarray, angles_deg: np.ndarray
) -> np.ndarray:
    """T_o^g (n, 4, 4) mm for grasps at pixels (rows, cols) of *view*: T_o^p · T_p^g.

    z = minus the face normal (into the part); x = the view's image x axis turned by
    *angles_deg* towards image y, made orthogonal to z; translation = the surface point.
    """
    a = np.radians(np.asarray(angles_deg, dtype=np.float64))[:, None]
    u, v = view.object_from_pixel[:3, 0], view.object_from_pixel[:3, 1]
    poses = np.zeros((len(rows), 4, 4))
    poses[:, 3, 3] = 1.0
    poses[:, :3, :3] = tcp_rotation(
        -view.normals[rows, cols].astype(np.float64), np.cos(a) * u + np.sin(a) * v
    )
    poses[:, :3, 3] = view.pixel_to_object(rows, cols)
    return poses


def pad_overlaps_at(
    mask: np.ndarray,
    pad_footprints: np.ndarray,
    rows: np.ndarray,
    cols: np.ndarray,
    *,
    height_mm: np.ndarray | None = None,
    tolerance_mm: float = np.inf,
) -> np.ndarray:
    """Pixels in contact under each pad for anchors (rows, cols): (n, n_pads) int64.

    A direct gather of the mask under each pad, only at the given anchors.  With
    *height_mm*, a pixel counts only if its height is within *tolerance_mm* of the
    anchor's: material far below the contact point (the plate beside a rib) does not
    touch the pad.
    """
    k = pad_footprints.shape[1] // 2
    h, w = mask.shape
    # Padding by k on every side lets each offset index the images without bounds checks.
    padded = np.zeros((h + 2 * k, w + 2 * k), bool)
    padded[k : k + h, k : k + w] = mask
    if height_mm is not None:
        heights = np.full(padded.shape, np.nan, np.float32)
        heights[k : k + h, k : k + w] = height_mm
        anchor = height_mm[rows, cols]
    out = np.zeros((len(rows), len(pad_footprints)), dtype=np.int64)
    chunk = max(1, 2**21 // max(int(pad_footprints.sum()), 1))  # bound the (n, offsets) arrays
    for p, fp in enumerate(pad_footprints):
        di, dj = np.nonzero(fp)
        for start in range(0, len(rows), chunk):
            r = rows[start : start + chunk, None] + di[None]
            c = cols[start : start + chunk, None] + dj[None]
            touching = padded[r, c]
            if height_mm is not None:
                near = np.abs(heights[r, c] - anchor[start : start + chunk, None]) <= tolerance_mm
                touching &= near
            out[start : start + chunk, p] = touching.sum(axis=1)
    return out
