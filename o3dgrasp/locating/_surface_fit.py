"""How far a moved surface lies from itself: the samples and distances
:mod:`o3dgrasp.locating.symmetry` confirms its candidate motions with.

The surface's moments (area, centroid, second moments, exact over its triangles), its
samples (spread by area, triangle centres and vertices), and :class:`_Fit`, which says
whether a rigid motion puts every sample within the tolerance of the surface: Open3D's
distance first, and, where it says a point is beyond the tolerance, an exact float64
point-to-triangle distance (Open3D 0.20 overstates distances next to long thin
triangles).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .._open3d import import_open3d
from ..errors import InvalidInputError

#: Surface samples: spread by area, vertices, and the quick-rejection subset.
_AREA_SAMPLES = 1024
_MAX_CENTRE_SAMPLES = 512
_MAX_VERTEX_SAMPLES = 512
_QUICK_SAMPLES = 64

#: The R2 low-discrepancy sequence (plastic number) places the samples in a triangle.
_PLASTIC = 1.324717957244746
_R2 = (1.0 / _PLASTIC, 1.0 / _PLASTIC**2)


def _surface_moments(v: np.ndarray, tri: np.ndarray):
    """Triangle areas (M,), the surface centroid (3,) and the area-weighted second-moment
    tensor about it (3, 3), per unit area; exact integrals over each triangle."""
    ref = v[np.unique(tri)].mean(axis=0)  # keeps the sums well conditioned far from 0
    p0, p1, p2 = (v[tri[:, k]] - ref for k in range(3))
    area = 0.5 * np.linalg.norm(np.cross(p1 - p0, p2 - p0), axis=1)
    total = float(area.sum())
    if not total > 0:
        raise InvalidInputError("the mesh has no area: every triangle is degenerate")
    centre_ref = (area @ (p0 + p1 + p2)) / (3.0 * total)
    q0, q1, q2 = p0 - centre_ref, p1 - centre_ref, p2 - centre_ref
    s = q0 + q1 + q2
    # integral over a triangle of q q^T dA = A / 12 (q0 q0^T + q1 q1^T + q2 q2^T + s s^T)
    second = sum(np.einsum("m,mi,mj->ij", area, q, q) for q in (q0, q1, q2, s))
    return area, ref + centre_ref, second / (12.0 * total)


@dataclass(frozen=True, slots=True)
class _Surface:
    """The mesh about its surface centroid, as the candidates and the samples read it."""

    vertices_mm: np.ndarray  # (N, 3) float64, relative to the centroid
    triangles: np.ndarray  # (M, 3) int64
    area_mm2: np.ndarray  # (M,) float64
    used: np.ndarray  # sorted indices of the vertices that triangles use
    radius_mm: float  # the largest distance of a used vertex from the centroid


def _surface_samples(surface: _Surface) -> tuple[np.ndarray, np.ndarray]:
    """(S, 3) points on the surface, spread by area, then triangle centres, then vertices;
    and (S, 3) unit normals of a triangle each lies on.

    Each triangle gets its share of the _AREA_SAMPLES (largest remainder), placed by the
    R2 sequence folded into the triangle: deterministic and evenly spread.  Area alone
    would miss small features (a 10 mm hole in a 300 mm plate); their many small
    triangles give them centres (a hole wall's centre lies mid-sheet, and a flip that
    moves the hole into solid sheet leaves it inside the material) and vertices (up to
    _MAX_CENTRE_SAMPLES and _MAX_VERTEX_SAMPLES, evenly picked by index).
    """
    vc, tri, area = surface.vertices_mm, surface.triangles, surface.area_mm2
    quota = _AREA_SAMPLES * area / area.sum()
    counts = np.floor(quota).astype(np.int64)
    rest = _AREA_SAMPLES - int(counts.sum())
    counts[np.argsort(counts - quota, kind="stable")[:rest]] += 1
    which = np.repeat(np.arange(len(tri)), counts)
    j = np.arange(len(which)) - np.repeat(np.cumsum(counts) - counts, counts)
    u = (1.0 / 3.0 + j * _R2[0]) % 1.0
    w = (1.0 / 3.0 + j * _R2[1]) % 1.0
    fold = u + w > 1.0
    u[fold], w[fold] = 1.0 - u[fold], 1.0 - w[fold]
    p0, p1, p2 = (vc[tri[which, k]] for k in range(3))
    points = p0 + u[:, None] * (p1 - p0) + w[:, None] * (p2 - p0)
    faces = _evenly(np.flatnonzero(area > 0), _MAX_CENTRE_SAMPLES)
    centres = vc[tri[faces]].mean(axis=1)
    corners = _evenly(surface.used, _MAX_VERTEX_SAMPLES)
    normals = np.cross(vc[tri[:, 1]] - vc[tri[:, 0]], vc[tri[:, 2]] - vc[tri[:, 0]])
    normals = np.divide(
        normals, 2.0 * area[:, None], out=np.zeros_like(normals), where=area[:, None] > 0
    )
    # Each vertex takes the normal of the first triangle with area that uses it; one in
    # degenerate triangles only takes z (any direction serves the ray test).
    with_area = np.flatnonzero(area > 0)
    vertex, first = np.unique(tri[with_area].ravel(), return_index=True)
    normal_of = np.tile([0.0, 0.0, 1.0], (len(vc), 1))
    normal_of[vertex] = normals[with_area[first // 3]]
    corner_normals = normal_of[corners]
    return (
        np.vstack([points, centres, vc[corners]]),
        np.vstack([normals[which], normals[faces], corner_normals]),
    )


def _evenly(items: np.ndarray, most: int) -> np.ndarray:
    """At most *most* of *items*, evenly spaced by position, first and last included."""
    if len(items) <= most:
        return items
    return items[np.linspace(0, len(items) - 1, most).round().astype(np.int64)]


class _Fit:
    """Which rotations about the centroid map the surface samples onto the surface.

    A moved sample fits when its distance to the mesh is at most the tolerance.  Most
    samples of a true symmetry are settled by a short ray instead of a distance query
    (ten times cheaper): from ``tolerance`` behind the moved point along its moved normal,
    ``2 tolerance`` long; a hit proves the surface within the tolerance.  The others get
    ``RaycastingScene.compute_distance``; where it reports more than the tolerance the
    distance is measured again in float64 (:func:`_point_triangle_distance`), because
    Open3D 0.20 computes point-triangle distances in float32 and overstates them beside
    long, thin triangles (a CAD plate's cap fans: up to 0.2 mm for points on the
    surface).  Per rotation the farthest point is re-measured first; a rotation whose
    farthest point is truly beyond is rejected without the rest.  So the test is exactly
    the distance test.
    """

    def __init__(self, surface: _Surface, tol: float):
        o3d = import_open3d()
        self._o3d = o3d
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(
            o3d.core.Tensor(np.ascontiguousarray(surface.vertices_mm, dtype=np.float32)),
            o3d.core.Tensor(np.ascontiguousarray(surface.triangles, dtype=np.uint32)),
        )
        corners = surface.vertices_mm[surface.triangles]  # (M, 3, 3)
        self._corners = corners
        # Planes and bounding spheres pick the triangles near a point: matrix products.
        self._middle = corners.mean(axis=1)
        self._middle2 = np.einsum("ij,ij->i", self._middle, self._middle)
        self._reach = np.linalg.norm(corners - self._middle[:, None], axis=2).max(axis=1)
        normal = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        normal /= np.maximum(np.linalg.norm(normal, axis=1), 1e-300)[:, None]
        self._normal = normal  # zero for a degenerate triangle: its plane test passes
        self._offset = np.einsum("ij,ij->i", normal, self._middle)
        self._points, self._normals = _surface_samples(surface)
        self._quick = _evenly(np.arange(len(self._points)), _QUICK_SAMPLES)
        self.tolerance_mm = tol

    def _within(self, rotations: np.ndarray, pick: np.ndarray | None) -> np.ndarray:
        points, normals = self._points, self._normals
        if pick is not None:
            points, normals = points[pick], normals[pick]
        tol = self.tolerance_mm
        turned = rotations.transpose(0, 2, 1)
        moved = (points @ turned).reshape(-1, 3)
        dirs = (normals @ turned).reshape(-1, 3)
        rays = np.concatenate([moved - tol * dirs, dirs], axis=1).astype(np.float32)
        core = self._o3d.core
        near = self._scene.test_occlusions(core.Tensor(rays), tnear=0.0, tfar=2.0 * tol).numpy()
        rest = np.flatnonzero(~near)
        if len(rest):
            query = core.Tensor(np.ascontiguousarray(moved[rest], dtype=np.float32))
            distance = self._scene.compute_distance(query).numpy()
            near[rest] = distance <= tol
            far, distance = rest[distance > tol], distance[distance > tol]
            if len(far):
                # The farthest claimed point of each rotation first.
                order = np.lexsort((-distance, far // len(points)))
                rows = far[order] // len(points)
                first = far[order][np.flatnonzero(np.r_[True, rows[1:] != rows[:-1]])]
                near[first] = self._exactly_within(moved[first])
                rest_far = far[np.isin(far // len(points), first[near[first]] // len(points))]
                near[rest_far] = self._exactly_within(moved[rest_far])
        return near.reshape(len(rotations), len(points)).all(axis=1)

    def _exactly_within(self, points: np.ndarray) -> np.ndarray:
        """(P,) bool: is each point within the tolerance of a triangle (float64)?"""
        tol = self.tolerance_mm
        out = np.zeros(len(points), dtype=bool)
        limit2 = (self._reach + tol) ** 2 * (1.0 + 1e-9) + 1e-9
        chunk = max(1, 4_000_000 // len(self._corners))  # (chunk, M) floats at a time
        for start in range(0, len(points), chunk):
            p = points[start : start + chunk]
            gap2 = np.einsum("ij,ij->i", p, p)[:, None] + self._middle2 - 2.0 * p @ self._middle.T
            height = np.abs(p @ self._normal.T - self._offset)
            which, tri = np.nonzero((gap2 <= limit2) & (height <= tol * (1.0 + 1e-9) + 1e-9))
            d = _point_triangle_distance(p[which], self._corners[tri])
            best = np.full(len(p), np.inf)
            np.minimum.at(best, which, d)
            out[start : start + chunk] = best <= tol
        return out

    def fits(self, rotations: np.ndarray) -> np.ndarray:
        """(K,) bool: does each (3, 3) rotation keep every sample within the tolerance?"""
        ok = np.zeros(len(rotations), dtype=bool)
        if len(rotations) == 0:
            return ok
        quick = np.flatnonzero(self._within(rotations, self._quick))
        if len(quick):
            ok[quick] = self._within(rotations[quick], None)
        return ok


def _point_triangle_distance(points: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """(P,) distance of each point (P, 3) to its triangle (P, 3, 3), in float64.

    The nearest point is the projection onto the plane when that falls inside the
    triangle, else the nearest point of one of its edges.
    """
    a, b, c = corners[:, 0], corners[:, 1], corners[:, 2]
    normal = np.cross(b - a, c - a)
    norm2 = np.einsum("ij,ij->i", normal, normal)
    inside = norm2 > 0
    for u, v in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("ij,ij->i", np.cross(v - u, points - u), normal) >= 0
    plane = np.abs(np.einsum("ij,ij->i", points - a, normal)) / np.sqrt(np.maximum(norm2, 1e-300))
    best = np.where(inside, plane, np.inf)
    for u, v in ((a, b), (b, c), (c, a)):
        edge = v - u
        along = np.einsum("ij,ij->i", points - u, edge) / np.maximum(
            np.einsum("ij,ij->i", edge, edge), 1e-300
        )
        foot = u + np.clip(along, 0.0, 1.0)[:, None] * edge
        best = np.minimum(best, np.linalg.norm(points - foot, axis=1))
    return best


# --------------------------------------------------------------------------- candidates
