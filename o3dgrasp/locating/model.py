"""What identifies a flat part, modelled once per run: its planar faces and its surface.

A **face** is a set of coplanar triangles of the mesh (same unit normal within 1e-3, same
offset within 0.02 mm) covering at least :data:`MIN_FACE_SHARE` of the largest one; a
plate has two (top and bottom), an L-bracket four.  Each face keeps a right-handed frame
``(u, v, n)`` with ``n`` its outward normal, its outline (the edges of its triangles
used once, sampled every :data:`OUTLINE_STEP_MM`) and its triangles in that frame for
rasterising.  Seen from outside (from the sensor), a face's ``(u, v)`` coordinates are
the ones the scan shows, so a part lying upside down shows its bottom face, with no
mirroring to undo.

The **surface samples** (about one per :data:`SAMPLE_AREA_MM2`, spread by area,
deterministic) with their normals are what a pose is verified with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .._open3d import import_open3d
from ..part import Part

__all__ = ["Face", "PartModel", "bilinear", "build_model", "hull_extents"]

#: A face must cover at least this share of the part's largest face.
MIN_FACE_SHARE = 0.2
#: ... and at least this area, mm².
MIN_FACE_AREA_MM2 = 150.0
#: At most this many faces per part (the largest).
MAX_FACES = 8
#: Outline samples are this far apart, mm.
OUTLINE_STEP_MM = 0.25
#: One surface sample per this much area, mm².
SAMPLE_AREA_MM2 = 3.0


@dataclass(frozen=True, slots=True)
class Face:
    """One planar face: frame, outline and triangles (object frame, mm)."""

    origin_mm: np.ndarray
    u: np.ndarray
    v: np.ndarray
    normal: np.ndarray
    area_mm2: float
    radius_mm: float
    outline_uv: np.ndarray
    triangles_uv: np.ndarray
    segments_uv: np.ndarray
    """The outline's edges, ``(K, 2, 2)``: start and end in face coordinates."""
    _masks: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def width_mm(self) -> float:
        """The face's least width (over every direction in its plane), mm."""
        w = self._masks.get("width")
        if w is None:
            w = hull_extents(self.triangles_uv.reshape(-1, 2))[1]
            self._masks["width"] = w
        return w

    @property
    def frame(self) -> np.ndarray:
        """``object_from_face``: 4 x 4 with columns u, v, n and the origin."""
        m = np.eye(4)
        m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = self.u, self.v, self.normal, self.origin_mm
        return m

    def sdf(self) -> tuple[np.ndarray, float, float]:
        """Signed distance to the face's outline on a fine grid (negative on material, mm),
        the grid's corner (face coordinates: u and v of cell (0, 0)'s corner) and its cell."""
        cached = self._masks.get("sdf")
        if cached is None:
            cached = _signed_distance(self)
            self._masks["sdf"] = cached
        return cached

    def mask(self, cell_mm: float, size: int) -> np.ndarray:
        """The face's material on a ``size x size`` grid of *cell_mm* cells, the origin at the
        centre of cell ``(size // 2, size // 2)``; row ~ v, column ~ u; the share of each
        cell covered (4 x 4 samples per cell), float32."""
        key = (round(cell_mm, 9), size)
        if key not in self._masks:
            self._masks[key] = _raster(self.triangles_uv, cell_mm, size)
        return self._masks[key]


@dataclass(frozen=True, slots=True)
class PartModel:
    """A part as ``locate`` looks for it."""

    name: str
    part: Part
    faces: tuple[Face, ...]
    samples_mm: np.ndarray
    sample_normals: np.ndarray
    sample_area_mm2: float
    extent_mm: float
    scene: object = field(repr=False, compare=False)

    @property
    def bent(self) -> bool:
        """Whether the part's faces are not all parallel (a bracket, a channel)."""
        n = np.array([f.normal for f in self.faces])
        return bool(len(n) > 1 and np.abs(n @ n[0]).min() < 0.9)

    def distance_mm(self, points_object_mm: np.ndarray) -> np.ndarray:
        """Distance of object-frame points to the part's surface."""
        o3d = import_open3d()
        q = o3d.core.Tensor(np.ascontiguousarray(points_object_mm, np.float32))
        return self.scene.compute_distance(q).numpy().astype(np.float64)


def build_model(name: str, part: Part) -> PartModel:
    """The faces and surface samples of *part* (see the module docstring)."""
    o3d = import_open3d()
    v, t = part.vertices_mm, part.triangles
    tri = v[t]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    double = np.linalg.norm(cross, axis=1)
    area = 0.5 * double
    normal = cross / np.maximum(double, 1e-300)[:, None]
    faces = _faces(v, t, normal, area)
    samples, normals = _surface_samples(tri, normal, area)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(v.astype(np.float32), t.astype(np.uint32))
    extent = float(np.linalg.norm(np.ptp(v, axis=0)))
    total = float(area.sum())
    return PartModel(
        name, part, faces, samples, normals, total / max(len(samples), 1), extent, scene
    )


def _faces(v, t, normal, area) -> tuple[Face, ...]:
    centroid = v[t].mean(axis=1)
    offset = np.einsum("ij,ij->i", normal, centroid)
    key = np.concatenate(
        [np.round(normal * 1000.0), np.round(offset / 0.02)[:, None]], axis=1
    ).astype(np.int64)
    groups, inverse = np.unique(key, axis=0, return_inverse=True)
    inverse = inverse.ravel()
    totals = np.bincount(inverse, weights=area, minlength=len(groups))
    largest = float(totals.max())
    keep = np.flatnonzero(totals >= max(MIN_FACE_SHARE * largest, MIN_FACE_AREA_MM2))
    keep = keep[np.lexsort((np.arange(len(keep)), -totals[keep]))][:MAX_FACES]
    out = []
    for g in keep:
        members = np.flatnonzero(inverse == g)
        w = area[members]
        n = normal[members].T @ w
        n /= np.linalg.norm(n)
        origin = (centroid[members] * w[:, None]).sum(axis=0) / w.sum()
        u = _in_plane_axis(n)
        vv = np.cross(n, u)
        axes = np.stack([u, vv], axis=1)
        tri_uv = (v[t[members]] - origin) @ axes
        edges = np.sort(np.concatenate([t[members][:, [0, 1]], t[members][:, [1, 2]],
                                        t[members][:, [2, 0]]]), axis=1)  # fmt: skip
        unique, counts = np.unique(edges, axis=0, return_counts=True)
        border = unique[counts == 1]
        segments = np.stack([(v[border[:, 0]] - origin) @ axes, (v[border[:, 1]] - origin) @ axes],
                            axis=1)  # fmt: skip
        outline = _sample_segments(segments[:, 0], segments[:, 1])
        radius = float(np.linalg.norm(tri_uv.reshape(-1, 2), axis=1).max())
        out.append(Face(origin, u, vv, n, float(w.sum()), radius, outline, tri_uv, segments))
    return tuple(out)


def _in_plane_axis(n: np.ndarray) -> np.ndarray:
    """A deterministic unit axis perpendicular to *n* (object x made perpendicular, else y)."""
    helper = np.eye(3)[0] if abs(n[0]) < 0.9 else np.eye(3)[1]
    u = helper - (helper @ n) * n
    return u / np.linalg.norm(u)


def _sample_segments(a: np.ndarray, b: np.ndarray, step_mm: float = OUTLINE_STEP_MM) -> np.ndarray:
    """Points every *step_mm* along the segments ``a[i] -> b[i]`` (2-D)."""
    length = np.linalg.norm(b - a, axis=1)
    count = np.maximum(np.ceil(length / step_mm).astype(np.int64), 1)
    which = np.repeat(np.arange(len(a)), count)
    first = np.cumsum(count) - count
    k = np.arange(int(count.sum())) - np.repeat(first, count)
    f = (k + 0.5) / count[which]
    return a[which] + f[:, None] * (b[which] - a[which])


def _surface_samples(tri, normal, area) -> tuple[np.ndarray, np.ndarray]:
    """Points spread by area (a stratified, deterministic pattern per triangle)."""
    count = np.maximum(np.round(area / SAMPLE_AREA_MM2).astype(np.int64), 0)
    count[area > 0.25 * SAMPLE_AREA_MM2] = np.maximum(count[area > 0.25 * SAMPLE_AREA_MM2], 1)
    which = np.repeat(np.arange(len(tri)), count)
    first = np.cumsum(count) - count
    k = np.arange(int(count.sum())) - np.repeat(first, count)
    # A low-discrepancy pattern in the unit square (golden-ratio lattice), folded into the
    # triangle: even, and the same for the same mesh.
    n = count[which].astype(np.float64)
    a = (k + 0.5) / n
    b = np.mod(k * 0.6180339887498949 + 0.5 / n, 1.0)
    flip = a + b > 1
    a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
    t = tri[which]
    points = t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])
    return points, normal[which]


def _raster(tri_uv: np.ndarray, cell_mm: float, size: int) -> np.ndarray:
    """Coverage of a ``size x size`` grid by the triangles (4 x 4 point samples per cell)."""
    import cv2

    sub = 4
    fine = np.zeros((size * sub, size * sub), np.uint8)
    scale = sub / cell_mm
    centre = (size // 2 + 0.5) * sub  # the origin in fine pixel units
    shift = 4
    pts = np.round((tri_uv * scale + centre - 0.5) * (1 << shift)).astype(np.int32)
    cv2.fillPoly(fine, list(pts), 1, lineType=cv2.LINE_8, shift=shift)
    coarse = fine.reshape(size, sub, size, sub).sum(axis=(1, 3)).astype(np.float32)
    return coarse / (sub * sub)


#: The fine signed-distance field of a face: cell and margin, mm.
SDF_CELL_MM = 0.5
SDF_MARGIN_MM = 12.0
#: ... within this of the outline, exact distances to the outline sampled this finely, mm.
SDF_EXACT_BAND_MM = 3.0
SDF_EXACT_STEP_MM = 0.05


def _signed_distance(face: Face) -> tuple[np.ndarray, float, float]:
    import cv2

    cell = SDF_CELL_MM
    size = 2 * math.ceil((face.radius_mm + SDF_MARGIN_MM) / cell) + 1
    material = (face.mask(cell, size) >= 0.5).astype(np.uint8)
    outside = cv2.distanceTransform(1 - material, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    inside = cv2.distanceTransform(material, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    sdf = ((outside - inside) * cell).astype(np.float64)
    # A cell's distance is to the nearest cell centre of the other kind: half a cell more
    # than to the boundary between them.
    sdf = np.where(sdf > 0, sdf - 0.5 * cell, sdf + 0.5 * cell)
    corner = -(size // 2 + 0.5) * cell
    # That boundary runs along cell edges, up to half a cell off the outline.  Near it, the
    # distance is measured to the outline itself (samples every SDF_EXACT_STEP_MM: within
    # half of that), the sign kept (wrong only within an eighth of a cell of the outline).
    from scipy.spatial import cKDTree

    rows, cols = np.nonzero(np.abs(sdf) < SDF_EXACT_BAND_MM)
    if len(rows) and len(face.segments_uv):
        dense = _sample_segments(face.segments_uv[:, 0], face.segments_uv[:, 1], SDF_EXACT_STEP_MM)
        centres = corner + (np.stack([cols, rows], axis=1) + 0.5) * cell  # (u, v)
        exact, _ = cKDTree(dense).query(centres)
        sdf[rows, cols] = np.where(sdf[rows, cols] < 0, -exact, exact)
    return sdf, corner, cell


def hull_extents(points_2d: np.ndarray) -> tuple[float, float]:
    """The diameter and the least width of a 2-D point set, from its convex hull: the
    largest distance between two hull points, and (rotating calipers) over the hull's
    edges the largest distance of a hull point from the edge's line, smallest over the
    edges.  A set inside another is neither longer nor wider."""
    from scipy.spatial import ConvexHull, QhullError

    if len(points_2d) < 3:
        return 0.0, 0.0
    try:
        hull = points_2d[ConvexHull(points_2d).vertices]
    except QhullError:
        return 0.0, 0.0
    d = hull[:, None, :] - hull[None, :, :]
    diameter = float(np.sqrt((d * d).sum(axis=2).max()))
    edge = np.roll(hull, -1, axis=0) - hull
    length = np.linalg.norm(edge, axis=1)
    ok = length > 1e-12
    normal = np.stack([-edge[ok, 1], edge[ok, 0]], axis=1) / length[ok, None]
    depth = np.abs(np.einsum("ekd,ed->ek", hull[None, :, :] - hull[ok][:, None, :], normal))
    return diameter, float(depth.max(axis=1).min())


def face_cell(face: Face, cell_mm: float) -> int:
    """The grid size (odd) that holds the face at any turn."""
    return 2 * math.ceil(face.radius_mm / cell_mm + 1.5) + 1


def bilinear(field: np.ndarray, rc: np.ndarray, cell: float):
    """The bilinear interpolant of *field* at fractional (row, col) *rc* (cell-centre
    units), and its gradient per mm along (x = col, y = row)."""
    h, w = field.shape
    r = np.clip(rc[:, 0], 0.0, h - 1.000001)
    c = np.clip(rc[:, 1], 0.0, w - 1.000001)
    r0, c0 = r.astype(np.int64), c.astype(np.int64)
    fr, fc = r - r0, c - c0
    flat = field.ravel()
    i = r0 * w + c0
    f00, f01, f10, f11 = flat[i], flat[i + 1], flat[i + w], flat[i + w + 1]
    top = f00 + fc * (f01 - f00)
    bottom = f10 + fc * (f11 - f10)
    value = top + fr * (bottom - top)
    d_col = ((1 - fr) * (f01 - f00) + fr * (f11 - f10)) / cell
    d_row = (bottom - top) / cell
    return value, d_col, d_row
