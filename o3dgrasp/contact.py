"""What a footprint touches: material within the gripper's compliance of the contact height.

The contact rule of every per-pad value (holding, seal, peel) and of the contact-true
overlap H_o at height steps (:mod:`~o3dgrasp.fusion`): a pixel under a pad touches it when
it is on the part and its height lies within the compliance of the anchor's (the contact
point's), so the plate a few millimetres below a rib does not touch a pad on the rib.
Evaluated by a direct gather at chosen anchors (row, col) of one view's image grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Contact", "contact_at", "pad_overlaps_at"]

#: Gather at most this many (anchor, offset) pairs at once, bounding the memory.
_CHUNK_PAIRS = 2**21


@dataclass(frozen=True, slots=True)
class Contact:
    """What n anchors' P pads touch, in pixels of their view (:func:`contact_at`).

    ``pixels`` (n, P) int64 in contact; ``rim_pixels`` (n, P) of them on the pad's rim
    (0 without rims).  With ``towards``: ``offset_sum`` (n, P, 2) float64 the sum of their
    (row, col) offsets from the anchor and ``reach`` (n, P) the largest
    ``offset . towards`` of a contact pixel (-inf where none); zeros without.
    """

    pixels: np.ndarray
    rim_pixels: np.ndarray
    offset_sum: np.ndarray
    reach: np.ndarray


def contact_at(
    mask: np.ndarray,
    pad_footprints: np.ndarray,
    *,
    rows: np.ndarray,
    cols: np.ndarray,
    height_mm: np.ndarray | None = None,
    tolerance_mm: float = np.inf,
    rims: np.ndarray | None = None,
    towards: np.ndarray | None = None,
) -> Contact:
    """Gather each pad's contact at anchors (rows, cols).

    Parameters
    ----------
    mask : (H, W) bool
    pad_footprints : (P, k, k) bool
        The pads, centred on the anchor.
    height_mm : (H, W) float, optional
        With it, a pixel touches only within *tolerance_mm* of the anchor's height.
    rims : (P, k, k) bool, optional
        Each pad's rim (:class:`~o3dgrasp.gripper.AnglePlan`), counted in ``rim_pixels``.
    towards : (n, 2) float, optional
        A unit (row, col) direction per anchor for ``reach``.
    """
    n, n_pads = len(rows), len(pad_footprints)
    k = pad_footprints.shape[1] // 2
    h, w = mask.shape
    # Padding by k on every side lets each offset index the images without bounds checks.
    padded = np.zeros((h + 2 * k, w + 2 * k), bool)
    padded[k : k + h, k : k + w] = mask
    if height_mm is not None:
        heights = np.full(padded.shape, np.nan, np.float32)
        heights[k : k + h, k : k + w] = height_mm
        anchor = height_mm[rows, cols]
    pixels = np.zeros((n, n_pads), np.int64)
    rim_pixels = np.zeros((n, n_pads), np.int64)
    offset_sum = np.zeros((n, n_pads, 2))
    reach = np.zeros((n, n_pads)) if towards is None else np.full((n, n_pads), -np.inf)
    chunk = max(1, _CHUNK_PAIRS // max(int(pad_footprints.sum()), 1))
    for p, fp in enumerate(pad_footprints):
        di, dj = np.nonzero(fp)
        on_rim = rims[p][di, dj] if rims is not None else None
        for start in range(0, n, chunk):
            sl = slice(start, start + chunk)
            r = rows[sl, None] + di[None]
            c = cols[sl, None] + dj[None]
            touching = padded[r, c]
            if height_mm is not None:
                touching &= np.abs(heights[r, c] - anchor[sl, None]) <= tolerance_mm
            pixels[sl, p] = touching.sum(axis=1)
            if on_rim is not None:
                rim_pixels[sl, p] = (touching & on_rim[None]).sum(axis=1)
            if towards is not None:
                offset_sum[sl, p, 0] = touching @ (di - k).astype(np.float64)
                offset_sum[sl, p, 1] = touching @ (dj - k).astype(np.float64)
                along = towards[sl, :1] * (di - k)[None] + towards[sl, 1:] * (dj - k)[None]
                reach[sl, p] = np.where(touching, along, -np.inf).max(axis=1, initial=-np.inf)
    return Contact(pixels, rim_pixels, offset_sum, reach)


def pad_overlaps_at(
    mask: np.ndarray,
    pad_footprints: np.ndarray,
    *,
    rows: np.ndarray,
    cols: np.ndarray,
    height_mm: np.ndarray | None = None,
    tolerance_mm: float = np.inf,
) -> np.ndarray:
    """Pixels in contact under each pad for anchors (rows, cols): (n, P) int64 (see :func:`contact_at`)."""
    return contact_at(
        mask, pad_footprints, rows=rows, cols=cols, height_mm=height_mm, tolerance_mm=tolerance_mm
    ).pixels
