"""The part: a checked triangle mesh in millimetres, with its centre of gravity.

Vertices stay in the input file's own frame (only scaled to mm); results are reported in
that frame and converted back to the file's units on output.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _checks
from .errors import InvalidInputError
from .settings import UNITS_TO_MM, check_units

__all__ = [
    "Body",
    "Part",
    "PartRequest",
    "load_bodies",
    "load_part",
    "make_part",
    "mesh_properties",
]

logger = logging.getLogger(__name__)

#: A part read as mm that is smaller than this across is most likely in metres.
_TINY_MM = 2.0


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
    body : str
        Which body of its file this is, as ``--body`` picks it (its name, else its
        index); "" when the file holds one body.
    plane_normals : (M, 3) float64 or None
        For each triangle on a planar CAD face (a STEP file's B-rep), the plane's exact
        unit normal; NaN rows for the other triangles.  None when the source knows no
        faces (meshes, scans).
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
    body: str = ""
    plane_normals: np.ndarray | None = None

    @property
    def mm_per_unit(self) -> float:
        return UNITS_TO_MM[self.units]

    @property
    def probably_metres(self) -> bool:
        """Read as mm but under 2 mm across: most likely a file in metres (``--units m``)."""
        extent = float(np.ptp(self.vertices_mm, axis=0).max())
        return self.units == "mm" and extent < _TINY_MM

    @property
    def bbox_mm(self) -> tuple[np.ndarray, np.ndarray]:
        return self.vertices_mm.min(axis=0), self.vertices_mm.max(axis=0)


def mesh_properties(
    vertices: np.ndarray, triangles: np.ndarray, *, closed: bool | None = None
) -> tuple[bool, float | None, float, np.ndarray]:
    """Closedness, volume, area and centre of gravity of a triangle mesh.

    *closed* overrides the edge test (:func:`is_closed`) when the caller judged it on a
    fuller triangle set (with zero-area slivers that the volume sum does not need).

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
    closed = is_closed(triangles) if closed is None else closed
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


def make_part(
    vertices: np.ndarray,
    triangles: np.ndarray,
    *,
    path: str = "<memory>",
    units: str = "mm",
    seen_from: np.ndarray | None = None,
    body: str = "",
    plane_normals: np.ndarray | None = None,
) -> Part:
    """Check a raw mesh and build a :class:`Part` (vertices scaled from *units* to mm).

    Duplicate vertices are merged (STL stores every triangle corner separately) and
    degenerate triangles dropped.  *seen_from* marks a one-sided scan (see
    :attr:`Part.seen_from`); *body* and *plane_normals* (one row per triangle) are kept
    as :attr:`Part.body` and :attr:`Part.plane_normals`.

    Raises
    ------
    InvalidInputError
        Unknown units, NaN/inf vertices, no triangles, out-of-range indices, or no
        triangle with a non-zero area.
    """
    check_units(units)
    vertices, triangles = _checked_mesh(vertices, triangles, path=path)
    unique, inverse = np.unique(vertices, axis=0, return_inverse=True)
    triangles = inverse.reshape(-1)[triangles]
    # Closedness is judged with the zero-area slivers in: a sliver whose corners are
    # distinct but collinear (CAD exporters write them along arcs and slots) still joins
    # its neighbours' edges, and dropping it first would open a closed mesh.  Only a
    # triangle with a repeated corner joins nothing.
    distinct = (
        (triangles[:, 0] != triangles[:, 1])
        & (triangles[:, 1] != triangles[:, 2])
        & (triangles[:, 2] != triangles[:, 0])
    )
    watertight = bool(distinct.any()) and is_closed(triangles[distinct])
    v0, v1, v2 = (unique[triangles[:, k]] for k in range(3))
    area2 = np.linalg.norm(np.cross(v1 - v0, v2 - v0), axis=1)
    scale = float(np.ptp(unique, axis=0).max())
    keep = area2 > (1e-12 * scale * scale)
    if not keep.any():
        raise InvalidInputError(f"{path}: every triangle has zero area")
    triangles = triangles[keep]
    if plane_normals is not None:
        plane_normals = np.asarray(plane_normals, dtype=np.float64)
        if plane_normals.shape != (len(keep), 3):
            raise InvalidInputError(
                f"{path}: plane_normals must have one row per triangle ({len(keep)}, 3), "
                f"got {plane_normals.shape}"
            )
        plane_normals = plane_normals[keep]
    used = np.unique(triangles)
    remap = np.full(len(unique), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    vertices_mm = unique[used] * UNITS_TO_MM[units]
    triangles = remap[triangles]
    closed, volume, area, cog = mesh_properties(vertices_mm, triangles, closed=watertight)
    part = Part(
        path,
        units,
        vertices_mm,
        triangles,
        closed,
        volume,
        area,
        cog,
        _direction(seen_from),
        body,
        plane_normals,
    )
    if part.probably_metres:
        logger.warning(
            "%s: the part is only %.3g mm across; if the file is in metres, pass --units m",
            path,
            float(np.ptp(vertices_mm, axis=0).max()),
        )
    return part


def _checked_mesh(vertices, triangles, *, path: str) -> tuple[np.ndarray, np.ndarray]:
    """*vertices* (N, 3) float64 and *triangles* (M, 3) int64, or a one-line error."""
    vertices = np.asarray(vertices, dtype=np.float64)
    triangles = np.asarray(triangles, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
        raise InvalidInputError(f"{path}: the mesh has no vertices")
    if triangles.ndim != 2 or triangles.shape[1] != 3 or len(triangles) == 0:
        raise InvalidInputError(f"{path}: the mesh has no triangles")
    _checks.finite_rows(vertices, where=path, what="vertices")
    if triangles.min() < 0 or triangles.max() >= len(vertices):
        raise InvalidInputError(f"{path}: triangle indices out of range")
    return vertices, triangles


def _direction(seen_from) -> np.ndarray | None:
    if seen_from is None:
        return None
    d = np.asarray(seen_from, dtype=np.float64).reshape(-1)
    norm = float(np.linalg.norm(d)) if d.shape == (3,) else 0.0
    if not (np.isfinite(norm) and norm > 0):
        raise InvalidInputError(f"`seen_from` must be a non-zero 3-vector, got {seen_from!r}")
    return d / norm


@dataclass(frozen=True, slots=True)
class Body:
    """One body of a part file (:func:`load_bodies`).

    Attributes
    ----------
    index : int
        Its number in the file's list, from 1, largest surface area first.
    name : str
        The name the file gives it (a STEP part's product name, ``NAME#k`` for the k-th
        solid or instance of that name), "" for a piece of a mesh file.
    part : Part
        The body alone, in the file's frame and units.
    """

    index: int
    name: str
    part: Part

    @property
    def label(self) -> str:
        """How ``--body`` picks it: its name, else its index."""
        return self.name or str(self.index)

    def describe(self) -> str:
        """``2 bracket_b (150 x 80 x 50 mm, closed)``: index, name, size in the file's units."""
        size = np.ptp(self.part.vertices_mm, axis=0) / self.part.mm_per_unit
        extent = " x ".join(f"{x:.4g}" for x in size)
        kind = "closed" if self.part.closed else "open"
        name = f" {self.name}" if self.name else ""
        return f"{self.index}{name} ({extent} {self.part.units}, {kind})"


@dataclass(frozen=True, slots=True)
class PartRequest:
    """Which part to load and how: everything :func:`load_part` needs, checked once.

    Attributes
    ----------
    path : str
        The part file.
    units : {"mm", "m", "in"} or None
        The file's length unit; None: the unit a STEP file declares, else mm.
    source : str or None
        The geometry source to read it with (``o3dgrasp sources``); None: the first that
        accepts the file.
    options : dict
        Source-specific options (``--source-option KEY=VALUE``); given as a mapping or as
        (key, value) pairs, in which a key may appear once.
    body : str, int or None
        Which body of a file with several: its name or its index (from 1).
    pixel_size_mm : float
        The pixel the part will be projected at (a point cloud is resolved at it).

    Raises
    ------
    InvalidInputError
        A field that is not what it must be, named in one line.
    """

    path: str
    units: str | None = None
    source: str | None = None
    options: Mapping[str, Any] = field(default_factory=dict)
    body: str | int | None = None
    pixel_size_mm: float = 1.0

    def __post_init__(self) -> None:
        def put(name: str, value) -> None:
            object.__setattr__(self, name, value)

        try:
            path = os.fspath(self.path)
        except TypeError:
            raise InvalidInputError(f"`path` must be a file path, got {self.path!r}") from None
        if not isinstance(path, str) or not path:
            raise InvalidInputError(f"`path` must be a non-empty file path, got {self.path!r}")
        put("path", path)
        if self.units is not None:
            try:
                check_units(self.units)
            except InvalidInputError as exc:
                raise InvalidInputError(f"{path}: `units`: {exc}") from None
        if self.source is not None and (not isinstance(self.source, str) or not self.source):
            raise InvalidInputError(f"{path}: `source` must be a source's name, got {self.source!r}")
        put("options", _options(self.options, where=path))
        if self.body is not None and (
            isinstance(self.body, bool) or not isinstance(self.body, int | str)
        ):
            raise InvalidInputError(f"{path}: `body` must be a name or an index, got {self.body!r}")
        put("pixel_size_mm", _checks.positive("pixel_size_mm", self.pixel_size_mm, where=path))


def _options(options: Mapping[str, Any] | Iterable[tuple[str, Any]], *, where: str) -> dict:
    """Source options as a dict; from pairs, a key given twice is an error."""
    if isinstance(options, Mapping):
        pairs = list(options.items())
    else:
        try:
            pairs = [tuple(kv) for kv in options]
        except TypeError:
            pairs = None
        if pairs is None or any(len(kv) != 2 for kv in pairs):
            raise InvalidInputError(
                f"{where}: `options` must be a mapping or (key, value) pairs, got {options!r}"
            )
    out: dict = {}
    for key, value in pairs:
        if not isinstance(key, str) or not key:
            raise InvalidInputError(f"{where}: `options`: a key must be a non-empty string, got {key!r}")
        if key in out:
            raise InvalidInputError(f"{where}: `options`: the key {key!r} is given twice")
        out[key] = value
    return out


def _request(path, how: dict, *, where: str) -> PartRequest:
    """*path* if it is a :class:`PartRequest` (then *how* must be empty), else one from both."""
    given = {k: v for k, v in how.items() if v is not None}
    if isinstance(path, PartRequest):
        if given:
            raise TypeError(f"{where}() takes a PartRequest or keyword arguments, not both")
        return path
    return PartRequest(path, **given)


def load_bodies(
    path: str | os.PathLike[str] | PartRequest,
    *,
    units: str | None = None,
    source: str | None = None,
    pixel_size_mm: float | None = None,
    options: Mapping[str, Any] | None = None,
) -> list[Body]:
    """Every body of a part file, each as its own :class:`Part`, largest first.

    The file is read as :func:`load_part` reads it (a :class:`PartRequest`, whose
    ``body`` is ignored, or the same keyword arguments) and split into its bodies
    (:mod:`o3dgrasp.sources.bodies`): a STEP file's parts (and the solids inside each),
    a mesh file's connected pieces; a piece inside another is part of it. A one-sided
    scan is never split.

    Examples
    --------
    >>> for body in load_bodies("samples/parts/two_bodies.step"):  # doctest: +SKIP
    ...     print(body.describe())
    1 bracket_b (150 x 80 x 50 mm, closed)
    2 plate_a (120 x 80 x 2 mm, closed)
    """
    how = {"units": units, "source": source, "pixel_size_mm": pixel_size_mm, "options": options}
    request = _request(path, how, where="load_bodies")
    return _bodies(_read(request), path=request.path)


def load_part(
    path: str | os.PathLike[str] | PartRequest,
    *,
    units: str | None = None,
    source: str | None = None,
    pixel_size_mm: float | None = None,
    options: Mapping[str, Any] | None = None,
    body: str | int | None = None,
) -> Part:
    """Load a part from a mesh (STL, OBJ, PLY, OFF, GLB/GLTF), a STEP file, a scan, or a
    plugin's format.

    The file is read by a geometry source (:mod:`o3dgrasp.sources`): the one named by
    *source*, or else the first installed source that accepts the file by its content
    (a PLY with faces is a mesh, one without faces a point cloud).

    Parameters
    ----------
    path : path-like or PartRequest
        The part file, or a :class:`PartRequest` that says everything (then no other
        argument is given); the keyword arguments are its fields.
    units : {"mm", "m", "in"}, optional
        The file's length unit; everything inside works in mm and results are reported
        back in this unit.  Default: the unit a STEP file declares, else mm.  A unit that
        contradicts a STEP file's declaration is an error.
    source : str, optional
        Name of the source to read it with (``o3dgrasp sources`` lists them).
    pixel_size_mm : float, optional
        The pixel size the part will be projected at (default 1); a point cloud is
        resolved at it (pass the same value as ``Settings.pixel_size_mm``).  Meshes
        ignore it.
    options : mapping, optional
        Source-specific options, e.g. ``{"sensor": "-z"}`` for a point cloud or
        ``{"linear": 0.01}`` for a STEP file's tessellation.
    body : str or int, optional
        Which body of a file with several (:func:`load_bodies`): its name or its index
        (from 1, largest first).  Needed when the file holds more than one.

    Returns
    -------
    Part

    Raises
    ------
    InvalidInputError
        Besides bad geometry: the file holds several bodies and *body* is None (the
        message lists them with their sizes), or *body* names none of them.

    Examples
    --------
    >>> part = load_part("samples/parts/plate_holes.stl")  # doctest: +SKIP
    >>> part.center_of_gravity_mm  # doctest: +SKIP
    >>> scan = load_part("scan.ply", pixel_size_mm=0.5, options={"sensor": "+z"})  # doctest: +SKIP
    >>> bracket = load_part(PartRequest("samples/parts/two_bodies.step", body="bracket_b"))  # doctest: +SKIP
    """
    how = {
        "units": units,
        "source": source,
        "pixel_size_mm": pixel_size_mm,
        "options": options,
        "body": body,
    }
    request = _request(path, how, where="load_part")
    bodies = _bodies(_read(request), path=request.path)
    return choose_body(bodies, request.body, path=request.path).part


def _read(request: PartRequest):
    from .sources import LoadOptions, read_geometry

    load_options = LoadOptions(
        units=request.units, pixel_size_mm=request.pixel_size_mm, params=dict(request.options)
    )
    name, geometry = read_geometry(request.path, load_options, source=request.source)
    if geometry.summary:
        logger.info("%s: read by the %r source: %s", request.path, name, geometry.summary)
    return geometry


def _bodies(geometry, *, path: str) -> list[Body]:
    """The geometry's bodies as parts (one part, unchanged, when it holds one)."""
    from .sources.bodies import split_bodies

    units = geometry.units or "mm"
    vertices, triangles = _checked_mesh(geometry.vertices, geometry.triangles, path=path)
    normals = geometry.plane_normals
    whole = {"path": path, "units": units, "seen_from": geometry.seen_from}
    if geometry.seen_from is not None:  # a one-sided scan is one skin: never split
        return [Body(1, "", make_part(vertices, triangles, plane_normals=normals, **whole))]
    found = split_bodies(vertices, triangles, groups=geometry.bodies)
    if len(found) == 1 and len(found[0].triangles) == len(triangles):
        return [Body(1, found[0].name, make_part(
            vertices, triangles, plane_normals=normals, **whole
        ))]
    bodies = []
    for index, b in enumerate(found, start=1):
        label = b.name or (str(index) if len(found) > 1 else "")
        rows = b.triangles
        part = make_part(
            vertices,
            triangles[rows],
            body=label if len(found) > 1 else "",
            plane_normals=None if normals is None else np.asarray(normals)[rows],
            **whole,
        )
        bodies.append(Body(index, b.name, part))
    return bodies


def choose_body(bodies: list[Body], body: str | int | None, *, path: str) -> Body:
    """The body *body* names (its name or index), or the only one.

    Raises
    ------
    InvalidInputError
        Several bodies and *body* is None, or *body* matches none (or several names).
    """
    if body is None:
        if len(bodies) == 1:
            return bodies[0]
        raise InvalidInputError(
            f"{path}: the file holds {len(bodies)} bodies: {_listing(bodies)}; pick one with "
            "--body NAME or --body INDEX (a catalogue batch takes every body)"
        )
    if isinstance(body, bool) or not isinstance(body, int | str):
        raise InvalidInputError(f"`body` must be a name or an index, got {body!r}")
    text = str(body).strip()
    named = [b for b in bodies if b.name and b.name == text]
    if len(named) == 1:
        return named[0]
    if len(named) > 1:
        raise InvalidInputError(
            f"{path}: {len(named)} bodies are named {text!r}: {_listing(named)}; "
            "pick one by its index (--body INDEX)"
        )
    if text.isdigit() and 1 <= int(text) <= len(bodies):
        return bodies[int(text) - 1]
    prefix = [b for b in bodies if b.name.split("#")[0] == text]
    if prefix:
        raise InvalidInputError(
            f"{path}: {len(prefix)} bodies come from {text!r}: {_listing(prefix)}; "
            "pick one by its name or index"
        )
    raise InvalidInputError(
        f"{path}: no body {text!r}: the file holds {len(bodies)} "
        f"bod{'y' if len(bodies) == 1 else 'ies'}: {_listing(bodies)}"
    )


def _listing(bodies: list[Body], *, most: int = 12) -> str:
    shown = ", ".join(b.describe() for b in bodies[:most])
    return shown + (f" and {len(bodies) - most} more" if len(bodies) > most else "")
