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
* :func:`notched_plate` spans ``[0, w] x [0, h]`` less its notch; :func:`washer` is
  centred on the origin in x, y, z in ``[0, t]``;
* bent parts (:func:`l_bracket`, :func:`z_bracket`, :func:`u_channel`,
  :func:`ribbed_plate`, :func:`card_guide`) are profiles in the x-z plane extruded along
  +y from y = 0 to y = length (:func:`~o3dgrasp.testing.meshes.extrude_profile`).

The sheet-metal shapes of the bin scenes (:mod:`~o3dgrasp.testing.sheet_bins`) add
:func:`z_bracket` (bent twice), :func:`u_channel`, :func:`notched_plate` (no symmetry at
all: a corner notch and two holes of different sizes) and :func:`washer` (continuous
symmetry about its axis, up to its polygon's corners).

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
    "DEFAULT_NOTCHED_HOLES",
    "DEFAULT_PLATE_HOLES",
    "DEFAULT_SLOTS",
    "card_guide",
    "hexagon_plate",
    "l_bracket",
    "narrow_strip",
    "notched_plate",
    "plate_with_holes",
    "rect_plate_with_slots",
    "ribbed_plate",
    "u_channel",
    "washer",
    "z_bracket",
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


def z_bracket(
    *,
    length_mm: float = 120.0,
    bottom_mm: float = 60.0,
    top_mm: float = 40.0,
    height_mm: float = 45.0,
    thickness_mm: float = 2.5,
) -> Mesh:
    """A Z-bracket: a sheet bent twice, flanges pointing opposite ways.

    The bottom flange lies on z in ``[0, t]`` for x in ``[0, bottom]``; the web stands up
    at x in ``[bottom - t, bottom]`` to z = height; the top flange runs on at z in
    ``[height - t, height]`` to x = ``bottom - t + top``.  Extruded along y in
    ``[0, length]``; sharp (unradiused) bends.  With ``bottom_mm != top_mm`` the part has
    no symmetry that maps it onto itself (it rests on either flange, distinguishably).

    Parameters
    ----------
    length_mm, bottom_mm, top_mm, height_mm, thickness_mm : float, optional
        Dimensions in mm; flanges and height must exceed twice the thickness.

    Returns
    -------
    vertices_mm : (N, 3) float64
    triangles : (M, 3) int64
    """
    t = _checks.positive("thickness_mm", thickness_mm)
    b = _checks.positive("bottom_mm", bottom_mm)
    f = _checks.positive("top_mm", top_mm)
    h = _checks.positive("height_mm", height_mm)
    if min(b, f, h) <= 2 * t:
        raise InvalidInputError(
            f"bottom_mm ({b}), top_mm ({f}) and height_mm ({h}) must exceed "
            f"2 thickness_mm ({2 * t})"
        )
    end = b - t + f
    profile = [
        (0.0, 0.0),
        (b, 0.0),
        (b, h - t),
        (end, h - t),
        (end, h),
        (b - t, h),
        (b - t, t),
        (0.0, t),
    ]
    return extrude_profile(profile, length_mm=length_mm)


def u_channel(
    *,
    length_mm: float = 180.0,
    width_mm: float = 60.0,
    height_mm: float = 30.0,
    thickness_mm: float = 2.0,
) -> Mesh:
    """A U-channel: a base on z in ``[0, t]`` spanning x in ``[0, width]`` and two walls up
    to z = height at its edges; extruded along y in ``[0, length]``, sharp bends.

    Mirror symmetric (x about ``width / 2``, y about ``length / 2``), so half a turn about
    the z axis through its centre maps it onto itself.

    Parameters
    ----------
    length_mm, width_mm, height_mm, thickness_mm : float, optional
        Dimensions in mm; width and height must exceed twice the thickness.

    Returns
    -------
    vertices_mm : (N, 3) float64
    triangles : (M, 3) int64
    """
    t = _checks.positive("thickness_mm", thickness_mm)
    w = _checks.positive("width_mm", width_mm)
    h = _checks.positive("height_mm", height_mm)
    if min(w, h) <= 2 * t:
        raise InvalidInputError(
            f"width_mm ({w}) and height_mm ({h}) must exceed 2 thickness_mm ({2 * t})"
        )
    profile = [(0.0, 0.0), (w, 0.0), (w, h), (w - t, h), (w - t, t), (t, t), (t, h), (0.0, h)]
    return extrude_profile(profile, length_mm=length_mm)


#: Holes ``(x_mm, y_mm, diameter_mm)`` of the default notched plate: two sizes.
DEFAULT_NOTCHED_HOLES: tuple[tuple[float, float, float], ...] = (
    (40.0, 35.0, 22.0),
    (100.0, 62.0, 10.0),
)


def notched_plate(
    size_xy=(160.0, 100.0),
    *,
    notch_xy=(45.0, 30.0),
    thickness_mm: float = 2.0,
    holes=DEFAULT_NOTCHED_HOLES,
    segments: int = 48,
) -> Mesh:
    """A rectangular sheet with a rectangular notch cut from its ``(w, h)`` corner and round
    holes: no rotation or mirror maps it onto itself (so an upside-down instance is
    distinguishable from one the right way up).

    Parameters
    ----------
    size_xy : (2,) float, optional
        Width and height in mm: the plate spans ``[0, w] x [0, h]``, z in ``[0, t]``.
    notch_xy : (2,) float, optional
        Notch width and height, cut from the corner at ``(w, h)``.
    thickness_mm : float, optional
        Sheet thickness.
    holes : sequence of (x_mm, y_mm, diameter_mm), optional
        Round holes in plate coordinates (default :data:`DEFAULT_NOTCHED_HOLES`).
    segments : int, optional
        Corners per hole.

    Returns
    -------
    vertices_mm : (N, 3) float64
    triangles : (M, 3) int64
    """
    w, h = positive_vector("size_xy", size_xy, 2)
    nx, ny = positive_vector("notch_xy", notch_xy, 2)
    if nx >= w or ny >= h:
        raise InvalidInputError(f"notch_xy ({nx}, {ny}) must be smaller than size_xy ({w}, {h})")
    outer = [(0.0, 0.0), (w, 0.0), (w, h - ny), (w - nx, h - ny), (w - nx, h), (0.0, h)]
    return extrude_polygon(
        outer, _circle_holes(holes, segments=segments), thickness_mm=thickness_mm
    )


def washer(
    *,
    outer_diameter_mm: float = 80.0,
    inner_diameter_mm: float = 30.0,
    thickness_mm: float = 2.0,
    segments: int = 96,
) -> Mesh:
    """A flat washer (a disc with a concentric hole), centred on the origin, z in ``[0, t]``.

    Symmetric under any turn about the z axis and half a turn about any horizontal axis
    through its mid-plane, up to its ``segments``-gon corners: the outer rim deviates
    from the circle by ``r (1 - cos(pi / segments))`` (0.02 mm at the defaults).

    Parameters
    ----------
    outer_diameter_mm, inner_diameter_mm : float, optional
        Diameters in mm; the inner one must be smaller.
    thickness_mm : float, optional
        Sheet thickness.
    segments : int, optional
        Corners of both circles.

    Returns
    -------
    vertices_mm : (N, 3) float64
    triangles : (M, 3) int64
    """
    d_out = _checks.positive("outer_diameter_mm", outer_diameter_mm)
    d_in = _checks.positive("inner_diameter_mm", inner_diameter_mm)
    if d_in >= d_out:
        raise InvalidInputError(
            f"inner_diameter_mm ({d_in}) must be smaller than outer_diameter_mm ({d_out})"
        )
    outer = circle((0.0, 0.0), d_out, segments=segments)
    inner = circle((0.0, 0.0), d_in, segments=segments)
    return extrude_polygon(outer, [inner], thickness_mm=thickness_mm)
