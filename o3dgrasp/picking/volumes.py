"""The gripper as a pick check sees it: points on its pads, and the volume it sweeps.

Gripper frame, mm: origin at the TCP, z along the approach (into the part), so that
material above the contact plane has z < 0.  Heights here are *away* distances, measured
from the contact plane away from the part (``away = -z``), as the gripper file's
``[[body]]`` elements give them.

The volume a grasp must find free is the gripper's body swept along its straight approach:

* a gripper without ``[[body]]`` elements is a cylinder around the approach axis, of its
  outline radius (the farthest contact point), from the contact plane up to the approach
  distance: the body at the grasp and the pads' path from the pre-grasp in one;
* with ``[[body]]`` elements (:mod:`o3dgrasp.gripper.body`: each a cylinder, box or a
  mesh's height band from ``z_min`` to ``z_max``), each element swept from the
  pre-grasp, away distances ``[z_min, z_max + approach]``, and the contact surface's
  outline cylinder from the pre-grasp, ``[0, approach]``.

Both are sampled by rays parallel to the approach, a ring of them on each cylinder's
rim and coarser rings inside (:func:`sweep_rays`).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ..gripper import Gripper

__all__ = [
    "PadSamples",
    "SweepRays",
    "SweptColumns",
    "disc_points",
    "pad_outline_points",
    "pad_samples",
    "sweep_rays",
    "swept_columns",
    "wall_columns",
]

logger = logging.getLogger(__name__)

#: Points sampled on each pad (about).
PAD_SAMPLES = 25
#: Spacing of the rays on a cylinder's rim, and the coarsest spacing inside, mm.
RIM_SPACING_MM = 2.5
INNER_SPACING_MM = 4.0


@dataclass(frozen=True, slots=True)
class PadSamples:
    """Points on a gripper's pads: ``xy (S, 2)`` in the gripper frame (mm), ``pad (S,)``."""

    xy: np.ndarray
    pad: np.ndarray


@dataclass(frozen=True, slots=True)
class SweepRays:
    """Rays along the approach that sample the swept volume (gripper frame, mm).

    Ray ``q`` starts at ``(x, y, -start_mm)`` (``xy[q]``, ``start_mm[q]`` away from the
    contact plane) and runs ``length_mm[q]`` towards the part: a hit before that end is
    a collision.
    """

    xy: np.ndarray
    start_mm: np.ndarray
    length_mm: np.ndarray


def pad_samples(gripper: Gripper) -> PadSamples:
    """About :data:`PAD_SAMPLES` points on each pad: the pad footprints' pixel centres.

    The footprints are rasterised (:meth:`~o3dgrasp.gripper.Gripper.pad_footprints`) at
    the pixel that puts that many pixels on the smallest pad, so that circles,
    rectangles and a mesh gripper's contact faces are all sampled the same way.
    """
    areas = [a for a in gripper.pad_areas_mm2 if a > 0] or [1.0]
    pixel = max(math.sqrt(min(areas) / PAD_SAMPLES), 1e-3)
    masks = gripper.pad_footprints(pixel, 0.0)
    k = masks.shape[1] // 2
    pads, rows, cols = np.nonzero(masks)
    # Image offset (dx, dy) of gripper point (gx, gy) at angle 0: gx = dx, gy = -dy.
    xy = np.stack([(cols - k) * pixel, -(rows - k) * pixel], axis=1).astype(np.float64)
    return PadSamples(xy, pads.astype(np.int64))


def disc_points(radius_mm: float) -> np.ndarray:
    """Points ``(n, 2)`` on a disc: its centre, inner rings, and its rim densely.

    The rim gets a point every :data:`RIM_SPACING_MM` (whatever enters the cylinder from
    the side crosses it); inside, rings about :data:`INNER_SPACING_MM` apart (or a fifth
    of the radius on large discs).
    """
    r = float(radius_mm)
    if r <= 0:
        return np.zeros((1, 2))
    spacing = max(INNER_SPACING_MM, r / 5.0)
    rings = max(1, math.ceil(r / spacing))
    points = [np.zeros((1, 2))]
    for k in range(1, rings + 1):
        radius = r * k / rings
        step = RIM_SPACING_MM if k == rings else spacing
        n = max(6, math.ceil(2 * math.pi * radius / step))
        angle = (np.arange(n) + 0.5 * (k % 2)) * (2 * math.pi / n)
        points.append(radius * np.stack([np.cos(angle), np.sin(angle)], axis=1))
    return np.concatenate(points)


def _body_samples(gripper: Gripper) -> list[tuple[np.ndarray, float, float]] | None:
    """The ``[[body]]`` elements as ray positions ``(n, 2)`` and heights ``(z_min, z_max)``.

    A cylinder is sampled as its disc, a box as the disc around it (conservative), a mesh's
    height band as the disc around the TCP through its farthest point, keeping the points
    on its outline.  None when the gripper has no body (or one of a form this version
    cannot read: then the outline cylinder stands in, with a warning).
    """
    body = getattr(gripper, "body", None)
    if not body:
        return None
    out = []
    for element in body:
        samples = _element_samples(element)
        if samples is None:
            logger.warning(
                "%s: a [[body]] element of an unknown form (%r); checking the gripper's "
                "outline cylinder instead",
                gripper.path,
                getattr(element, "shape", type(element).__name__),
            )
            return None
        out.append(samples)
    return out


def _element_samples(e) -> tuple[np.ndarray, float, float] | None:
    try:
        shape, z0, z1 = e.shape, float(e.z_min_mm), float(e.z_max_mm)
        if shape == "cylinder":
            xy = disc_points(e.diameter_mm / 2) + (e.x_mm, e.y_mm)
        elif shape == "box":
            xy = disc_points(math.hypot(e.width_mm, e.height_mm) / 2) + (e.x_mm, e.y_mm)
        elif shape == "mesh":
            xy = disc_points(e.radius_mm)
            xy = xy[e.contains(xy[:, 0], xy[:, 1])] if hasattr(e, "contains") else xy
        else:
            return None
    except (AttributeError, TypeError, ValueError):
        return None
    return np.asarray(xy, np.float64).reshape(-1, 2), z0, z1


@dataclass(frozen=True, slots=True)
class SweptColumns:
    """The swept volume as columns along the approach (gripper frame, mm): column ``q`` at
    ``xy[q]`` spans the away distances ``near_mm[q]`` to ``far_mm[q]``."""

    xy: np.ndarray
    near_mm: np.ndarray
    far_mm: np.ndarray


def swept_columns(gripper: Gripper, *, approach_mm: float) -> SweptColumns:
    """The volume a grasp with *gripper* sweeps from its pre-grasp to the grasp, as columns:
    the contact surface's outline cylinder ``[0, approach]``, each body element's
    ``[z_min, z_max + approach]``."""
    outline = disc_points(gripper.radius_mm)
    volumes = [(outline, 0.0, approach_mm)]  # the contact surface, from the pre-grasp
    for xy, z0, z1 in _body_samples(gripper) or ():
        volumes.append((xy, z0, z1 + approach_mm))
    return _columns(volumes)


#: Points on a circle pad's outline (the chord error is r (1 - cos(pi / n)): 0.12 % of r).
CIRCLE_OUTLINE_POINTS = 64


def outline_points(
    shape: str, *, x_mm=0.0, y_mm=0.0, diameter_mm=0.0, width_mm=0.0, height_mm=0.0, angle_deg=0.0
) -> np.ndarray:
    """Points ``(n, 2)`` whose convex hull is a circle's (its circumference) or a turned
    rectangle's (its corners): what meets a flat wall first."""
    if shape in ("circle", "cylinder"):
        angle = np.arange(CIRCLE_OUTLINE_POINTS) * (2 * math.pi / CIRCLE_OUTLINE_POINTS)
        ring = np.stack([np.cos(angle), np.sin(angle)], axis=1)
        return ring * (diameter_mm / 2) + (x_mm, y_mm)
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    u = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * (width_mm / 2, height_mm / 2)
    return u @ np.array([[c, s], [-s, c]]) + (x_mm, y_mm)


def pad_outline_points(gripper: Gripper) -> np.ndarray:
    """Points ``(n, 2)`` on the outline of every pad (gripper frame, mm): a circle's
    circumference, a rectangle's corners, a mesh gripper's contact-face corners."""
    if gripper.contact_triangles_mm is not None:
        return np.asarray(gripper.contact_triangles_mm, np.float64).reshape(-1, 2)
    return np.concatenate(
        [
            outline_points(
                p.shape,
                x_mm=p.x_mm,
                y_mm=p.y_mm,
                diameter_mm=p.diameter_mm,
                width_mm=p.width_mm,
                height_mm=p.height_mm,
                angle_deg=p.angle_deg,
            )
            for p in gripper.pads
        ]
    )


def body_outline_points(element) -> np.ndarray:
    """Points ``(n, 2)`` on a ``[[body]]`` element's outline: a cylinder's circumference, a
    box's corners, a mesh band's occupied cells' corners."""
    if element.shape == "mesh":
        i, j = np.nonzero(element.grid)
        x0, y0 = element.grid_origin_mm
        step = element.grid_step_mm
        corners = [(x0 + (j + dj) * step, y0 + (i + di) * step) for di in (0, 1) for dj in (0, 1)]
        return np.concatenate([np.stack(c, axis=1) for c in corners])
    return outline_points(
        element.shape,
        x_mm=element.x_mm,
        y_mm=element.y_mm,
        diameter_mm=element.diameter_mm,
        width_mm=element.width_mm,
        height_mm=element.height_mm,
        angle_deg=element.angle_deg,
    )


def wall_columns(gripper: Gripper, *, approach_mm: float) -> SweptColumns:
    """What must keep clear of a bin's walls, as columns of outline points: the pads' from
    the grasp to the pre-grasp ``[0, approach]``, each body element's ``[z_min, z_max +
    approach]``."""
    volumes = [(pad_outline_points(gripper), 0.0, approach_mm)]
    for e in getattr(gripper, "body", ()):
        volumes.append((body_outline_points(e), e.z_min_mm, e.z_max_mm + approach_mm))
    return _columns(volumes)


def _columns(volumes: list[tuple[np.ndarray, float, float]]) -> SweptColumns:
    volumes = [v for v in volumes if len(v[0])]
    return SweptColumns(
        np.concatenate([xy for xy, _, _ in volumes]),
        np.concatenate([np.full(len(xy), near) for xy, near, _ in volumes]),
        np.concatenate([np.full(len(xy), far) for xy, _, far in volumes]),
    )


def sweep_rays(gripper: Gripper, *, approach_mm: float, clearance_mm: float) -> SweepRays:
    """The rays that sample the volume a grasp with *gripper* must find free.

    Material within *clearance_mm* of the contact plane is the part's own surface under
    the gripper, not a collision: every ray ends there (or at its element's bottom).
    """
    c = swept_columns(gripper, approach_mm=approach_mm)
    end = np.maximum(c.near_mm, clearance_mm)
    keep = c.far_mm > end
    return SweepRays(c.xy[keep], c.far_mm[keep], c.far_mm[keep] - end[keep])
