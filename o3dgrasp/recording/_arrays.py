"""The numbers behind a recording's pictures: colour ranges, grid lines, 2-D positions,
score colours and footprint outlines; numpy only, in mm or pixels as each name says.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ._names import COLOURS, RAW_HEATMAPS

if TYPE_CHECKING:
    from ..results import GripperResult


def cell_edges(center_mm: float, cell_mm: float, length_mm: float) -> np.ndarray:
    """Edges (mm) of grid cells centred on *center_mm* that fall inside ``[0, length_mm]``."""
    first = center_mm - (np.floor(center_mm / cell_mm + 0.5) - 0.5) * cell_mm
    return np.arange(first, length_mm + 1e-9, cell_mm)


def pixel_xy(rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Rerun 2-D positions (x, y) of pixel centres (rows, cols): an image spans [0, W] x [0, H]."""
    return np.stack([np.asarray(cols) + 0.5, np.asarray(rows) + 0.5], axis=-1).reshape(-1, 2)


def max_finite(arrays) -> float:
    """The largest finite value of *arrays* (None entries skipped), or 1 if none is > 0."""
    tops = [float(np.nanmax(a)) for a in arrays if a is not None and np.isfinite(a).any()]
    top = max(tops, default=0.0)
    return top if top > 0 else 1.0


def raw_ranges(r: GripperResult) -> dict[str, tuple[float, float]]:
    """Colour ranges shared by all views of one gripper, so that views compare by eye."""
    out = {name: (0.0, 1.0) for name in RAW_HEATMAPS}
    out["H_o"] = (0.0, float(max(np.count_nonzero(r.footprint), 1)))
    for name in ("H_ow", "H_cog", "roughness_mm"):
        out[name] = (0.0, max_finite([getattr(m, name) for m in r.heatmaps]))
    return out


def score_colours(scores: np.ndarray) -> np.ndarray:
    """RGB (n, 3) uint8 from blue (lowest) to gold (best) by score."""
    if scores.size == 0:
        return np.zeros((0, 3), np.uint8)
    span = float(scores.max() - scores.min())
    t = (scores - scores.min()) / span if span > 0 else np.ones_like(scores)
    lo, hi = np.array(COLOURS["grasp_low"], float), np.array(COLOURS["grasp_high"], float)
    return (lo + t[:, None] * (hi - lo)).round().astype(np.uint8)


def footprint_outlines_mm(footprint: np.ndarray, pixel_size_mm: float) -> list[np.ndarray]:
    """Closed outlines (k, 2) of the footprint b_g in the gripper frame (x, y), mm.

    Traced through the centres of the boundary pixels (``cv2.findContours``), holes included.
    """
    import cv2

    contours, _ = cv2.findContours(
        footprint.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE
    )
    half = footprint.shape[0] // 2
    out = []
    for c in contours:
        # (col, row) -> gripper (x, y): seen from the viewer the gripper frame is mirrored,
        # gripper y = -image y at angle 0 (o3dgrasp.gripper.Gripper.pad_footprints)
        xy = (c[:, 0, :].astype(np.float64) - half) * pixel_size_mm * [1.0, -1.0]
        out.append(np.vstack([xy, xy[:1]]))
    return out


def placed_outlines(
    footprint: np.ndarray, pixel_size_mm: float, poses: np.ndarray, *, scale: float
) -> list[np.ndarray]:
    """The footprint outlines placed at each pose (object_from_tcp), in file units."""
    strips = []
    for xy in footprint_outlines_mm(footprint, pixel_size_mm):
        # p = R @ (x, y, 0) + t, for all grasps and outline points at once.
        pts = (
            poses[:, None, :3, 3]
            + xy[None, :, 0, None] * poses[:, None, :3, 0]
            + xy[None, :, 1, None] * poses[:, None, :3, 1]
        )
        strips.extend(pts * scale)
    return strips
