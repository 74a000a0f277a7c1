"""Exact, watertight triangle meshes: outlines, extrusion, revolution, boxes, rigid motions.

Every mesh builder returns ``(vertices_mm, triangles)``:

* ``vertices_mm`` : (N, 3) float64, in millimetres, each position exactly once;
* ``triangles`` : (M, 3) int64 indices into ``vertices_mm``.

The meshes are closed and consistently oriented (:func:`o3dgrasp.part.is_closed`) with
outward normals (counter-clockwise seen from outside), and have no degenerate triangles.
Curved outlines are regular polygons (``segments`` corners per full circle), so volumes and
areas are exact for the polygons actually meshed.

Frames (right-handed, millimetres): :func:`extrude_polygon` extrudes an outline in the xy
plane along +z; :func:`extrude_profile` extrudes a profile drawn in the x-z plane along +y
(bent sheet-metal parts); :func:`revolve_profile` turns an (r, z) profile about the z
axis; :func:`box` is centred on ``center``.

Cap triangulation uses mapbox-earcut (the ``testing`` extra:
``pip install 'o3dgrasp[testing]'``), imported only when a polygon is extruded.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .. import _checks
from ..errors import InvalidInputError
from ..part import is_closed

__all__ = [
    "Mesh",
    "box",
    "circle",
    "extrude_polygon",
    "extrude_profile",
    "random_rigid_transform",
    "random_triangle_points",
    "rectangle",
    "revolve_profile",
    "stadium",
    "transform_vertices",
]

Mesh = tuple[np.ndarray, np.ndarray]

# Relative tolerance for dropping collinear ring corners (earcut drops exactly
# collinear ones itself, which would leave the side walls without a cap edge).
_COLLINEAR_RTOL = 1e-12


# --------------------------------------------------------------------------- checks


def positive_vector(name: str, value: object, size: int) -> np.ndarray:
    """*size* finite numbers, each > 0, as a float64 array (sizes, extents)."""
    v = _checks.vector(name, value, size)
    if np.any(v <= 0):
        raise InvalidInputError(f"`{name}` must be > 0, got {v.tolist()}")
    return v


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
    except ImportError as exc:
        raise ImportError(
            "extruding a polygon needs mapbox-earcut to triangulate its caps: "
            "pip install 'o3dgrasp[testing]' (or pip install mapbox-earcut)"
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
    c = _checks.vector("center_xy", center_xy, 2)
    r = 0.5 * _checks.positive("diameter_mm", diameter_mm)
    n = _checks.integer("segments", segments, low=3)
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
    c = _checks.vector("center_xy", center_xy, 2)
    hx, hy = 0.5 * positive_vector("size_xy", size_xy, 2)
    return c + np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])


def stadium(center_xy, *, length_mm: float, width_mm: float, segments: int = 64) -> np.ndarray:
    """A slot along x with round ends: (K, 2) counter-clockwise polygon.

    ``length_mm`` is the overall length including the round ends (at least ``width_mm``);
    the ends are half ``segments``-gons.
    """
    c = _checks.vector("slot center", center_xy, 2)
    length = _checks.positive("slot length_mm", length_mm)
    width = _checks.positive("slot width_mm", width_mm)
    if length < width:
        raise InvalidInputError(
            f"slot length_mm ({length}) must be at least its width_mm ({width})"
        )
    r = 0.5 * width
    half = max(_checks.integer("segments", segments, low=3) // 2, 2)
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
        mapbox-earcut is not installed (``pip install 'o3dgrasp[testing]'``).
    """
    t = _checks.positive("thickness_mm", thickness_mm)
    z0 = _checks.number("z0_mm", z0_mm)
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
    length = _checks.positive("length_mm", length_mm)
    ring = _clean_ring(profile, "profile")
    v, tri = extrude_polygon(ring, thickness_mm=length)
    # (u, v, w) -> (x, y, z) = (u, w, v) swaps two axes, a reflection: flip the winding.
    return np.ascontiguousarray(v[:, [0, 2, 1]]), np.ascontiguousarray(tri[:, ::-1])


def revolve_profile(profile_rz, *, segments: int = 64) -> Mesh:
    """Closed solid of revolution about the z axis (the suction-cup sample gripper).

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
    n = _checks.integer("segments", segments, low=3)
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
    s = positive_vector("size_xyz", size_xyz, 3)
    c = _checks.vector("center", center, 3)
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


def random_triangle_points(corners: np.ndarray, which: np.ndarray, rng) -> np.ndarray:
    """Points uniform in the triangles ``corners[which]`` (``corners``: (M, 3, 3)), one per
    entry of *which*: two uniform numbers folded into the triangle."""
    a, b = rng.random(len(which)), rng.random(len(which))
    flip = a + b > 1
    a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
    t = corners[which]
    return t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])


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
        ``[[R, t], [0, 0, 0, 1]]`` with ``R`` uniform on SO(3)
        (:meth:`scipy.spatial.transform.Rotation.random`), ``det R = +1``.
    """
    gen = np.random.default_rng(rng)
    limit = abs(_checks.number("max_translation_mm", max_translation_mm))
    matrix = np.eye(4)
    matrix[:3, :3] = Rotation.random(random_state=gen).as_matrix()
    matrix[:3, 3] = gen.uniform(-limit, limit, size=3)
    return matrix
