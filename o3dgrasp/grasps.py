"""From a combined heatmap to discrete, ranked 6-DoF grasps (paper 4.2).

Works on one view's image grid (row, col); positions and poses come out in the object
frame, mm.  :func:`cell_picks` takes the best pixel per grid cell and applies the spacing
filter; :func:`ranked_grasps` poses the kept picks, attaches their holding
(:mod:`~o3dgrasp.holding`) and ranks them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from . import _gc
from .contact import Contact, contact_at
from .gripper import AnglePlan, Gripper
from .holding import HOLDS_NOT, HOLDS_UNKNOWN, Load, holding
from .projection import View
from .results import CellPicks, Grasp, ViewHeatmaps
from .settings import Settings
from .tolerance import grasp_tolerances

__all__ = [
    "bbox_center_mm",
    "cell_maxima",
    "cell_picks",
    "grasp_poses",
    "grid_cells",
    "quaternion_xyzw",
    "ranked_grasps",
    "spacing_filter",
    "tcp_rotation",
]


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
    from scipy.spatial.transform import Rotation

    m = np.asarray(rotation, dtype=np.float64)
    q = Rotation.from_matrix(m.reshape(-1, 3, 3)).as_quat(canonical=True)
    return q.reshape(m.shape[:-2] + (4,))


def grasp_poses(
    view: View, rows: np.ndarray, cols: np.ndarray, *, angles_deg: np.ndarray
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


def cell_picks(
    views: Sequence[View], maps: Sequence[ViewHeatmaps], settings: Settings
) -> tuple[CellPicks, ...]:
    """Best pixel per grid cell, then the spacing filter, per view (paper 4.2)."""
    px = settings.pixel_size_mm
    picks = []
    for view, m in zip(views, maps, strict=True):
        center = bbox_center_mm(view.mask, px)
        r, c = cell_maxima(
            m.H_c,
            m.candidates,
            pixel_size_mm=px,
            grid_mm=settings.grid_mm,
            center_mm=center,
            tolerance=settings.pick_tolerance * settings.weights.total,
        )
        xy = np.stack([(c + 0.5) * px, (r + 0.5) * px], axis=1)
        keep = spacing_filter(xy, m.H_c[r, c], min_distance_mm=settings.grid_mm[0] / 2)
        kept = np.zeros(len(r), bool)
        kept[keep] = True
        picks.append(CellPicks(m.view, r, c, kept, center))
    return tuple(picks)


def ranked_grasps(
    views: Sequence[View],
    maps: Sequence[ViewHeatmaps],
    cells: Sequence[CellPicks],
    *,
    gripper: Gripper,
    plan: AnglePlan,
    load: Load,
    settings: Settings,
) -> tuple[Grasp, ...]:
    """The kept picks of all views as posed grasps with their pads, holding and pose
    tolerance, ranked: the ones that hold first, then by score (then view, row, col).
    Grasps whose ``tolerance_mm`` is below ``settings.min_tolerance_mm`` are dropped."""
    view_of = np.concatenate([np.full(np.count_nonzero(p.kept), i) for i, p in enumerate(cells)])
    rows = np.concatenate([p.rows[p.kept] for p in cells])
    cols = np.concatenate([p.cols[p.kept] for p in cells])
    scores, angle_index = np.zeros(len(rows)), np.zeros(len(rows), np.int64)
    poses = np.zeros((len(rows), 4, 4))
    n_pads = plan.pad_footprints.shape[1]
    contact = _empty_contact(len(rows), n_pads)
    cog_offset = np.zeros((len(rows), 2))
    for i, m in enumerate(maps):
        sel = np.flatnonzero(view_of == i)
        r, c = rows[sel], cols[sel]
        scores[sel] = m.H_c[r, c]
        angle_index[sel] = m.angle_index[r, c]
        poses[sel] = grasp_poses(
            views[i], r, c, angles_deg=np.asarray(plan.angles_deg)[angle_index[sel]]
        )
        # The centre of gravity seen from the anchor, in (row, col) pixels of the view.
        cog_x, cog_y = views[i].object_to_pixel_xy(load.center_of_gravity_mm)
        px = settings.pixel_size_mm
        cog_offset[sel] = np.stack([cog_y / px - (r + 0.5), cog_x / px - (c + 0.5)], axis=1)
        towards = np.zeros((len(rows), 2))
        norm = np.hypot(cog_offset[sel, 0], cog_offset[sel, 1])[:, None]
        towards[sel] = cog_offset[sel] / np.where(norm > 0, norm, 1.0)
        for a in np.unique(angle_index[sel]):
            at = sel[angle_index[sel] == a]
            part = contact_at(
                views[i].mask,
                plan.pad_footprints[a],
                rows=rows[at],
                cols=cols[at],
                height_mm=views[i].height_mm,
                tolerance_mm=gripper.compliance_mm,
                rims=plan.rim_footprints[a],
                towards=towards[at],
            )
            for name in Contact.__slots__:
                getattr(contact, name)[at] = getattr(part, name)
    held = holding(
        gripper,
        contact,
        (plan.pad_pixels[angle_index], plan.rim_pixels[angle_index]),
        cog_offset_px=cog_offset,
        pixel_size_mm=settings.pixel_size_mm,
        load=load,
    )
    tol_mm, tol_deg = grasp_tolerances(
        [m.good_anchors for m in maps],
        view_of,
        (rows, cols),
        angle_index=angle_index,
        angles_deg=plan.angles_deg,
        period_deg=plan.symmetry_deg,
        pixel_size_mm=settings.pixel_size_mm,
    )
    # A grasp whose pose tolerance is below the robot's pose error can lose its contact:
    # it does not hold, whatever it would at its exact pose (NaN: not computed).
    held_holds = np.where(tol_mm < settings.pose_error_mm, HOLDS_NOT, held.holds).astype(np.int8)
    # Known not to hold last; with the mass unknown, the others by score alone.
    order = np.lexsort((cols, rows, view_of, -scores, held_holds == HOLDS_NOT))
    if settings.min_tolerance_mm > 0:  # NaN (not computed) is never below it
        order = order[~(tol_mm[order] < settings.min_tolerance_mm)]
    order = order[: settings.max_grasps]
    # Every value of every grasp gathered by array, then one Grasp per grasp from lists.
    k, views_k = order, view_of[order]
    r_k, c_k, a_k = rows[k], cols[k], angle_index[k]
    h_o, cog, smooth, rough = (np.zeros(len(k)) for _ in range(4))
    for i, m in enumerate(maps):
        at = views_k == i
        r, c = r_k[at], c_k[at]
        h_o[at], rough[at] = m.H_o[r, c], m.roughness_mm[r, c]
        cog[at], smooth[at] = m.normalised.cog[r, c], m.normalised.s[r, c]
    valid = np.array([v.valid_pixels for v in views], dtype=np.float64)
    sealed = (
        map(tuple, held.sealed[k].tolist())
        if held.sealed is not None
        else [(None,) * n_pads] * len(k)
    )
    holds = [None if h == HOLDS_UNKNOWN else bool(h) for h in held_holds[k].tolist()]
    names = [m.view for m in maps]
    columns = zip(
        range(1, len(k) + 1),
        scores[k].tolist(),
        (names[i] for i in views_k.tolist()),
        zip(r_k.tolist(), c_k.tolist()),
        poses[k],
        # from the exact counts, not the float32 maps
        (h_o / plan.footprint_pixels[a_k]).tolist(),
        (h_o / valid[views_k]).tolist(),
        cog.tolist(),
        smooth.tolist(),
        rough.tolist(),
        np.asarray(plan.angles_deg, dtype=np.float64)[a_k].tolist(),
        map(tuple, held.pad_fractions[k].tolist()),
        map(tuple, held.pads_on[k].tolist()),
        sealed,
        held.force_n[k].tolist(),
        _known(held.safety[k]),
        _known(held.peel_safety[k]),
        holds,
        _known(tol_mm[k]),
        _known(tol_deg[k]),
        strict=True,
    )
    with _gc.paused():
        return tuple(Grasp(*values) for values in columns)


def _empty_contact(n: int, n_pads: int) -> Contact:
    return Contact(
        pixels=np.zeros((n, n_pads), np.int64),
        rim_pixels=np.zeros((n, n_pads), np.int64),
        offset_sum=np.zeros((n, n_pads, 2)),
        reach=np.full((n, n_pads), -np.inf),
    )


def _known(values: np.ndarray) -> list[float | None]:
    """Safety factors as the result states them: None where the mass is unknown (NaN)."""
    return [None if math.isnan(v) else v for v in np.asarray(values, dtype=np.float64).tolist()]
