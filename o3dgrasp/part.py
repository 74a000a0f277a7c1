"""The part: a checked triangle mesh in millimetres, with its centre of gravity.

Vertices stay in the input file's own frame (only scaled to mm); results are reported in
that frame and converted back to the file's units on output.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import InvalidInputError
from .settings import UNITS_TO_MM, check_units

__all__ = ["Part", "load_part", "make_part", "mesh_properties"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class Part:
    """A workpiece mesh in the object frame (the file's axes), in millimetres.

    Attributes
    ----------
    path : str
        The file it came from, as given.
    units : str
        The file's length unit (``mm``, ``m`` or ``in``); results are reported in it.
    vertices_mm : (N, 3) float64
        Unique vertices, object frame, mm.
    triangles : (M, 3) int64
        Non-degenerate triangles indexing ``vertices_mm``.
    closed : bool
        Every edge is shared by exactly two consistently oriented triangles, so the mesh
        bounds a solid and its volume and centre of mass are defined.
    volume_mm3 : float or None
        Enclosed volume (closed meshes only).
    area_mm2 : float
        Total surface area.
    center_of_gravity_mm : (3,) float64
        Centre of mass of the uniform solid (closed mesh) or area-weighted surface
        centroid (open mesh), object frame, mm.
    seen_from : (3,) float64 or None
        For a one-sided scan: unit vector, object frame, from the part towards the
        sensor; only the view facing it is used.  None for a CAD mesh.
    """

    path: str
    units: str
    vertices_mm: np.ndarray
    triangles: np.ndarray
    closed: bool
    volume_mm3: float | None
    area_mm2: float
    center_of_gravity_mm: np.ndarray
    seen_from: np.ndarray | None = None

    @property
    def mm_per_unit(self) -> float:
        return UNITS_TO_MM[self.units]

    @property
    def bbox_mm(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices_mm.min(axis=0), self.vertices_mm.max(axis=0)


def mesh_properties(
    vertices: np.ndarray, triangles: np.ndarray
) -> tuple[bool, float | None, float, np.ndarray]:
    """Closedness, volume, area and centre of gravity of a triangle mesh.

    Returns
    -------
    closed : bool
    volume : float or None
        Absolute enclosed volume when closed.
    area : float
    center_of_gravity : (3,) float64
        Solid centre of mass when closed, else the area-weighted surface centroid.
    """
    v0, v1, v2 = (vertices[triangles[:, k]] for k in range(3))
    cross = np.cross(v1 - v0, v2 - v0)
    areas = 0.5 * np.linalg.norm(cross, axis=1)
    area = float(areas.sum())
    closed = is_closed(triangles)
    if closed:
        # Signed tetrahedra against a reference point inside the bounding box keep the
        # sums well conditioned for parts far from the origin.
        ref = vertices.mean(axis=0)
        a, b, c = v0 - ref, v1 - ref, v2 - ref
        six_vol = np.einsum("ij,ij->i", a, np.cross(b, c))
        volume = float(six_vol.sum()) / 6.0
        if abs(volume) > 1e-12 * max(area, 1.0) ** 1.5:
            centroid = ref + (six_vol[:, None] * (a + b + c)).sum(axis=0) / (4.0 * six_vol.sum())
            return True, abs(volume), area, centroid
        closed = False  # a closed but flat (zero-volume) shell has no solid centre
    centroid = (areas[:, None] * (v0 + v1 + v2) / 3.0).sum(axis=0) / area
    return closed, None, area, centroid


def is_closed(triangles: np.ndarray) -> bool:
    """True if every edge is used once in each direction (closed, consistently oriented)."""
    directed = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    n = int(directed.max()) + 1
    forward = directed[:, 0] * n + directed[:, 1]
    if len(np.unique(forward)) != len(forward):
        return False  # an edge used twice in the same direction: inconsistent or non-manifold
    backward = directed[:, 1] * n + directed[:, 0]
    return bool(np.isin(forward, backward, assume_unique=True).all())


def reject_non_finite(points: np.ndarray, *, path: str, what: str) -> None:
    """Raise :class:`InvalidInputError` naming how many rows of (N, 3) *points* are NaN/inf."""
    bad = ~np.isfinite(points).all(axis=1)
    if bad.any():
        raise InvalidInputError(
            f"{path}: {int(bad.sum())} {what} have NaN or infinite coordinates "
            f"(first at index {int(np.flatnonzero(bad)[0])})"
        )


def make_part(
    vertices: np.ndarray,
    triangles: np.ndarray,
    *,
    path: str = "<memory>",
    units: str = "mm",
    seen_from: np.ndarray | None = None,
) -> Part:
    """Check a raw mesh and build a :class:`Part` (vertices scaled from *units* to mm).

    Duplicate vertices are merged (STL stores every triangle corner separately) and
    degenerate triangles dropped.  *seen_from* marks a one-sided scan (see
    :attr:`Part.seen_from`).

    Raises
    ------
    InvalidInputError
        Unknown units, NaN/inf vertices, no triangles, out-of-range indices, or no
        triangle with a non-zero area.
    """
    check_units(units)
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
        raise InvalidInputError(f"{path}: the mesh has no vertices")
    if triangles.ndim != 2 or triangles.shape[1] != 3 or len(triangles) == 0:
        raise InvalidInputError(f"{path}: the mesh has no triangles")
    reject_non_finite(vertices, path=path, what="vertices")
    if triangles.min() < 0 or triangles.max() >= len(vertices):
        raise InvalidInputError(f"{path}: triangle indices out of range")
    unique, inverse = np.unique(vertices, axis=0, return_inverse=True)
    triangles = inverse.reshape(-1)[triangles]
    v0, v1, v2 = (unique[triangles[:, k]] for k in range(3))
    area2 = np.linalg.norm(np.cross(v1 - v0, v2 - v0), axis=1)
    scale = float(np.ptp(unique, axis=0).max())
    keep = area2 > (1e-12 * scale * scale)
    if not keep.any():
        raise InvalidInputError(f"{path}: every triangle has zero area")
    triangles = triangles[keep]
    used = np.unique(triangles)
    remap = np.full(len(unique), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    vertices_mm = unique[used] * UNITS_TO_MM[units]
    triangles = remap[triangles]
    closed, volume, area, cog = mesh_properties(vertices_mm, triangles)
    extent = float(np.ptp(vertices_mm, axis=0).max())
    if units == "mm" and extent < 2.0:
        logger.warning(
            "%s: the part is only %.3g mm across; if the file is in metres, pass --units m",
            path,
            extent,
        )
    return Part(
        path, units, vertices_mm, triangles, closed, volume, area, cog, _direction(seen_from)
    )


def _direction(seen_from) -> np.ndarray | None:
    if seen_from is None:
        return None
    d = np.asarray(seen_from, dtype=np.float64).reshape(-1)
    norm = float(np.linalg.norm(d)) if d.shape == (3,) else 0.0
    if not (np.isfinite(norm) and norm > 0):
        raise InvalidInputError(f"`seen_from` must be a non-zero 3-vector, got {seen_from!r}")
    return d / norm


def load_part(
    path: str | os.PathLike[str],
    *,
    units: str = "mm",
    source: str | None = None,
    pixel_size_mm: float = 1.0,
    options: Mapping[str, Any] | None = None,
) -> Part:
    """Load a part from a mesh (STL, OBJ, PLY, OFF, GLB/GLTF), a scan, or a plugin's format.

    The file is read by a geometry source (:mod:`o3dgrasp.sources`): the one named by
    *source*, or else the first installed source that accepts the file by its content
    (a PLY with faces is a mesh, one without faces a point cloud).

    Parameters
    ----------
    path : path-like
        The part file.
    units : {"mm", "m", "in"}
        The file's length unit; everything inside works in mm and results are reported
        back in this unit.
    source : str, optional
        Name of the source to read it with (``o3dgrasp sources`` lists them).
    pixel_size_mm : float
        The pixel size the part will be projected at; a point cloud is resolved at it
        (pass the same value as ``Settings.pixel_size_mm``).  Meshes ignore it.
    options : mapping, optional
        Source-specific options, e.g. ``{"sensor": "-z"}`` for a point cloud.

    Returns
    -------
    Part

    Examples
    --------
    >>> part = load_part("samples/parts/plate_holes.stl")  # doctest: +SKIP
    >>> part.center_of_gravity_mm  # doctest: +SKIP
    >>> scan = load_part("scan.ply", pixel_size_mm=0.5, options={"sensor": "+z"})  # doctest: +SKIP
    """
    from .settings import _positive
    from .sources import LoadOptions, read_geometry

    check_units(units)
    load_options = LoadOptions(
        units=units,
        pixel_size_mm=_positive("pixel_size_mm", pixel_size_mm),
        params=options or {},
    )
    name, geometry = read_geometry(path, load_options, source=source)
    if geometry.summary:
        logger.info("%s: read by the %r source: %s", path, name, geometry.summary)
    return make_part(
        geometry.vertices,
        geometry.triangles,
        path=str(path),
        units=geometry.units,
        seen_from=geometry.seen_from,
    )
