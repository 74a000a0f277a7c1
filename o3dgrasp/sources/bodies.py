"""The bodies of a part file: its triangles split into connected solids, nested ones joined.

A file may hold several bodies: two plates 300 mm apart in one STL, the solids of a STEP
assembly. Treated as one part they would put the centre of gravity in the gap between them
and count overlapping material twice, so every source's mesh is split here before it
becomes a :class:`~o3dgrasp.part.Part`:

1. **pieces**: triangles that share a vertex (after merging vertices with equal
   coordinates, as an STL stores every corner separately) are one piece; connected
   components of the vertex graph (scipy.sparse.csgraph);
2. **nesting**: a piece whose vertices all lie inside a closed piece (ray parity against its
   surface, Open3D's ray caster) is part of that body. An inward-facing closed shell (a void,
   negative volume) is kept, so the body's volume is the material's; anything else inside
   (a solid exported twice, a loose surface) adds no material and is set aside;
3. **order**: bodies are numbered from 1, largest surface area first.

Sources that know their bodies (a STEP file's named parts) pass them as groups; each group
is split and nested on its own. Coordinates are in the file's units and frame throughout.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["BodyTriangles", "split_bodies"]

logger = logging.getLogger(__name__)

#: Up to this many vertices of a piece are tested for lying inside another piece.
_SAMPLE_VERTICES = 64
#: Ray directions of the parity test (a majority vote guards against a ray that grazes
#: an edge); irrational-looking so that they are parallel to no CAD face.
_RAY_DIRECTIONS = np.array(
    [[0.5366, 0.6153, 0.5776], [-0.6321, 0.4192, -0.6517], [0.2871, -0.8813, 0.3753]]
)


@dataclass(frozen=True, slots=True)
class BodyTriangles:
    """One body, as rows of the source's triangle array.

    Attributes
    ----------
    triangles : (K,) int64
        Indices into the source's triangles, in their original order.
    name : str
        The name the file gives it (a STEP part), else "".
    area : float
        Surface area, in the file's units squared (the ordering key).
    set_aside : int
        Triangles of pieces inside this body that add no material (not in ``triangles``).
    """

    triangles: np.ndarray
    name: str = ""
    area: float = 0.0
    set_aside: int = 0


@dataclass(frozen=True, slots=True)
class _Pieces:
    """Connected pieces of a mesh: per-triangle labels and per-piece properties."""

    label: np.ndarray  # (M,) piece of each triangle
    count: int
    closed: np.ndarray  # (P,) bool: every edge used once in each direction
    volume: np.ndarray  # (P,) signed enclosed volume (meaningful where closed)
    area: np.ndarray  # (P,)
    lo: np.ndarray  # (P, 3) bounding boxes
    hi: np.ndarray


def split_bodies(
    vertices: np.ndarray,
    triangles: np.ndarray,
    *,
    groups: Sequence[tuple[str, np.ndarray]] = (),
) -> list[BodyTriangles]:
    """Split a mesh into its bodies (see the module docstring), largest first.

    Parameters
    ----------
    vertices : (N, 3) float64
    triangles : (M, 3) int64
        Valid indices into *vertices*.
    groups : sequence of (name, (K,) int64), optional
        Named sets of triangles that a source knows to be separate parts (a STEP file's
        parts); each is split into its solids on its own. Default: the whole mesh.

    Returns
    -------
    list of BodyTriangles
        Every triangle belongs to one body or is counted in a body's ``set_aside``.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64)
    if not groups:
        groups = [("", np.arange(len(triangles)))]
    merged = merged_vertices(vertices)
    bodies: list[BodyTriangles] = []
    for name, rows in groups:
        rows = np.asarray(rows, dtype=np.int64)
        found = _nest(vertices, triangles, rows, merged=merged)
        for k, (members, aside, area) in enumerate(found, start=1):
            label = name if len(found) == 1 or not name else f"{name}#{k}"
            bodies.append(BodyTriangles(members, label, area, aside))
    return [bodies[i] for i in _body_order(vertices, triangles, bodies)]


#: Bodies whose areas differ by less than this (relative) are equal in size.
_EQUAL_AREA = 1e-6


def _body_order(vertices, triangles, bodies: list[BodyTriangles]) -> list[int]:
    """Largest area first; bodies of equal area (within :data:`_EQUAL_AREA`) by the centre
    of their bounding box, x, then y, then z: a defined order for a file's equal bodies."""
    by_area = sorted(range(len(bodies)), key=lambda i: -bodies[i].area)
    centres = []
    for b in bodies:
        p = vertices[triangles[b.triangles]].reshape(-1, 3)
        centres.append(tuple(0.5 * (p.min(axis=0) + p.max(axis=0))) if len(p) else (0.0,) * 3)
    order: list[int] = []
    start = 0
    while start < len(by_area):
        top = bodies[by_area[start]].area
        end = start + 1
        while end < len(by_area) and bodies[by_area[end]].area >= top * (1.0 - _EQUAL_AREA):
            end += 1
        order += sorted(by_area[start:end], key=lambda i: centres[i])
        start = end
    return order


def merged_vertices(vertices: np.ndarray) -> np.ndarray:
    """For each vertex, the index of its coordinates among the distinct ones, (N,) int64.

    Exact (coordinates equal to the bit, -0 and +0 alike), by a lexicographic sort of the
    coordinates' bit patterns: several times faster than ``np.unique(axis=0)``.
    """
    bits = np.ascontiguousarray(np.asarray(vertices, dtype=np.float64) + 0.0).view(np.int64)
    if len(bits) == 0:
        return np.zeros(0, dtype=np.int64)
    order = np.lexsort((bits[:, 2], bits[:, 1], bits[:, 0]))
    ordered = bits[order]
    new = np.ones(len(ordered), dtype=bool)
    new[1:] = np.any(ordered[1:] != ordered[:-1], axis=1)
    merged = np.empty(len(bits), dtype=np.int64)
    merged[order] = np.cumsum(new) - 1
    return merged


def _nest(
    vertices: np.ndarray, triangles: np.ndarray, rows: np.ndarray, *, merged: np.ndarray
) -> list[tuple[np.ndarray, int, float]]:
    """The bodies of the triangles *rows*: (rows of the body, set-aside count, area)."""
    if len(rows) == 0:
        return []
    tri = triangles[rows]
    count, label = _labels(merged[tri])
    if count == 1:  # the common case: no properties needed
        return [(rows, 0, float(_areas(vertices, tri).sum()))]
    pieces = _pieces(vertices, tri, merged[tri], count=count, label=label)
    # Outer pieces first: a container is always bigger than what it holds.
    box_volume = np.prod(pieces.hi - pieces.lo, axis=1)
    order = np.argsort(-box_volume, kind="stable")
    members: list[list[int]] = []  # pieces making up each body, its outer piece first
    aside: list[int] = []
    owner = np.full(pieces.count, -1)
    scenes: dict = {}  # body -> (pieces it had, its ray-casting scene)
    for p in order:
        host = _container(vertices, tri, pieces, piece=p, members=members, scenes=scenes)
        if host is None:
            owner[p] = len(members)
            members.append([p])
            aside.append(0)
        elif pieces.closed[p] and pieces.volume[p] < 0:
            owner[p] = host  # a void: keeps the body's volume right
            members[host].append(p)
        else:
            aside[host] += int(np.count_nonzero(pieces.label == p))
    if sum(aside):
        logger.info(
            "%d triangles inside another body add no material and are set aside", sum(aside)
        )
    keep = owner[pieces.label]
    result = []
    for b in range(len(members)):
        area = float(sum(pieces.area[p] for p in members[b]))
        result.append((rows[keep == b], aside[b], area))
    return result


def _labels(t: np.ndarray) -> tuple[int, np.ndarray]:
    """Connected pieces of triangles *t* (indices of merged vertices): count, (M,) labels."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = int(t.max()) + 1
    a = np.concatenate([t[:, 0], t[:, 1]])
    b = np.concatenate([t[:, 1], t[:, 2]])
    graph = coo_matrix((np.ones(len(a), dtype=np.int8), (a, b)), shape=(n, n))
    _, vertex_label = connected_components(graph, directed=False)
    # Vertices no triangle uses are components too: number only the triangles' pieces.
    pieces, label = np.unique(vertex_label[t[:, 0]], return_inverse=True)
    return len(pieces), label.reshape(-1)


def _areas(vertices: np.ndarray, tri: np.ndarray) -> np.ndarray:
    p = vertices[tri]
    return 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)


def _pieces(
    vertices: np.ndarray, tri: np.ndarray, t: np.ndarray, *, count: int, label: np.ndarray
) -> _Pieces:
    """Closedness, volume, area and box of each piece (*t*: *tri* on merged vertices)."""
    n = int(t.max()) + 1
    # Closed: every directed edge has its reverse and none is used twice.
    edges = np.concatenate([t[:, [0, 1]], t[:, [1, 2]], t[:, [2, 0]]])
    forward = edges[:, 0] * n + edges[:, 1]
    backward = edges[:, 1] * n + edges[:, 0]
    order = np.argsort(forward)
    ordered = forward[order]
    at = np.minimum(np.searchsorted(ordered, backward), len(ordered) - 1)
    bad = ordered[at] != backward  # no edge runs the other way
    twice = ordered[1:] == ordered[:-1]
    bad[order[1:][twice]] = True  # one way twice
    closed = np.ones(count, dtype=bool)
    closed[np.tile(label, 3)[bad]] = False

    p = vertices[tri]  # (M, 3, 3), original coordinates
    order = np.argsort(label, kind="stable")
    starts = np.searchsorted(label[order], np.arange(count))
    lo = np.minimum.reduceat(p.min(axis=1)[order], starts, axis=0)
    hi = np.maximum.reduceat(p.max(axis=1)[order], starts, axis=0)
    ref = 0.5 * (lo + hi)[label]  # per-piece reference: well conditioned far from 0
    a0, a1, a2 = p[:, 0] - ref, p[:, 1] - ref, p[:, 2] - ref
    six_vol = np.einsum("ij,ij->i", a0, np.cross(a1, a2))
    volume = np.bincount(label, weights=six_vol, minlength=count) / 6.0
    areas = 0.5 * np.linalg.norm(np.cross(a1 - a0, a2 - a0), axis=1)
    area = np.bincount(label, weights=areas, minlength=count)
    return _Pieces(label, count, closed, volume, area, lo, hi)


def _container(
    vertices: np.ndarray, tri: np.ndarray, pieces: _Pieces, *, piece: int, members, scenes
) -> int | None:
    """The body whose material holds every tested vertex of piece *piece*, if any."""
    if not members:
        return None
    outer = np.array([body[0] for body in members])
    candidates = np.flatnonzero(
        pieces.closed[outer]
        & (pieces.volume[outer] > 0)
        & np.all(pieces.lo[outer] <= pieces.lo[piece], axis=1)
        & np.all(pieces.hi[outer] >= pieces.hi[piece], axis=1)
    )
    if len(candidates) == 0:
        return None
    mine = np.unique(tri[pieces.label == piece].reshape(-1))
    if len(mine) > _SAMPLE_VERTICES:
        mine = mine[np.linspace(0, len(mine) - 1, _SAMPLE_VERTICES).astype(np.int64)]
    for b in candidates:
        cached = scenes.get(b)
        if cached is None or cached[0] != len(members[b]):
            surface = tri[np.isin(pieces.label, members[b])]
            cached = scenes[b] = (len(members[b]), _Surface(vertices, surface))
        if cached[1].inside(vertices[mine]).all():
            return int(b)
    return None


class _Surface:
    """A closed surface for point-in-solid tests: odd crossings along a ray, by a majority
    of three rays (a ray that grazes an edge is outvoted)."""

    def __init__(self, vertices: np.ndarray, tri: np.ndarray) -> None:
        from .._open3d import import_open3d

        self._o3d = o3d = import_open3d()
        used, local = np.unique(tri.reshape(-1), return_inverse=True)
        # The ray caster works in float32: centre the surface so far-off parts keep precision.
        self._centre = 0.5 * (vertices[used].min(axis=0) + vertices[used].max(axis=0))
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(
            (vertices[used] - self._centre).astype(np.float32),
            local.reshape(-1, 3).astype(np.uint32),
        )

    def inside(self, points: np.ndarray) -> np.ndarray:
        """(P,) bool for (P, 3) points."""
        d = _RAY_DIRECTIONS / np.linalg.norm(_RAY_DIRECTIONS, axis=1, keepdims=True)
        origins = np.repeat((points - self._centre)[:, None, :], len(d), axis=1)
        rays = np.concatenate([origins, np.broadcast_to(d, origins.shape)], axis=2)
        tensor = self._o3d.core.Tensor(np.ascontiguousarray(rays, dtype=np.float32))
        counts = self._scene.count_intersections(tensor).numpy()
        return (counts % 2 == 1).sum(axis=1) * 2 > len(d)
