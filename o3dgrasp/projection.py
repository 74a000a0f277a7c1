"""Orthographic depth projections of the part from six sides (paper 3.1).

An Open3D ``RaycastingScene`` casts one ray per pixel centre.  For a view named ``+z``
the viewer sits on the +z side of the part's frame and rays travel along -z.  Each view
has its own pixel frame: x along the image columns, y along the rows, z towards the
viewer (the view axis), origin at the corner of the part's extent, so that a pixel
``(row, col)`` with height ``h`` is the point ``((col + 0.5) * px, (row + 0.5) * px, h)``
and ``object_from_pixel`` maps it into the object frame (the file's axes, mm).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

import cv2
import numpy as np

from .errors import InvalidInputError
from .frames import principal_frame, world_frame
from .part import Part
from .settings import VIEW_NAMES

__all__ = ["VIEW_NAMES", "View", "apply_seen_rule", "project_part", "view_frame", "view_slug"]

# Image x axis of each view, in the part frame; image y = view axis x image x (right-handed).
_IMAGE_X = {"z": np.array([1.0, 0, 0]), "x": np.array([0, 1.0, 0]), "y": np.array([1.0, 0, 0])}
_MARGIN_MM = 1.0
# Neighbouring pixels more than this apart in height straddle a step (_resolve_steps)...
_STEP_MM = 0.5
# ... if the pixel centre's height is one of its quarter points' (a step, not a slope).
_ON_LEVEL_MM = 1e-3


@dataclass(frozen=True, slots=True)
class View:
    """One orthographic projection of the part.

    Attributes
    ----------
    name : str
        ``+z``, ``-z``, ``+x``, ``-x``, ``+y`` or ``-y``: the side the viewer is on, in
        the frame the views are taken in (the part's principal frame, or the file's axes).
    direction : (3,) float64
        Unit ray direction in the object frame (the viewer looks along it).
    object_from_pixel : (4, 4) float64
        Rigid transform from the pixel frame (mm) to the object frame (mm).
    pixel_size_mm : float
    height_mm : (H, W) float32
        Height of the first surface hit above the part's lowest point along the view
        axis; NaN where the ray misses.
    mask : (H, W) bool
        b_w of the paper: True where the ray hits the part.
    normals : (H, W, 3) float32
        Unit face normal at each hit, object frame, facing the viewer; 0 on a miss.
    kept : bool
        False if discarded by the valid-pixel rule; ``reason`` then says why.
    """

    name: str
    direction: np.ndarray
    object_from_pixel: np.ndarray
    pixel_size_mm: float
    height_mm: np.ndarray
    mask: np.ndarray
    normals: np.ndarray
    kept: bool = True
    reason: str = ""

    @property
    def shape(self) -> tuple[int, int]:
        return self.mask.shape

    @property
    def valid_pixels(self) -> int:
        return int(np.count_nonzero(self.mask))

    def pixel_to_object(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Object-frame points (n, 3) mm of the surface at pixels (rows, cols)."""
        px = self.pixel_size_mm
        p = np.stack(
            [
                (np.asarray(cols) + 0.5) * px,
                (np.asarray(rows) + 0.5) * px,
                self.height_mm[rows, cols],
            ],
            axis=-1,
        ).astype(np.float64)
        return p @ self.object_from_pixel[:3, :3].T + self.object_from_pixel[:3, 3]

    def object_to_pixel_xy(self, points_mm: np.ndarray) -> np.ndarray:
        """Pixel-frame (x, y) in mm of object-frame points (n, 3)."""
        r, t = self.object_from_pixel[:3, :3], self.object_from_pixel[:3, 3]
        return ((np.asarray(points_mm, dtype=np.float64) - t) @ r)[..., :2]


def view_frame(part: Part, view_axes: str = "principal") -> np.ndarray:
    """``object_from_frame`` of the frame the six views are taken in (4, 4), mm."""
    if view_axes == "world":
        return world_frame(part.center_of_gravity_mm)
    frame = principal_frame(
        part.vertices_mm,
        part.triangles,
        part.center_of_gravity_mm,
        plane_normals=getattr(part, "plane_normals", None),
    )
    if part.seen_from is not None and frame[:3, 2] @ part.seen_from < 0:
        # A one-sided scan is a sheet with no thickness, so the centre of gravity cannot
        # tell its sides apart: the sensor's side is the top (+z), turned about x.
        frame[:3, 1:3] *= -1.0
    return frame


def project_part(
    part: Part,
    *,
    pixel_size_mm: float = 1.0,
    view_axes: str = "principal",
    min_view_fraction: float = 0.6,
    max_view_pixels: int | None = None,
) -> tuple[View, ...]:
    """Project *part* from its six sides.

    Parameters
    ----------
    part : Part
    pixel_size_mm : float
        Pixel edge; pixel centres sit at half-pixel offsets from the corner of the part's
        extent, so a face covers as many pixels as its area in pixels.
    view_axes : {"principal", "world"}
        Take the views along the part's principal axes or the file's own axes.
    min_view_fraction : float
        Views with fewer valid pixels than this fraction of the largest view's count
        are marked ``kept=False`` (paper 3.1, 60 %).
    max_view_pixels : int, optional
        Refuse, before casting, a part whose largest view would have more pixels (the
        pipeline passes what fits in memory, :func:`o3dgrasp.fusion.view_pixels_that_fit`).

    Returns
    -------
    tuple of View
        In the order of :data:`VIEW_NAMES`.
    """
    from ._open3d import import_open3d

    o3d = import_open3d()
    object_from_frame = view_frame(part, view_axes)
    rotation = object_from_frame[:3, :3]
    # Rays are cast in the view frame, centred on the centre of gravity: small float32
    # coordinates keep hits precise for parts far from the file's origin.
    local = (part.vertices_mm - object_from_frame[:3, 3]) @ rotation
    lo, hi = local.min(axis=0), local.max(axis=0)
    _check_image_size(part, hi - lo, pixel_size_mm, limit=max_view_pixels)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(local.astype(np.float32), part.triangles.astype(np.uint32))

    result = []
    for name in VIEW_NAMES:
        axis_index = "xyz".index(name[1])
        view_axis = np.zeros(3)
        view_axis[axis_index] = 1.0 if name[0] == "+" else -1.0
        image_x = _IMAGE_X[name[1]]
        image_y = np.cross(view_axis, image_x)
        basis = np.stack([image_x, image_y, view_axis], axis=1)  # frame_from_pixel rotation
        lo_p, hi_p = _extent(lo, hi, basis)
        cols = _pixel_count(hi_p[0] - lo_p[0], pixel_size_mm)
        rows = _pixel_count(hi_p[1] - lo_p[1], pixel_size_mm)
        xs = lo_p[0] + (np.arange(cols) + 0.5) * pixel_size_mm
        ys = lo_p[1] + (np.arange(rows) + 0.5) * pixel_size_mm
        start = hi_p[2] + _MARGIN_MM
        origins = xs[None, :, None] * image_x + ys[:, None, None] * image_y + start * view_axis
        cast = _caster(o3d, scene, view_axis=view_axis, start=start, floor=lo_p[2])
        height, n_local = cast(origins)
        mask = np.isfinite(height)
        rays = _Rays(origins, image_x, image_y, float(pixel_size_mm), cast)
        _resolve_steps(height, n_local, mask, rays=rays)
        height = height.astype(np.float32)
        normals = np.where(mask[..., None], n_local @ rotation.T, 0.0).astype(np.float32)
        frame_from_pixel = np.eye(4)
        frame_from_pixel[:3, :3] = basis
        frame_from_pixel[:3, 3] = basis @ lo_p
        result.append(
            View(
                name=name,
                direction=-(rotation @ view_axis),
                object_from_pixel=object_from_frame @ frame_from_pixel,
                pixel_size_mm=float(pixel_size_mm),
                height_mm=height,
                mask=mask,
                normals=normals,
            )
        )
    if not any(v.valid_pixels for v in result):
        advice = (
            "if the file is in metres, pass --units m"
            if part.probably_metres
            else "use a smaller --pixel-size"
        )
        raise InvalidInputError(
            f"{part.path}: at {pixel_size_mm:g} mm pixels no ray hits the part "
            f"({_size_text(part, hi - lo)}): {advice}"
        )
    result = _apply_view_rule(result, min_view_fraction)
    if part.seen_from is not None:
        result = apply_seen_rule(result, part.seen_from)
    return tuple(result)


def _caster(o3d, scene, *, view_axis: np.ndarray, start: float, floor: float):
    """Cast rays along -*view_axis* from *origins* (..., 3) in the plane at *start*.

    The function returned gives heights above *floor* (NaN where a ray misses) and the
    hit faces' normals turned towards the viewer, both float64.
    """

    def cast(origins: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        rays = np.empty(origins.shape[:-1] + (6,), np.float32)
        rays[..., :3] = origins
        rays[..., 3:] = -view_axis
        hit = scene.cast_rays(o3d.core.Tensor(rays))
        t = hit["t_hit"].numpy().astype(np.float64)
        height = np.where(np.isfinite(t), (start - t) - floor, np.nan)
        n = hit["primitive_normals"].numpy().astype(np.float64)
        return height, np.where((n @ view_axis)[..., None] < 0, -n, n)

    return cast


@dataclass(frozen=True, slots=True)
class _Rays:
    """How one view casts: the pixel-centre ray origins (H, W, 3), the image axes and the
    pixel size that place a pixel's quarter points, and the caster of :func:`_caster`."""

    origins: np.ndarray
    image_x: np.ndarray
    image_y: np.ndarray
    pixel_size_mm: float
    cast: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def _resolve_steps(
    height: np.ndarray, normals: np.ndarray, mask: np.ndarray, *, rays: _Rays
) -> None:
    """Pixels a step crosses show its upper level when two of their quarter points do.

    A ray through the pixel centre decides which side of a step the pixel is on.  When
    the step runs through the centre itself (a 1.5 mm sheet's edge 6.5 mm from the part's
    edge, at 1 mm pixels) that is the ray caster's rounding: a change of the part by a
    fraction of a micrometre flips a whole row.  So at every pixel next to a step the
    four quarter-pixel points (+-1/4, +-1/4) are cast too; if they see two levels and the
    centre lies on one of them (a step, not a slope), the pixel takes the level of the
    second-highest point: the upper level whenever it covers a quarter of the pixel or
    more (across the step), whatever the rounding at the centre.  Done in place, in
    *height* and *normals*.
    """
    h = np.where(mask, height, np.nan)
    near = np.zeros(mask.shape, bool)
    for axis in (0, 1):
        with np.errstate(invalid="ignore"):
            jump = np.abs(np.diff(h, axis=axis)) > _STEP_MM  # False where either is NaN
        lead = [slice(None)] * 2
        lead[axis] = slice(None, -1)
        trail = [slice(None)] * 2
        trail[axis] = slice(1, None)
        near[tuple(lead)] |= jump
        near[tuple(trail)] |= jump
    # and their 8 neighbours: a step's corner may reach into a pixel diagonally
    near = cv2.dilate(near.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool) & mask
    rows, cols = np.nonzero(near)
    if not len(rows):
        return
    quarter = 0.25 * rays.pixel_size_mm
    offsets = np.array([(-1, -1), (1, -1), (-1, 1), (1, 1)], np.float64) * quarter
    points = (
        rays.origins[rows, cols][:, None, :].astype(np.float64)
        + offsets[None, :, :1] * rays.image_x
        + offsets[None, :, 1:] * rays.image_y
    )
    sub_h, sub_n = rays.cast(points)  # (n, 4), (n, 4, 3)
    hits = np.isfinite(sub_h)
    z = np.where(hits, sub_h, -np.inf)
    second = np.argsort(-z, axis=1, kind="stable")[:, 1]  # the second-highest quarter point
    index = np.arange(len(rows))
    level = z[index, second]
    spread = z.max(axis=1) - np.where(hits, sub_h, np.inf).min(axis=1)
    with np.errstate(invalid="ignore"):  # -inf - -inf where fewer than two points hit
        on_level = (np.abs(z - h[rows, cols][:, None]) < _ON_LEVEL_MM).any(axis=1)
        same = np.abs(z - level[:, None]) < 0.5 * _STEP_MM
        step = (hits.sum(axis=1) >= 2) & (spread > _STEP_MM) & on_level
    k = index[step]
    height[rows[k], cols[k]] = (np.where(same, z, 0.0).sum(axis=1) / same.sum(axis=1).clip(1))[k]
    normals[rows[k], cols[k]] = sub_n[k, second[k]]


def _check_image_size(
    part: Part, size_mm: np.ndarray, pixel_size_mm: float, *, limit: int | None
) -> None:
    """Refuse a part whose largest view would exceed *limit* pixels (None: no limit)."""
    a, b = sorted((float(x) for x in size_mm), reverse=True)[:2]
    pixels = _pixel_count(a, pixel_size_mm) * _pixel_count(b, pixel_size_mm)
    if limit is not None and pixels > limit:
        needed = math.ceil(math.sqrt(a * b / limit) * 10.0) / 10.0
        raise InvalidInputError(
            f"{part.path}: the part is {_size_text(part, size_mm)}, so at {pixel_size_mm:g} mm "
            f"pixels its largest view would have {pixels:,} pixels, more than this run fits "
            f"in the memory available ({limit:,}): check --units, or use --pixel-size "
            f"{needed:g} or more"
        )


def _size_text(part: Part, size_mm: np.ndarray) -> str:
    dims = " x ".join(f"{float(x):.4g}" for x in sorted(size_mm, reverse=True))
    return f"{dims} mm, read as {part.units}"


def _extent(lo: np.ndarray, hi: np.ndarray, basis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Min and max of the part's box along the pixel axes (the basis only permutes/flips)."""
    a, b = lo @ basis, hi @ basis
    return np.minimum(a, b), np.maximum(a, b)


def _pixel_count(length_mm: float, pixel_size_mm: float) -> int:
    # The tolerance keeps an exact multiple (300 mm at 1 mm) from gaining an empty column.
    return max(1, math.ceil(length_mm / pixel_size_mm - 1e-9))


def _apply_view_rule(views: list[View], min_fraction: float) -> list[View]:
    largest = max(v.valid_pixels for v in views)
    out = []
    for v in views:
        if largest == 0 or v.valid_pixels < min_fraction * largest:
            reason = f"{v.valid_pixels} valid pixels < {min_fraction:.0%} of the largest view's {largest}"
            v = replace(v, kept=False, reason=reason)
        out.append(v)
    return out


def apply_seen_rule(views, seen_from: np.ndarray) -> list[View]:
    """Keep only the view that looks at a one-sided scan from its sensor's side.

    The other views show the back of the scanned skin or walls inferred between its
    steps, never surfaces the sensor saw, so grasps there would be guesses.
    :func:`project_part` applies it to a part with :attr:`~o3dgrasp.part.Part.seen_from`;
    it is public so that a CAD part can be run as a one-sided scan sees it.

    Parameters
    ----------
    views : sequence of View
    seen_from : (3,) float
        From the part towards the sensor, object frame (need not be unit length).

    Returns
    -------
    list of View
        The same views; every kept one but the view facing *seen_from* most (the
        largest ``-direction @ seen_from``) is marked ``kept=False`` with a reason.
    """
    facing = [float(-v.direction @ seen_from) for v in views]
    best = int(np.argmax(facing))
    out = []
    for i, v in enumerate(views):
        if i != best and v.kept:
            v = replace(
                v,
                kept=False,
                reason=f"not seen by the one-sided scan (seen from {views[best].name})",
            )
        out.append(v)
    return out


def view_slug(name: str) -> str:
    """A view's name in paths: ``"+z"`` -> ``"z_pos"``, ``"-x"`` -> ``"x_neg"``.

    The one spelling of a view outside its own name (a ``+`` would need escaping in a Rerun
    entity path); recordings use it, so changing it changes their entity paths.
    """
    return f"{name[1]}_{'pos' if name[0] == '+' else 'neg'}"
