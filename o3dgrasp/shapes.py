"""Exact, watertight triangle meshes of sheet-metal test and sample parts.

Every builder returns ``(vertices_mm, triangles)``:

* ``vertices_mm`` : (N, 3) float64, in millimetres, each position exactly once;
* ``triangles`` : (M, 3) int64 indices into ``vertices_mm``.

The meshes are closed (every undirected edge is shared by exactly two triangles and
every directed edge is used once), consistently oriented with outward normals
(counter-clockwise seen from outside, so :func:`signed_volume` is positive), and have
no degenerate triangles.  Curved outlines are regular polygons (``segments`` corners
per full circle), so volumes and areas are exact for the polygons actually meshed.

Frames (right-handed, millimetres):

* flat parts (:func:`plate_with_holes`, :func:`rect_plate_with_slots`,
  :func:`narrow_strip`) span ``[0, w] x [0, h]`` in x, y and ``[0, t]`` in z: the
  bottom face lies on z = 0 and hole or slot positions are given in that frame;
* :func:`hexagon_plate` is centred on the origin in x, y (flats parallel to the x
  axis) with z in ``[0, t]``;
* bent parts (:func:`l_bracket`, :func:`ribbed_plate`, :func:`card_guide`) are
  profiles in the x-z plane extruded along +y from y = 0 to y = length
  (:func:`extrude_profile`);
* :func:`box` is centred on ``center``.

Cap triangulation uses mapbox-earcut, an optional dev dependency
(``pip install mapbox-earcut`` or ``pip install -e .[dev]``) that is imported only
when a polygon is extruded.  This module needs numpy only; writing mesh files is
left to ``tools/make_samples.py``.
"""

from __future__ import annotations

import numpy as np

from .errors import InvalidInputError

__all__ = [
    "box",
    "card_guide",
    "circle",
    "extrude_polygon",
    "extrude_profile",
    "hexagon_plate",
    "is_closed",
    "l_bracket",
    "narrow_strip",
    "plate_with_holes",
    "random_rigid_transform",
    "rect_plate_with_slots",
    "rectangle",
    "ribbed_plate",
    "signed_volume",
    "transform_vertices",
]

Mesh = tuple[np.ndarray, np.ndarray]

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

# Relative tolerance for dropping collinear ring corners (earcut drops exactly
# collinear ones itself, which would leave the side walls without a cap edge).
_COLLINEAR_RTOL = 1e-12


# --------------------------------------------------------------------------- checks


def _finite_positive(value: float, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(v) or v <= 0.0:
        raise InvalidInputError(f"{name} must be positive and finite, got {value!r}")
    return v


def _finite(value: float, name: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(v):
        raise InvalidInputError(f"{name} must be finite, got {value!r}")
    return v


def _vector(value, size: int, name: str) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be {size} numbers, got {value!r}") from None
    if v.shape != (size,):
        raise InvalidInputError(f"{name} must be {size} numbers, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise InvalidInputError(f"{name} must be finite, got {v.tolist()}")
    return v


def _segments(value: int, name: str = "segments") -> int:
    if isinstance(value, bool) or int(value) != value or value < 3:
        raise InvalidInputError(f"{name} must be an integer >= 3, got {value!r}")
    return int(value)


def _polygon_area(points: np.ndarray) -> float:
    """Shoelace area of a closed polygon (positive when counter-clockwise)."""
    x, y = points[:, 0], points[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _clean_ring(points, name: str) -> np.ndarray:
    """Validate a polygon ring; drop the closing point, repeats and collinear corners."""
    try:
        ring = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name} must be a (K, 2) array of points") from None
    if ring.ndim != 2 or ring.shape[1] != 2:
        raise InvalidInputError(f"{name} must be a (K, 2) array of points, got shape {ring.shape}")
    if len(ring) < 3:
        raise InvalidInputError(f"{name} needs at least 3 points, got {len(ring)}")
    if not np.all(np.isfinite(ring)):
        raise InvalidInputError(f"{name} contains NaN or infinite coordinates")
    changed = True
    while changed and len(ring) >= 3:
        changed = False
        keep = np.any(ring != np.roll(ring, -1, axis=0), axis=1)  # repeats, closing point
        if not np.all(keep):
            ring, changed = ring[keep], True
            continue
        e_in = ring - np.roll(ring, 1, axis=0)
        e_out = np.roll(ring, -1, axis=0) - ring
        cross = e_in[:, 0] * e_out[:, 1] - e_in[:, 1] * e_out[:, 0]
        scale = np.linalg.norm(e_in, axis=1) * np.linalg.norm(e_out, axis=1)
        straight = np.abs(cross) <= _COLLINEAR_RTOL * scale
        if np.any(straight):
            # Drop one corner at a time per run so that neighbours are re-evaluated.
            drop = np.flatnonzero(straight)
            first = np.ones(len(ring), dtype=bool)
            first[drop[0]] = False
            ring, changed = ring[first], True
    if len(ring) < 3:
        raise InvalidInputError(f"{name} has fewer than 3 distinct, non-collinear points")
    area = _polygon_area(ring)
    extent = float(np.ptp(ring, axis=0).max())
    if abs(area) <= 1e-12 * extent * extent:
        raise InvalidInputError(f"{name} encloses no area")
    return ring


def _points_in_polygon(points: np.ndarray, polygon: np.ndarray) -> np.ndarray:
    """Even-odd test of (P, 2) points against a polygon; points on edges are undefined."""
    x, y = points[:, 0:1], points[:, 1:2]
    ax, ay = polygon[:, 0], polygon[:, 1]
    bx, by = np.roll(ax, -1), np.roll(ay, -1)
    crosses = (ay > y) != (by > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = ax + (y - ay) * (bx - ax) / (by - ay)
    return np.count_nonzero(crosses & (x < x_at), axis=1) % 2 == 1


def _import_earcut():
    try:
        import mapbox_earcut
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError(
            "o3dgrasp.shapes needs mapbox-earcut to triangulate polygons: "
            "pip install mapbox-earcut (or install o3dgrasp with its dev extra: "
            "pip install -e '.[dev]')"
        ) from exc
    return mapbox_earcut


# --------------------------------------------------------------------------- 2-D outlines


def circle(center_xy, diameter_mm: float, *, segments: int = 64) -> np.ndarray:
    """A circle as a regular, counter-clockwise polygon.

    Parameters
    ----------
    center_xy : (2,) float
        Centre in mm.
    diameter_mm : float
        Diameter of the circumscribed circle (the corners lie on the circle).
    segments : int, optional
        Number of corners, at least 3.

    Returns
    -------
    (segments, 2) float64
        Corners at angles ``2 pi k / segments`` from +x, counter-clockwise.
    """
    c = _vector(center_xy, 2, "center_xy")
    r = 0.5 * _finite_positive(diameter_mm, "diameter_mm")
    n = _segments(segments)
    angle = 2.0 * np.pi * np.arange(n) / n
    return c + r * np.column_stack([np.cos(angle), np.sin(angle)])


def rectangle(center_xy, size_xy) -> np.ndarray:
    """An axis-aligned rectangle as a counter-clockwise polygon.

    Parameters
    ----------
    center_xy : (2,) float
        Centre in mm.
    size_xy : (2,) float
        Width along x and height along y in mm, both positive.

    Returns
    -------
    (4, 2) float64
        Corners counter-clockwise, starting at the lower left.
    """
    c = _vector(center_xy, 2, "center_xy")
    s = _vector(size_xy, 2, "size_xy")
    if np.any(s <= 0):
        raise InvalidInputError(f"size_xy must be positive, got {s.tolist()}")
    hx, hy = 0.5 * s
    return c + np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])


def _stadium(center_xy, length_mm: float, width_mm: float, *, segments: int) -> np.ndarray:
    """A slot along x with round ends: (K, 2) counter-clockwise polygon."""
    c = _vector(center_xy, 2, "slot center")
    length = _finite_positive(length_mm, "slot length_mm")
    width = _finite_positive(width_mm, "slot width_mm")
    if length < width:
        raise InvalidInputError(
            f"slot length_mm ({length}) must be at least its width_mm ({width})"
        )
    r = 0.5 * width
    half = max(_segments(segments) // 2, 2)
    a = np.linspace(-0.5 * np.pi, 0.5 * np.pi, half + 1)
    right = np.column_stack([(0.5 * length - r) + r * np.cos(a), r * np.sin(a)])
    left = -right  # the same arc turned by 180 degrees
    return c + np.vstack([right, left])  # repeated points (length == width) are dropped later


# --------------------------------------------------------------------------- extrusion


def extrude_polygon(outer, holes=(), *, thickness_mm: float, z0_mm: float = 0.0) -> Mesh:
    """Extrude a polygon with holes along +z into a closed prism.

    Parameters
    ----------
    outer : (K, 2) float
        Simple polygon in the xy plane, in mm, any winding; a repeated closing point
        and collinear corners are dropped.
    holes : sequence of (Ki, 2) float, optional
        Simple polygons strictly inside ``outer`` and outside each other, any winding.
    thickness_mm : float
        Height of the prism, positive.
    z0_mm : float, optional
        z of the bottom cap; the top cap lies at ``z0_mm + thickness_mm``.

    Returns
    -------
    vertices_mm : (2 P, 3) float64
        The P ring corners at the bottom, then the same corners at the top.
    triangles : (M, 3) int64
        Bottom cap (normal -z), top cap (normal +z) and one quad (two triangles) per
        polygon edge on the side walls; outward oriented.

    Raises
    ------
    InvalidInputError
        (a ValueError) A ring with fewer than 3 points, NaN, no area, a hole outside
        the outer polygon or overlapping another, or a non-positive thickness.
    ImportError
        mapbox-earcut is not installed.
    """
    t = _finite_positive(thickness_mm, "thickness_mm")
    z0 = _finite(z0_mm, "z0_mm")
    outer_ring = _clean_ring(outer, "outer")
    if isinstance(holes, np.ndarray) and holes.ndim == 2:
        raise InvalidInputError("holes must be a sequence of (K, 2) arrays, not one array")
    hole_rings = [_clean_ring(h, f"holes[{i}]") for i, h in enumerate(holes)]

    # Outer ring counter-clockwise, holes clockwise: the walls then face outwards.
    if _polygon_area(outer_ring) < 0:
        outer_ring = outer_ring[::-1]
    hole_rings = [h[::-1] if _polygon_area(h) > 0 else h for h in hole_rings]
    for i, h in enumerate(hole_rings):
        if not np.all(_points_in_polygon(h, outer_ring)):
            raise InvalidInputError(f"holes[{i}] is not inside the outer polygon")
        for j, other in enumerate(hole_rings):
            if j != i and np.any(_points_in_polygon(h, other)):
                raise InvalidInputError(f"holes[{i}] overlaps holes[{j}]")

    rings = [outer_ring, *hole_rings]
    points = np.vstack(rings)
    n = len(points)
    ends = np.cumsum([len(r) for r in rings])
    if len(np.unique(points, axis=0)) != n:
        raise InvalidInputError("outer and holes share corner points (rings must not touch)")

    cap = _triangulate(points, ends)

    vertices = np.vstack(
        [np.column_stack([points, np.full(n, z0)]), np.column_stack([points, np.full(n, z0 + t)])]
    )
    starts = np.concatenate([[0], ends[:-1]])
    a = np.arange(n)
    b = a + 1
    for s, e in zip(starts, ends, strict=True):
        b[e - 1] = s  # each ring closes on itself
    walls = np.vstack([np.column_stack([a, b, b + n]), np.column_stack([a, b + n, a + n])])
    triangles = np.vstack([cap[:, ::-1], cap + n, walls]).astype(np.int64)
    if not is_closed(triangles):  # pragma: no cover - guards against earcut surprises
        raise InvalidInputError("the polygon could not be meshed watertight (is it simple?)")
    return vertices, triangles


def _triangulate(points: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Earcut the rings; (T, 3) int64 counter-clockwise triangles using every corner."""
    earcut = _import_earcut()
    flat = earcut.triangulate_float64(
        np.ascontiguousarray(points, dtype=np.float64), np.asarray(ends, dtype=np.uint32)
    )
    tri = np.asarray(flat, dtype=np.int64).reshape(-1, 3)
    p0, p1, p2 = points[tri[:, 0]], points[tri[:, 1]], points[tri[:, 2]]
    d1, d2 = p1 - p0, p2 - p0
    area2 = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    tri[area2 < 0] = tri[area2 < 0][:, ::-1]
    area2 = np.abs(area2)

    rings = np.split(points, ends[:-1])
    expected = _polygon_area(rings[0]) + sum(_polygon_area(h) for h in rings[1:])  # holes < 0
    extent = float(np.ptp(points, axis=0).max())
    if (
        len(tri) == 0
        or abs(0.5 * area2.sum() - expected) > 1e-9 * max(abs(expected), extent * extent)
        or len(np.unique(tri)) != len(points)
    ):
        raise InvalidInputError(
            "the polygon could not be triangulated (self-intersecting outline, or holes "
            "crossing the outline or each other?)"
        )
    if np.any(area2 <= 1e-14 * extent * extent):  # pragma: no cover - earcut slivers
        raise InvalidInputError("the polygon triangulation has degenerate triangles")
    return tri


def extrude_profile(profile, *, length_mm: float) -> Mesh:
    """Extrude a profile drawn in the x-z plane along +y (bent sheet-metal parts).

    Parameters
    ----------
    profile : (K, 2) float
        Simple polygon, columns ``(x_mm, z_mm)``, any winding.
    length_mm : float
        Extrusion length: the part spans y in ``[0, length_mm]``.

    Returns
    -------
    vertices_mm : (N, 3) float64
    triangles : (M, 3) int64
        Closed and outward oriented, end caps at y = 0 and y = ``length_mm``.

    Raises
    ------
    InvalidInputError
        (a ValueError) Same checks as :func:`extrude_polygon`, naming ``profile`` and
        ``length_mm``.
    """
    length = _finite_positive(length_mm, "length_mm")
    ring = _clean_ring(profile, "profile")
    v, tri = extrude_polygon(ring, thickness_mm=length)
    # (u, v, w) -> (x, y, z) = (u, w, v) swaps two axes, a reflection: flip the winding.
    return np.ascontiguousarray(v[:, [0, 2, 1]]), np.ascontiguousarray(tri[:, ::-1])


def _revolve_profile(profile_rz, *, segments: int = 64) -> Mesh:
    """Closed solid of revolution about the z axis (used for the suction-cup sample).

    Parameters
    ----------
    profile_rz : (K, 2) float
        ``(radius_mm, z_mm)`` points from the bottom pole to the top pole: the first
        and last have radius 0, the others positive radius, consecutive ones distinct.
    segments : int, optional
        Corners per circle.

    Returns
    -------
    vertices_mm : (N, 3) float64
    triangles : (M, 3) int64
        The revolved polygonal surface, outward oriented.
    """
    prof = np.asarray(profile_rz, dtype=np.float64)
    if prof.ndim != 2 or prof.shape[1] != 2 or len(prof) < 3:
        raise InvalidInputError("profile_rz must be a (K, 2) array with K >= 3")
    if not np.all(np.isfinite(prof)):
        raise InvalidInputError("profile_rz contains NaN or infinite values")
    if prof[0, 0] != 0 or prof[-1, 0] != 0 or np.any(prof[1:-1, 0] <= 0):
        raise InvalidInputError("profile_rz must start and end on the axis (r = 0), r > 0 between")
    if np.any(np.all(np.diff(prof, axis=0) == 0, axis=1)):
        raise InvalidInputError("profile_rz has repeated consecutive points")
    n = _segments(segments)
    angle = 2.0 * np.pi * np.arange(n) / n
    cos, sin = np.cos(angle), np.sin(angle)

    vertices = [np.array([[0.0, 0.0, prof[0, 1]]])]
    index = [np.zeros(n, dtype=np.int64)]  # vertex index of each profile point per angle
    count = 1
    for r, z in prof[1:-1]:
        vertices.append(np.column_stack([r * cos, r * sin, np.full(n, z)]))
        index.append(count + np.arange(n))
        count += n
    vertices.append(np.array([[0.0, 0.0, prof[-1, 1]]]))
    index.append(np.full(n, count, dtype=np.int64))

    triangles = []
    for i in range(len(prof) - 1):
        a, b = index[i], index[i + 1]
        a1, b1 = np.roll(a, -1), np.roll(b, -1)
        if i > 0:  # not starting at the bottom pole
            triangles.append(np.column_stack([a, a1, b1]))
        if i < len(prof) - 2:  # not ending at the top pole
            triangles.append(np.column_stack([a, b1, b]))
    return np.vstack(vertices), np.vstack(triangles).astype(np.int64)


# --------------------------------------------------------------------------- parts


def box(size_xyz, *, center=(0.0, 0.0, 0.0)) -> Mesh:
    """An axis-aligned box.

    Parameters
    ----------
    size_xyz : (3,) float
        Edge lengths along x, y, z in mm, all positive.
    center : (3,) float, optional
        Centre in mm.

    Returns
    -------
    vertices_mm : (8, 3) float64
    triangles : (12, 3) int64
    """
    s = _vector(size_xyz, 3, "size_xyz")
    if np.any(s <= 0):
        raise InvalidInputError(f"size_xyz must be positive, got {s.tolist()}")
    c = _vector(center, 3, "center")
    corners = np.array([[x, y, z] for z in (-0.5, 0.5) for y in (-0.5, 0.5) for x in (-0.5, 0.5)])
    vertices = c + corners * s
    # Corner index = 4 z + 2 y + x (0 = low, 1 = high); each face counter-clockwise
    # seen from outside.
    faces = [
        (0, 2, 3, 1),  # z low
        (4, 5, 7, 6),  # z high
        (0, 1, 5, 4),  # y low
        (2, 6, 7, 3),  # y high
        (0, 4, 6, 2),  # x low
        (1, 3, 7, 5),  # x high
    ]
    triangles = np.array(
        [tri for a, b, c_, d in faces for tri in ((a, b, c_), (a, c_, d))], dtype=np.int64
    )
    return vertices, triangles


def _circle_holes(holes, *, segments: int, name: str = "holes") -> list[np.ndarray]:
    rings = []
    for i, hole in enumerate(holes):
        h = _vector(hole, 3, f"{name}[{i}] (x_mm, y_mm, diameter_mm)")
        rings.append(
            circle(h[:2], _finite_positive(h[2], f"{name}[{i}] diameter"), segments=segments)
        )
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
    s = _vector(size_xy, 2, "size_xy")
    if np.any(s <= 0):
        raise InvalidInputError(f"size_xy must be positive, got {s.tolist()}")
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
    af = _finite_positive(across_flats_mm, "across_flats_mm")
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
    s = _vector(size_xy, 2, "size_xy")
    if np.any(s <= 0):
        raise InvalidInputError(f"size_xy must be positive, got {s.tolist()}")
    rings = []
    for i, slot in enumerate(slots):
        cx, cy, length, width = _vector(slot, 4, f"slots[{i}] (x, y, length_mm, width_mm)")
        if rounded:
            rings.append(_stadium((cx, cy), length, width, segments=segments))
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
    t = _finite_positive(thickness_mm, "thickness_mm")
    b = _finite_positive(base_mm, "base_mm")
    f = _finite_positive(flange_mm, "flange_mm")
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
    s = _vector(size_xy, 2, "size_xy")
    if np.any(s <= 0):
        raise InvalidInputError(f"size_xy must be positive, got {s.tolist()}")
    w, length = s
    t = _finite_positive(thickness_mm, "thickness_mm")
    rh = _finite_positive(rib_height_mm, "rib_height_mm")
    rw = _finite_positive(rib_width_mm, "rib_width_mm")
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
    w = _finite_positive(width_mm, "width_mm")
    h = _finite_positive(height_mm, "height_mm")
    t = _finite_positive(thickness_mm, "thickness_mm")
    lip = _finite_positive(lip_mm, "lip_mm")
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
    s = _vector(size_xy, 2, "size_xy")
    t = _finite_positive(thickness_mm, "thickness_mm")
    if np.any(s <= 0):
        raise InvalidInputError(f"size_xy must be positive, got {s.tolist()}")
    size = np.array([s[0], s[1], t])
    return box(size, center=0.5 * size)


# --------------------------------------------------------------------------- transforms


def transform_vertices(vertices, matrix) -> np.ndarray:
    """Apply a 4 x 4 homogeneous (rigid) transform to points.

    Parameters
    ----------
    vertices : (N, 3) float
        Points in mm.
    matrix : (4, 4) float
        ``[[R, t], [0, 0, 0, 1]]``; ``t`` in mm.  The matrix is applied as given
        (any affine map works; rigid ones keep the mesh's volume and orientation).

    Returns
    -------
    (N, 3) float64
        ``vertices @ R.T + t``.
    """
    v = np.asarray(vertices, dtype=np.float64)
    m = np.asarray(matrix, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3:
        raise InvalidInputError(f"vertices must be (N, 3), got shape {v.shape}")
    if m.shape != (4, 4):
        raise InvalidInputError(f"matrix must be 4 x 4, got shape {m.shape}")
    if not np.allclose(m[3], [0.0, 0.0, 0.0, 1.0]):
        raise InvalidInputError(f"matrix last row must be [0, 0, 0, 1], got {m[3].tolist()}")
    return v @ m[:3, :3].T + m[:3, 3]


def random_rigid_transform(rng=None, *, max_translation_mm: float = 500.0) -> np.ndarray:
    """A random rigid transform: uniform rotation, translation up to +-500 mm per axis.

    Parameters
    ----------
    rng : numpy.random.Generator or int or None
        Random source (an int or None is passed to :func:`numpy.random.default_rng`).
    max_translation_mm : float, optional
        Each translation component is uniform in ``[-max, max]``.

    Returns
    -------
    (4, 4) float64
        ``[[R, t], [0, 0, 0, 1]]`` with ``R`` from a normalised Gaussian quaternion
        (uniform on SO(3)), ``det R = +1``.
    """
    gen = np.random.default_rng(rng)
    limit = _finite(max_translation_mm, "max_translation_mm")
    q = gen.normal(size=4)
    while np.linalg.norm(q) < 1e-9:  # pragma: no cover - probability ~0
        q = gen.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    rotation = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )
    matrix = np.eye(4)
    matrix[:3, :3] = rotation
    matrix[:3, 3] = gen.uniform(-abs(limit), abs(limit), size=3)
    return matrix


# --------------------------------------------------------------------------- mesh checks


def signed_volume(vertices, triangles) -> float:
    """Signed volume enclosed by a triangle mesh, in mm^3 for vertices in mm.

    Parameters
    ----------
    vertices : (N, 3) float
    triangles : (M, 3) int

    Returns
    -------
    float
        Sum of the signed tetrahedra (origin, a, b, c); positive for a closed mesh
        with outward normals, independent of the origin for closed meshes.
    """
    v = np.asarray(vertices, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64)
    a, b, c = v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]]
    return float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0)


def is_closed(triangles) -> bool:
    """Whether a triangle mesh is closed and consistently oriented.

    Parameters
    ----------
    triangles : (M, 3) int

    Returns
    -------
    bool
        True if there is at least one triangle, no triangle repeats a vertex index,
        every directed edge is used exactly once and its reverse is used too (so every
        undirected edge is shared by exactly two triangles with opposite directions).
    """
    tri = np.asarray(triangles, dtype=np.int64)
    if tri.ndim != 2 or tri.shape[1] != 3 or len(tri) == 0:
        return False
    if (
        np.any(tri[:, 0] == tri[:, 1])
        or np.any(tri[:, 1] == tri[:, 2])
        or np.any(tri[:, 0] == tri[:, 2])
    ):
        return False
    edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    directed = np.unique(edges, axis=0)
    if len(directed) != len(edges):
        return False  # some directed edge is used twice
    reverse = edges[:, ::-1]
    # Every reversed edge must be among the directed edges.
    both = np.unique(np.concatenate([directed, reverse]), axis=0)
    return len(both) == len(directed)
