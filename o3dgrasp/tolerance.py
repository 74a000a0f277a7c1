"""Pose tolerance: how far a grasp's TCP may be off before the grasp fails.

Works on the heatmaps of one view's image grid (row, col): per angle, the *good anchors*
(:class:`~o3dgrasp.results.GoodAnchors`) are the pixels where a TCP keeps the grasp's
overlap threshold and collides with nothing.  A grasp's offset tolerance is the distance
from its pixel to the nearest pixel that is not good at its angle (exact Euclidean, less a
pixel for the raster), its rotation tolerance how many angle steps either way stay good
at its pixel.  Both are computed for all grasps
at once, one search per view, angle and pad; docs/method.md gives the model and its
limits.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from .results import GoodAnchors

__all__ = [
    "FULL_TURN_TOLERANCE_DEG",
    "distance_to_bad_px",
    "grasp_tolerances",
    "offset_tolerance_mm",
    "rotation_tolerance_deg",
]

#: The rotation tolerance of a grasp that is good at every angle evaluated (at least two).
FULL_TURN_TOLERANCE_DEG = 180.0


def offset_tolerance_mm(
    good: np.ndarray, rows: np.ndarray, cols: np.ndarray, *, pixel_size_mm: float
) -> np.ndarray:
    """The largest in-plane offset (mm) from pixels (rows, cols) that stays on *good*.

    Parameters
    ----------
    good : (H, W) bool
    rows, cols : (n,) int

    Returns
    -------
    (n,) float64
        ``max(d - 1, 0) * pixel_size_mm``, ``d`` the exact Euclidean distance in pixels
        from the pixel's centre to the nearest centre of a pixel that is not good
        (outside the image counts as not good; :func:`distance_to_bad_px`).  Less one
        pixel: half a pixel because the boundary lies somewhere between the last good
        and the first bad centre, and half a pixel because a footprint rasterised by its
        pixel centres reaches, on average, half a pixel short of its outline.  0 where
        the pixel itself is not good or a neighbour is not.
    """
    d = distance_to_bad_px(good, rows, cols)
    return np.maximum(d - 1.0, 0.0) * pixel_size_mm


def distance_to_bad_px(good: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(n,) float64: the exact distance in pixels from (rows, cols) to the nearest pixel
    centre that is not *good* (H, W) bool, outside the image included; 0 on a bad pixel.

    The nearest bad pixel always touches a good one (its neighbour towards the good pixel
    would be nearer otherwise), so only those are searched, in a k-d tree: a few thousand
    points where a distance transform would visit every pixel.
    """
    from scipy.spatial import cKDTree

    rows, cols = np.asarray(rows, dtype=np.int64), np.asarray(cols, dtype=np.int64)
    good = np.ascontiguousarray(good, dtype=bool).view(np.uint8)
    # a ring outside the image, not good; then the bad pixels with a good neighbour
    padded = cv2.copyMakeBorder(good, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    touching = cv2.dilate(padded, np.ones((3, 3), np.uint8), borderType=cv2.BORDER_CONSTANT)
    edge = cv2.findNonZero(cv2.compare(touching, padded, cv2.CMP_GT))
    out = np.zeros(len(rows))
    on = good[rows, cols] > 0
    if on.any():
        edge = edge.reshape(-1, 2)[:, ::-1].astype(np.float64)
        at = np.stack([rows[on] + 1, cols[on] + 1], axis=1).astype(np.float64)
        # a quick build (unbalanced, loose leaves): the tree serves one query
        tree = cKDTree(edge, leafsize=64, balanced_tree=False, compact_nodes=False)
        out[on] = tree.query(at)[0]
    return out


def rotation_tolerance_deg(
    good: np.ndarray, angle_index: np.ndarray, *, angles_deg: Sequence[float], period_deg: float
) -> np.ndarray:
    """The largest rotation about the approach, either way, that stays good (degrees).

    Parameters
    ----------
    good : (n, A) bool
        Each grasp's pixel at every angle of the plan.
    angle_index : (n,) int
        The grasp's own angle.
    angles_deg : (A,) float
        The angles of one symmetry period, ascending from 0.
    period_deg : float
        The footprint's symmetry (360: none); 0 (a circle about the TCP) gives NaN.

    Returns
    -------
    (n,) float64
        The smaller of the two runs of good angles next to the grasp's, as the angle of
        the last good one (a lower bound: the next step fails, somewhere between).  0
        where the grasp's own angle is not good or no neighbour is;
        :data:`FULL_TURN_TOLERANCE_DEG` where every angle is good (of at least two).
    """
    good = np.asarray(good, dtype=bool)
    n, count = good.shape
    if period_deg == 0:
        return np.full(n, np.nan)
    own = np.asarray(angle_index, dtype=np.int64)
    angles = np.asarray(angles_deg, dtype=np.float64)
    out = np.zeros(n)
    if count > 1:
        steps = np.arange(1, count)
        runs = []
        for sign in (1, -1):
            index = (own[:, None] + sign * steps) % count  # (n, A - 1)
            turned = (sign * (angles[index] - angles[own][:, None])) % period_deg
            run = np.cumprod(np.take_along_axis(good, index, axis=1), axis=1).sum(axis=1)
            last = np.take_along_axis(turned, np.maximum(run - 1, 0)[:, None], axis=1)[:, 0]
            runs.append(np.where(run > 0, last, 0.0))
        out = np.minimum(*runs)
        out[good.all(axis=1)] = FULL_TURN_TOLERANCE_DEG
    out[~good[np.arange(n), own]] = 0.0
    return out


def grasp_tolerances(
    anchors: Sequence[GoodAnchors | None],
    view_of: np.ndarray,
    pixels: tuple[np.ndarray, np.ndarray],
    *,
    angle_index: np.ndarray,
    angles_deg: Sequence[float],
    period_deg: float,
    pixel_size_mm: float,
) -> tuple[np.ndarray, np.ndarray]:
    """``tolerance_mm`` and ``tolerance_deg`` (n,) of grasps at ``pixels = (rows, cols)``.

    Grasp i lies in view ``view_of[i]``, whose good anchors are ``anchors[view_of[i]]``
    (None: not computed, NaN).  The threshold a grasp keeps is its own: for a switchable
    gripper, every pad that meets ``pad_min_overlap`` at the grasp must keep meeting it;
    otherwise the whole footprint's coverage.  One nearest-failure search per view, angle
    and pad among the grasps.
    """
    rows, cols = (np.asarray(p, dtype=np.int64) for p in pixels)
    angle_index = np.asarray(angle_index, dtype=np.int64)
    tol_mm, tol_deg = np.full(len(rows), np.nan), np.full(len(rows), np.nan)
    for v, good in enumerate(anchors):
        sel = np.flatnonzero(view_of == v)
        if good is None or len(sel) == 0:
            continue
        bits = good.at(rows[sel], cols[sel])  # (n, A, P)
        # The pads the grasp relies on; a grasp that meets no threshold keeps them all.
        pads = bits[np.arange(len(sel)), angle_index[sel]]
        pads[~pads.any(axis=1)] = True
        kept = (bits | ~pads[:, None, :]).all(axis=2)  # (n, A)
        tol_deg[sel] = rotation_tolerance_deg(
            kept, angle_index[sel], angles_deg=angles_deg, period_deg=period_deg
        )
        # Missing any pad's threshold fails the grasp: the nearest failure is the nearest
        # of each relied-on pad's, one search per angle and pad among the grasps.
        nearest = np.full(pads.shape, np.inf)
        for angle in np.unique(angle_index[sel]).tolist():
            at = np.flatnonzero(angle_index[sel] == angle)
            for p in np.flatnonzero(pads[at].any(axis=0)).tolist():
                who = at[pads[at, p]]
                nearest[who, p] = distance_to_bad_px(
                    good.layer(angle, p), rows[sel[who]], cols[sel[who]]
                )
        tol_mm[sel] = np.maximum(nearest.min(axis=1) - 1.0, 0.0) * pixel_size_mm
    return tol_mm, tol_deg
