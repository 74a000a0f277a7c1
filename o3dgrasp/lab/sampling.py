"""Heatmap values at measured points: points into a view's pixel frame, bilinear sampling.

A measured point (object frame, mm) goes into a view's pixel frame with
:meth:`~o3dgrasp.projection.View.object_to_pixel_xy`; pixel ``(row, col)`` holds the value
at its centre ``((col + 0.5) * px, (row + 0.5) * px)`` mm.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np

from .. import _checks
from ..errors import InvalidInputError
from .measurements import Measurements

if TYPE_CHECKING:
    from ..projection import View

__all__ = ["bilinear", "locate"]

logger = logging.getLogger(__name__)

# A z given in a measurement file further than this from the projected surface (and more
# than two pixels) gets a warning: the file may be in another frame or units.
_Z_WARN_MM = 1.0


def bilinear(image: np.ndarray, pixel_xy_mm: np.ndarray, *, pixel_size_mm: float) -> np.ndarray:
    """Bilinear interpolation of an image at pixel-frame points.

    Pixel ``(r, c)`` holds the value at its centre ``((c + 0.5) * px, (r + 0.5) * px)``;
    between centres the four nearest values are blended.  Beyond the outermost centres the
    edge value is held; NaN neighbours are left out and the other weights renormalised.

    Parameters
    ----------
    image : (H, W) float
    pixel_xy_mm : (n, 2) float
        Points ``(x, y)`` in the pixel frame, mm.
    pixel_size_mm : float

    Returns
    -------
    (n,) float64
        NaN where all four neighbours are NaN.

    Examples
    --------
    >>> bilinear(np.array([[0.0, 2.0]]), [[1.0, 0.5]], pixel_size_mm=1.0)
    array([1.])
    """
    pixel_size_mm = _checks.positive("pixel_size_mm", pixel_size_mm)
    image = _checks.array_2d("image", np.asarray(image, dtype=np.float64))
    xy = np.asarray(pixel_xy_mm, dtype=np.float64).reshape(-1, 2)
    h, w = image.shape
    u = xy[:, 0] / pixel_size_mm - 0.5  # fractional column of the pixel centres
    v = xy[:, 1] / pixel_size_mm - 0.5
    c0, r0 = np.floor(u), np.floor(v)
    fu, fv = u - c0, v - r0
    c0, r0 = c0.astype(np.int64), r0.astype(np.int64)
    total = np.zeros(len(xy))
    weight = np.zeros(len(xy))
    for dr, dc, wgt in (
        (0, 0, (1 - fv) * (1 - fu)),
        (0, 1, (1 - fv) * fu),
        (1, 0, fv * (1 - fu)),
        (1, 1, fv * fu),
    ):
        value = image[np.clip(r0 + dr, 0, h - 1), np.clip(c0 + dc, 0, w - 1)]
        ok = ~np.isnan(value)
        total += np.where(ok, wgt * np.where(ok, value, 0.0), 0.0)
        weight += np.where(ok, wgt, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(weight > 0, total / weight, np.nan)


def locate(view: View, measurements: Measurements) -> np.ndarray:
    """Pixel-frame ``(x, y)`` mm of the measured points in *view*, checked to be on the part.

    Without a z column the points are taken as ``(x, y, 0)``, which is only the same point
    when the view looks along the part's z axis (the default top view); other views need z.

    Returns
    -------
    (n, 2) float64

    Raises
    ------
    InvalidInputError
        A point outside the view or off the part (file, line and columns named), or no z
        column where the view needs one.
    """
    xyz = measurements.xyz_mm.copy()
    where = measurements.path
    if not measurements.has_z:
        image_z = view.object_from_pixel[2, :2]  # object z of the image axes
        if np.abs(image_z).max() > 1e-6:
            raise InvalidInputError(
                f"{where}: view {view.name} does not look along the part's z axis, so the "
                "points need a z column"
            )
        xyz[:, 2] = 0.0
    pixel_xy = view.object_to_pixel_xy(xyz)
    px = view.pixel_size_mm
    h, w = view.shape
    inside = (
        (pixel_xy[:, 0] >= 0)
        & (pixel_xy[:, 0] < w * px)
        & (pixel_xy[:, 1] >= 0)
        & (pixel_xy[:, 1] < h * px)
    )
    _fail_first(
        measurements,
        ~inside,
        f"lies outside view {view.name} (the part's extent, {w * px:g} x {h * px:g} mm)",
    )
    cols = np.minimum((pixel_xy[:, 0] // px).astype(np.int64), w - 1)
    rows = np.minimum((pixel_xy[:, 1] // px).astype(np.int64), h - 1)
    _fail_first(
        measurements,
        ~view.mask[rows, cols],
        f"is off the part: no material under it in view {view.name}",
    )
    if measurements.has_z:
        local_z = (xyz - view.object_from_pixel[:3, 3]) @ view.object_from_pixel[:3, 2]
        dz = np.abs(local_z - view.height_mm[rows, cols])
        far = dz > max(_Z_WARN_MM, 2 * px)
        if far.any():
            k = int(np.flatnonzero(far)[0])
            logger.warning(
                "%s:%d: z is %.3g mm from the part's surface in view %s (%d point(s) like "
                "that); is the file in the part's frame and units?",
                where,
                measurements.lines[k],
                dz[k],
                view.name,
                int(far.sum()),
            )
    return pixel_xy


def _fail_first(measurements: Measurements, bad: np.ndarray, what: str) -> None:
    """Raise for the first point marked *bad*, naming its file, line and how many more."""
    if not bad.any():
        return
    k = int(np.flatnonzero(bad)[0])
    x, y, z = measurements.xyz[k]
    point = f"x={x:g}, y={y:g}" + (f", z={z:g}" if measurements.has_z else "")
    more = int(bad.sum()) - 1
    raise InvalidInputError(
        f"{measurements.path}:{measurements.lines[k]}: columns x, y: the point ({point}) {what}"
        + (f" ({more} more point{'s' if more > 1 else ''} too)" if more else "")
    )
