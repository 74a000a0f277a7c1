"""Whether the gripper's body clears the part: a max filter of a view's heights per element.

Works on one view's image grid (row, col), heights in mm towards the viewer (the
conventions of :mod:`~o3dgrasp.heatmaps`).  A body element (:mod:`~o3dgrasp.gripper.body`)
is a footprint kernel, TCP at its centre, and a lower face: its height above the contact
plane.  With the TCP on an anchor pixel, the element collides when a part pixel under its
footprint is higher than the anchor's height plus that lower face.

Why one comparison covers the body and the straight approach to it: the view sees the
part's top surface only, so a pixel's material is taken to reach from its seen height
down (the image cannot tell an overhang from material standing up).  An element moving
in along the approach sweeps its footprint from its lower face upwards, through its own
height and on up the approach distance; material seen above the lower face reaches into
that column wherever its top is, and material seen below it never does.  So the approach
distance does not change the answer, and no height above the element needs a filter of
its own.
"""

from __future__ import annotations

import cv2
import numpy as np

from . import _checks
from .errors import InvalidInputError

__all__ = ["body_collisions"]

# The tolerance of heatmaps.collision_mask: equal heights never collide.
_COLLISION_TOL_MM = 1e-4


def body_collisions(
    mask: np.ndarray, height_mm: np.ndarray, footprints: np.ndarray, *, lower_mm: np.ndarray
) -> np.ndarray:
    """Anchors where some body element would hit the part, at every angle.

    Parameters
    ----------
    mask : (H, W) bool
        True where the part is.
    height_mm : (H, W) float32
        Surface height (mm), read only under ``mask``.
    footprints : (A, E, k, k) bool
        Element e at angle a, TCP at the centre element (odd k); an all-False footprint
        is skipped.
    lower_mm : (E,) float
        Each element's lower face, mm above the contact plane (>= 0).

    Returns
    -------
    (A, H, W) bool
        True where the anchor is on the mask and, at angle a, some mask pixel under some
        element's footprint is higher than ``height[anchor] + lower_mm[e]`` (by more than
        1e-4 mm, so that equal heights never collide).

    Notes
    -----
    One ``cv2.dilate`` per element and angle, with the kernel cropped to its bounding box
    (and the TCP) and its anchor moved to match; a footprint equal to the previous
    angle's (a circle about the TCP) is not filtered again, and an element whose lower
    face is above the view's whole height range is skipped.
    """
    mask = _checks.array_2d("mask", mask).astype(bool, copy=False)
    _checks.array_2d("height_mm", height_mm, shape=mask.shape)
    footprints = np.asarray(footprints, dtype=bool)
    lower = np.asarray(lower_mm, dtype=np.float64)
    if footprints.ndim != 4 or footprints.shape[1] != lower.shape[0] or lower.ndim != 1:
        raise InvalidInputError(
            f"footprints must be (A, E, k, k) with E = len(lower_mm), got {footprints.shape} "
            f"and {lower.shape}"
        )
    if not np.all(np.isfinite(lower)) or np.any(lower < 0):
        raise InvalidInputError(f"lower_mm must be finite and >= 0, got {lower.tolist()}")
    hits = np.zeros((footprints.shape[0], *mask.shape), bool)
    if not mask.any():
        return hits
    z = np.where(mask, np.asarray(height_mm, dtype=np.float32), np.float32(-np.inf))
    seen = z[mask].astype(np.float64)
    span = float(seen.max() - seen.min())
    anchor = z.astype(np.float64)
    for e, face in enumerate(lower):
        if span <= face + _COLLISION_TOL_MM:
            continue  # nothing on this view stands that high above any anchor
        limit = anchor + (face + _COLLISION_TOL_MM)
        last, highest = None, None
        for a in range(footprints.shape[0]):
            kernel = footprints[a, e]
            if not kernel.any():
                continue
            if last is None or not np.array_equal(kernel, last):
                last, highest = kernel, _max_under(z, kernel)
            with np.errstate(invalid="ignore"):
                hits[a] |= highest > limit
    hits &= mask
    return hits


def _max_under(z: np.ndarray, kernel: np.ndarray) -> np.ndarray:
    """``out[r, c] = max over kernel[i, j] of z[r + i - k, c + j - k]`` (-inf outside)."""
    k = kernel.shape[0] // 2
    rows, cols = np.flatnonzero(kernel.any(axis=1)), np.flatnonzero(kernel.any(axis=0))
    # the crop keeps the centre: OpenCV wants the anchor inside the kernel
    r0, r1 = min(rows[0], k), max(rows[-1], k) + 1
    c0, c1 = min(cols[0], k), max(cols[-1], k) + 1
    # cv2.dilate: dst(r, c) = max of src(r + i - anchor_y, c + j - anchor_x) over the
    # kernel's set (i, j); cropping the kernel by (r0, c0) moves the anchor by as much.
    out = cv2.dilate(
        z,
        np.ascontiguousarray(kernel[r0:r1, c0:c1], dtype=np.uint8),
        anchor=(int(k - c0), int(k - r0)),
        borderType=cv2.BORDER_CONSTANT,
        borderValue=-np.inf,
    )
    return out
