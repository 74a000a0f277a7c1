"""The sample and test parts: exact, watertight meshes of sheet-metal workpieces.

Every builder returns ``(vertices_mm, triangles)`` as the builders of
:mod:`~o3dgrasp.testing.meshes` do: (N, 3) float64 mm and (M, 3) int64, closed and outward
oriented.  ``tools/make_samples.py`` writes each with its default arguments as
``samples/parts/*.stl``.

Frames (right-handed, millimetres):

* flat parts (:func:`plate_with_holes`, :func:`rect_plate_with_slots`,
  :func:`narrow_strip`) span ``[0, w] x [0, h]`` in x, y and ``[0, t]`` in z: the
  bottom face lies on z = 0 and hole or slot positions are given in that frame;
* :func:`hexagon_plate` is centred on the origin in x, y (flats parallel to the x
  axis) with z in ``[0, t]``;
* bent parts (:func:`l_bracket`, :func:`ribbed_plate`, :func:`card_guide`) are
  profiles in the x-z plane extruded along +y from y = 0 to y = length
  (:func:`~o3dgrasp.testing.meshes.extrude_profile`).

All but :func:`narrow_strip` extrude a polygon, which needs mapbox-earcut
(``pip install 'o3dgrasp[testing]'``).
"""

from __future__ import annotations

import numpy as np

from .. import _checks
from ..errors import InvalidInputError
from .meshes import (
    Mesh,
    box,
    circle,
    extrude_polygon,
    extrude_profile,
    positive_vector,
    rectangle,
    stadium,
)

__all__ = [
    "DEFAULT_HEXAGON_HOLES",
    "DEFAULT_PLATE_HOLES",
    "DEFAULT_SLOTS",
    "card_guide",
    "hexagon_plate",
    "l_bracket",
    "narrow_strip",
    "plate_with_holes",
    "rect_plate_with_slots",
    "ribbed_plate",
]

#: Holes ``(x_mm, y_mm, diameter_mm)`` of the default 300 x 200 benchmark plate:
#: six holes of 10 to 40 mm placed without any mirror or rotational symmetry.
DEFAULT_PLATE_HOLES: tuple[tuple[float, float, float], ...] = (
    (55.0, 60.0, 30.0),
    (140.0, 125.0, 40.0),
    (235.0, 55.0, 20.0),
    (90.0, 165.0, 12.0),
    (250.0, 150.0, 25.0),
    (185.0, 35.0, 10.0),
)

#: Holes ``(x_mm, y_mm, diameter_mm)`` of the default hexagon plate (origin at its
#: centre): a central 30 mm hole and three small ones, not symmetric.
DEFAULT_HEXAGON_HOLES: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, 30.0),
    (38.0, 0.0, 8.0),
    (-19.0, 33.0, 8.0),
    (-19.0, -33.0, 12.0),
)

#: Slots ``(x_center_mm, y_center_mm, length_mm, width_mm)`` of the default
#: 200 x 120 slotted plate: two long slots along x (length includes the round ends).
DEFAULT_SLOTS: tuple[tuple[float, float, float, float], ...] = (
    (100.0, 38.0, 140.0, 12.0),
    (100.0, 82.0, 140.0, 12.0),
)


def _circle_holes(holes, *, segments: int) -> list[np.ndarray]:
    """Round holes ``(x_mm, y_mm, diameter_mm)`` as ``segments``-gons."""
    rings = []
    for i, hole in enumerate(holes):
        x, y, diameter = _checks.vector(f"holes[{i}] (x_mm, y_mm, diameter_mm)", hole, 3)
        diameter = _checks.positive(f"holes[{i}] diameter", diameter)
        rings.append(circle((x, y), diameter, segments=segments))
    return rings


def plate_with_holes(
    size_xy=(300.0, 200.0),
    *,
    thickness_mm: float = 2.0,
    holes=DEFAULT_PLATE_HOLES,
    segments: int = 64,
) -> Mesh:
    """A rectangular sheet with round holes (the 300 x 200 x 2 benchmark part).

    Parameters
    ----------
    size_xy : (2,) float, optional
        Width and height in mm: the plate spans ``[0, w] x [0, h]``, z in ``[0, t]``.
    thickness_mm : float, optional
        Sheet thickness.
    holes : sequence of (x_mm, y_mm, diameter_mm), optional
        Round holes in plate coordinates; the default is :data:`DEFAULT_PLATE_HOLES`
        (six holes of 10-40 mm without mirror symmetry).  Each hole is a regular
        ``segments``-gon inscribed in its circle.
    segments : int, optional
        Corners per hole.

    Returns
    -------
    vertices_mm : (N, 3) float64
    triangles : (M, 3) int64
    """
    s = positive_vector("size_xy", size_xy, 2)
    outer = rectangle(0.5 * s, s)
    return extrude_polygon(
        outer, _circle_holes(holes, segments=segments), thickness_mm=thickness_mm
    )


def hexagon_plate(
    *,
    across_flats_mm: float = 120.0,
    thickness_mm: float = 2.0,
    holes=DEFAULT_HEXAGON_HOLES,
    segments: int = 64,
) -> Mesh:
    """A regular hexagonal sheet with a central hole and a few small ones.

    Parameters
    ----------
    across_flats_mm : float, optional
        Distance between opposite edges (the y extent); corners lie on the x axis, so
        the x extent is ``across_flats_mm / cos(30 deg)``.
    thickness_mm : float, optional
        Sheet thickness; z in ``[0, t]``.
    holes : sequence of (x_mm, y_mm, diameter_mm), optional
        Round holes relative to the hexagon centre (the origin); the default is
        :data:`DEFAULT_HEXAGON_HOLES`.
    segments : int, optional
        Corners per hole.

    Returns
    -------
    vertices_mm : (N, 3) float64
    triangles : (M, 3) int64
    """
    af = _checks.positive("across_flats_mm", across_flats_mm)
    r = af / np.sqrt(3.0)  # circumradius = across corners / 2
    angle = np.pi / 3.0 * np.arange(6)
    outer = r * np.column_stack([np.cos(angle), np.sin(angle)])
    return extrude_polygon(
        outer, _circle_holes(holes, segments=segments), thickness_mm=thickness_mm
    )


def rect_plate_with_slots(
    size_xy=(200.0, 120.0),
    *,
    thickness_mm: float = 2.0,
    slots=DEFAULT_SLOTS,
    rounded: bool = True,
    segments: int = 64,
) -> Mesh:
    """A rectangular sheet with long slots along x.

    Parameters
    ----------
    size_xy : (2,) float, optional
        Width and height in mm: the plate spans ``[0, w] x [0, h]``, z in ``[0, t]``.
    thickness_mm : float, optional
        Sheet thickness.
    slots : sequence of (x_center_mm, y_center_mm, length_mm, width_mm), optional
        Slots along x; ``length_mm`` is the overall length including round ends.  The
        default is :data:`DEFAULT_SLOTS` (two 140 x 12 mm slots).
    rounded : bool, optional
        Round slot ends (a stadium, ``segments`` corners per full circle) if true,
        otherwise rectangular slots.
    segments : int, optional
        Corners per full circle of the slot ends.

    Returns
    -------
    vertices_mm : (N, 3) float64
    triangles : (M, 3) int64
    """
    s = positive_vector("size_xy", size_xy, 2)
    rings = []
    for i, slot in enumerate(slots):
        cx, cy, length, width = _checks.vector(f"slots[{i}] (x, y, length_mm, width_mm)", slot, 4)
        if rounded:
            rings.append(stadium((cx, cy), length_mm=length, width_mm=width, segments=segments))
        else:
            rings.append(rectangle((cx, cy), (length, width)))
    return extrude_polygon(rectangle(0.5 * s, s), rings, thickness_mm=thickness_mm)


def l_bracket(
    *,
    length_mm: float = 150.0,
    base_mm: float = 80.0,
    flange_mm: float = 50.0,
    thickness_mm: float = 3.0,
) -> Mesh:
    """An L-shaped bent bracket.

    The base lies along +x (x in ``[0, base]``, z in ``[0, t]``), the flange stands up
    along +z at x in ``[0, t]`` up to z = flange; extruded along y in ``[0, length]``.
    Sharp (unradiused) bend.

    Parameters
    ----------
    length_mm, base_mm, flange_mm, thickness_mm : float, optional
        Dimensions in mm; ``thickness_mm`` must be smaller than ``base_mm`` and
        ``flange_mm``.

    Returns
    -------
    vertices_mm : (N, 3) float64
    triangles : (M, 3) int64
    """
    t = _checks.positive("thickness_mm", thickness_mm)
    b = _checks.positive("base_mm", base_mm)
    f = _checks.positive("flange_mm", flange_mm)
    if t >= b or t >= f:
        raise InvalidInputError(
            f"thickness_mm ({t}) must be smaller than base_mm ({b}) and flange_mm ({f})"
        )
    profile = [(0.0, 0.0), (b, 0.0), (b, t), (t, t), (t, f), (0.0, f)]
    return extrude_profile(profile, length_mm=length_mm)


def ribbed_plate(
    *,
    size_xy=(200.0, 150.0),
    thickness_mm: float = 2.0,
    rib_height_mm: float = 6.0,
    rib_width_mm: float = 4.0,
    rib_positions_mm=(50.0, 100.0, 150.0),
) -> Mesh:
    """A sheet with straight ribs running along y on its top face.

    Parameters
    ----------
    size_xy : (2,) float, optional
        Plate width (x) and length (y): x in ``[0, w]``, y in ``[0, h]``, the sheet z
        in ``[0, t]`` and the ribs up to ``t + rib_height_mm``.
    thickness_mm, rib_height_mm, rib_width_mm : float, optional
        Sheet thickness, rib height above the sheet and rib width, in mm.
    rib_positions_mm : sequence of float, optional
        x of each rib centre; ribs must lie on the plate and not overlap.

    Returns
    -------
    vertices_mm : (N, 3) float64
    triangles : (M, 3) int64
    """
    w, length = positive_vector("size_xy", size_xy, 2)
    t = _checks.positive("thickness_mm", thickness_mm)
    rh = _checks.positive("rib_height_mm", rib_height_mm)
    rw = _checks.positive("rib_width_mm", rib_width_mm)
    xs = np.sort(np.asarray(rib_positions_mm, dtype=np.float64).reshape(-1))
    if not np.all(np.isfinite(xs)):
        raise InvalidInputError("rib_positions_mm must be finite")
    if len(xs) and (xs[0] - 0.5 * rw < 0 or xs[-1] + 0.5 * rw > w):
        raise InvalidInputError("rib_positions_mm: every rib must lie on the plate")
    if np.any(np.diff(xs) <= rw):
        raise InvalidInputError("rib_positions_mm: ribs overlap or touch")
    top = []  # along the top from x = w back to x = 0
    for x in xs[::-1]:
        x0, x1 = x - 0.5 * rw, x + 0.5 * rw
        top += [(x1, t), (x1, t + rh), (x0, t + rh), (x0, t)]
    profile = [(0.0, 0.0), (w, 0.0), (w, t), *top, (0.0, t)]
    return extrude_profile(profile, length_mm=length)


def card_guide(
    *,
    length_mm: float = 256.0,
    width_mm: float = 55.0,
    height_mm: float = 18.0,
    thickness_mm: float = 1.5,
    lip_mm: float = 5.0,
) -> Mesh:
    """A bent sheet-metal channel: U profile with short outward lips on its walls.

    The profile (x-z plane) is a base on z = 0 spanning x in ``[lip, width - lip]``,
    two side walls up to z = height, and at their tops lips turned outward to x = 0
    and x = width; extruded along y in ``[0, length]``.  The bounding box is
    therefore exactly ``width x length x height`` (x, y, z); the base itself is
    ``width - 2 lip`` wide.

    Parameters
    ----------
    length_mm, width_mm, height_mm, thickness_mm : float, optional
        Overall dimensions and sheet thickness in mm.
    lip_mm : float, optional
        How far each lip sticks out beyond the outer face of its wall.

    Returns
    -------
    vertices_mm : (N, 3) float64
    triangles : (M, 3) int64
    """
    w = _checks.positive("width_mm", width_mm)
    h = _checks.positive("height_mm", height_mm)
    t = _checks.positive("thickness_mm", thickness_mm)
    lip = _checks.positive("lip_mm", lip_mm)
    if w - 2 * lip <= 2 * t:
        raise InvalidInputError(
            f"width_mm ({w}) must exceed 2 lip_mm + 2 thickness_mm ({2 * lip + 2 * t})"
        )
    if h <= 2 * t:
        raise InvalidInputError(f"height_mm ({h}) must exceed 2 thickness_mm ({2 * t})")
    profile = [
        (lip, 0.0),
        (w - lip, 0.0),
        (w - lip, h - t),
        (w, h - t),
        (w, h),
        (w - lip - t, h),
        (w - lip - t, t),
        (lip + t, t),
        (lip + t, h),
        (0.0, h),
        (0.0, h - t),
        (lip, h - t),
    ]
    return extrude_profile(profile, length_mm=length_mm)


def narrow_strip(*, size_xy=(300.0, 25.0), thickness_mm: float = 2.0) -> Mesh:
    """A long, narrow flat strip spanning ``[0, w] x [0, h] x [0, t]``.

    Parameters
    ----------
    size_xy : (2,) float, optional
        Length (x) and width (y) in mm.
    thickness_mm : float, optional
        Sheet thickness.

    Returns
    -------
    vertices_mm : (8, 3) float64
    triangles : (12, 3) int64
    """
    s = positive_vector("size_xy", size_xy, 2)
    t = _checks.positive("thickness_mm", thickness_mm)
    size = np.array([s[0], s[1], t])
    return box(size, center=0.5 * size)
