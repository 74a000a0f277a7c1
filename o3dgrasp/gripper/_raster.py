"""The rasterising rules pads (:mod:`.pads`) and body elements (:mod:`.body`) share."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["TIE_SHIFT", "inside_outline"]

#: Pixel centres exactly on an edge are decided as if shifted by this fraction of a pixel
#: along the gripper's +x and +y (the half-open rule), so that a 40 x 20 mm rectangle
#: covers exactly 800 pixels at 1 mm and touching pads never share a pixel.
TIE_SHIFT = 1e-7


def inside_outline(shape, x: np.ndarray, y: np.ndarray, *, circle: bool) -> np.ndarray:
    """Which points (mm) lie inside a circle (``diameter_mm``) or a turned rectangle
    (``width_mm`` along x, ``height_mm`` along y, ``angle_deg``) centred at (``x_mm``,
    ``y_mm``): a pad's or a body element's outline, with half-open edges."""
    dx, dy = x - shape.x_mm, y - shape.y_mm
    if circle:
        return dx * dx + dy * dy < (shape.diameter_mm / 2) ** 2
    c, s = math.cos(math.radians(shape.angle_deg)), math.sin(math.radians(shape.angle_deg))
    u, v = c * dx + s * dy, -s * dx + c * dy
    half_w, half_h = shape.width_mm / 2, shape.height_mm / 2
    return (-half_w <= u) & (u < half_w) & (-half_h <= v) & (v < half_h)
