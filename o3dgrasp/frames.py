"""The part's own principal frame: a true top view for sheet metal exported in any orientation.

Not Open3D's minimal oriented bounding box: on bent sheet-metal parts it tilts away from
the main faces and its axes come back permuted and sign-flipped between calls.  Instead:

1. top axis z: the direction of the largest total face area.  Face normals are grouped
   by direction (opposite normals together, so a plate's top and bottom count as one),
   the group with the most area within a 10 degree cone wins, and its axis is refined as
   the principal eigenvector of the area-weighted normal scatter inside that cone;
2. in-plane axes: the minimum-area rectangle of the part's outline (convex hull of the
   vertices projected on the plane normal to z, rotating calipers); x along its long side
   (among equal rectangles or a square's two sides: the one closest to the major axis of
   the area of the faces along z, so that the choice moves with the part);
3. signs, deterministic and intrinsic to the part: z points away from the side where the
   centre of gravity lies (features stand up towards +z); x likewise along the
   rectangle's long side; y = z x x.  Where the centre
   of gravity sits on the middle plane (a symmetric part) the file's axes break the tie.

The frame's origin is the part's centre of gravity.  All inputs and outputs in mm.
"""

from __future__ import annotations

import numpy as np

__all__ = ["min_area_rectangle_axis", "principal_frame", "world_frame"]

_CONE_DEG = 10.0
_TIE = 1e-6  # relative to the part's size: below this an offset counts as zero


def world_frame(origin_mm: np.ndarray) -> np.ndarray:
    """``object_from_frame`` for the file's own axes, origin at *origin_mm*. (4, 4) float64."""
    m = np.eye(4)
    m[:3, 3] = origin_mm
    return m


def principal_frame(
    vertices_mm: np.ndarray,
    triangles: np.ndarray,
    center_of_gravity_mm: np.ndarray,
    *,
    plane_normals: np.ndarray | None = None,
) -> np.ndarray:
    """Return ``object_from_principal``, a (4, 4) rigid transform (mm).

    Parameters
    ----------
    vertices_mm : (N, 3) float64
    triangles : (M, 3) int64
    center_of_gravity_mm : (3,) float64
        Becomes the frame's origin; it also fixes the axes' signs.
    plane_normals : (M, 3) float64, optional
        The exact normal of each triangle on a planar CAD face, NaN for the others
        (:attr:`o3dgrasp.part.Part.plane_normals`). Given, the top axis is found among the
        planar faces only, with their exact normals: a bend's facets then cannot tilt it.
    """
    v = np.asarray(vertices_mm, dtype=np.float64)
    cog = np.asarray(center_of_gravity_mm, dtype=np.float64)
    size = float(np.ptp(v, axis=0).max()) or 1.0
    z = _dominant_normal(v, triangles, plane_normals)
    z = _fix_sign(z, v @ z, cog=float(cog @ z), size=size)
    # The faces along the top axis (a sheet's two sides) break ties between equal outline
    # rectangles: the same area a scan from above sees.
    normals = np.cross(
        v[triangles[:, 1]] - v[triangles[:, 0]], v[triangles[:, 2]] - v[triangles[:, 0]]
    )
    lengths = np.linalg.norm(normals, axis=1)
    flat = np.abs(normals @ z) >= np.cos(np.radians(_CONE_DEG)) * np.maximum(lengths, 1e-300)
    x = min_area_rectangle_axis(v, z, triangles=triangles[flat])
    x = _fix_sign(x, v @ x, cog=float(cog @ x), size=size)
    y = np.cross(z, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, z, cog
    return m


def _dominant_normal(
    v: np.ndarray, triangles: np.ndarray, plane_normals: np.ndarray | None = None
) -> np.ndarray:
    cross = np.cross(
        v[triangles[:, 1]] - v[triangles[:, 0]], v[triangles[:, 2]] - v[triangles[:, 0]]
    )
    area2 = np.linalg.norm(cross, axis=1)
    ok = area2 > 0
    if plane_normals is not None:
        planar = ok & np.isfinite(plane_normals).all(axis=1)
        if planar.any():  # the B-rep's planes, exactly; curved faces' facets stay out
            return _dominant_normal_of(plane_normals[planar], area2[planar])
    return _dominant_normal_of(cross[ok] / area2[ok, None], area2[ok])


def _dominant_normal_of(normals: np.ndarray, area2: np.ndarray) -> np.ndarray:
    """The axis of most face area within the cone, from unit *normals* weighted *area2*."""
    # Canonical sign per normal (opposite faces of a sheet vote together), then group by
    # a coarse quantisation; groups only propose directions, the cone below scores them.
    lead = np.argmax(np.abs(normals) > 1e-9, axis=1)
    sign = np.sign(normals[np.arange(len(normals)), lead])
    canon = normals * sign[:, None]
    keys, inverse = np.unique(np.round(canon * 20).astype(np.int64), axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    group_area = np.bincount(inverse, weights=area2, minlength=len(keys))
    group_normal = np.zeros((len(keys), 3))
    np.add.at(group_normal, inverse, canon * area2[:, None])
    top = np.argsort(-group_area, kind="stable")[:64]
    proposals = group_normal[top] / np.linalg.norm(group_normal[top], axis=1, keepdims=True)
    cos_cone = np.cos(np.radians(_CONE_DEG))
    cone_area = (np.abs(proposals @ normals.T) >= cos_cone) @ area2
    best = proposals[int(np.argmax(cone_area))]
    inside = np.abs(normals @ best) >= cos_cone
    scatter = (normals[inside] * area2[inside, None]).T @ normals[inside]
    _, vecs = np.linalg.eigh(scatter)
    axis = vecs[:, -1]
    return axis if axis @ best >= 0 else -axis


def min_area_rectangle_axis(
    v: np.ndarray, z: np.ndarray, *, triangles: np.ndarray | None = None
) -> np.ndarray:
    """In-plane x axis of the points *v* seen along *z* (ties: see :func:`_intrinsic_choice`,
    weighting triangle centres by area, or the points themselves when there are none)."""
    from scipy.spatial import ConvexHull

    helper = np.eye(3)[int(np.argmin(np.abs(z)))]
    e1 = _unit(np.cross(helper, z))
    e2 = np.cross(z, e1)
    pts = np.stack([v @ e1, v @ e2], axis=1)
    # Never degenerate: z is the normal of faces with area, which project onto themselves.
    hull = pts[ConvexHull(pts).vertices]
    edges = np.roll(hull, -1, axis=0) - hull
    angles = np.arctan2(edges[:, 1], edges[:, 0]) % (np.pi / 2)
    c, s = np.cos(angles), np.sin(angles)
    u = hull @ np.stack([c, s])  # (K, E): coordinates along each edge direction
    w = hull @ np.stack([-s, c])
    extent_u, extent_w = np.ptp(u, axis=0), np.ptp(w, axis=0)
    area = extent_u * extent_w
    # x along each candidate rectangle's long side; a square offers both of its sides.
    options = []
    for k in np.flatnonzero(area <= area.min() * (1 + 1e-9)):
        along, across = np.array([c[k], s[k]]), np.array([-s[k], c[k]])
        if extent_u[k] > extent_w[k] * (1 + 1e-9):
            options.append(along)
        elif extent_w[k] > extent_u[k] * (1 + 1e-9):
            options.append(across)
        else:
            options += [along, across]
    if triangles is None:
        centres, weights = pts, np.ones(len(pts))
    else:
        centres, weights = pts[triangles].mean(axis=1), _areas(v, triangles)
    direction = _intrinsic_choice(np.array(options), centres, weights)
    x = direction[0] * e1 + direction[1] * e2
    return _unit(x)


def _intrinsic_choice(options: np.ndarray, centres: np.ndarray, areas: np.ndarray) -> np.ndarray:
    """Among equally good in-plane directions (a square's sides, a hexagon's rectangles),
    the one closest to the major axis of the part's area distribution, so that the choice
    moves with the part; only a part whose area is isotropic too falls back to the file's
    axes (the smallest angle)."""
    if len(options) > 1:
        offsets = centres - (areas[:, None] * centres).sum(axis=0) / areas.sum()
        inertia = (offsets * areas[:, None]).T @ offsets
        values, vectors = np.linalg.eigh(inertia)
        if values[1] - values[0] > 1e-6 * max(values[1], 1e-300):
            return options[int(np.argmax(np.abs(options @ vectors[:, 1])))]
    angles = np.arctan2(options[:, 1], options[:, 0]) % np.pi
    return options[int(np.argmin(angles))]


def _areas(v: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    e1, e2 = v[triangles[:, 1]] - v[triangles[:, 0]], v[triangles[:, 2]] - v[triangles[:, 0]]
    return 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)


def _fix_sign(axis: np.ndarray, coords: np.ndarray, *, cog: float, size: float) -> np.ndarray:
    """Orient *axis* so the centre of gravity lies on its negative half of the part's extent."""
    offset = cog - 0.5 * (coords.min() + coords.max())
    if abs(offset) > _TIE * size:
        return axis if offset < 0 else -axis
    lead = int(np.argmax(np.abs(axis) > 1e-6))  # symmetric part: the file's axes decide
    return axis if axis[lead] > 0 else -axis


def _unit(a: np.ndarray) -> np.ndarray:
    return a / np.linalg.norm(a)
