"""The mesh source: STL, OBJ, PLY, OFF, GLB/GLTF triangle meshes.

Returns the raw vertices and triangles in the file's own frame and units; checking and
conversion to millimetres happen in :mod:`o3dgrasp.part`.  Registered as the ``mesh``
entry point of ``o3dgrasp.sources`` (:class:`MeshSource`).

Which reader reads which format was decided by a fuzz test (tools/fuzz.py; the table is
in docs/formats.md): Open3D's readers crashed the process with a segmentation fault on
damaged OBJ, GLB and glTF files (Assimp, in its tensor reader), PLY files (RPly, in
both of its readers) and OFF files (its own reader), so those formats are read here in
Python: OBJ, PLY and OFF with NumPy, GLB/glTF with trimesh.  STL (binary and ASCII)
survived every fuzz case and is still read by Open3D.  Polygons are split into a fan
of triangles, as Open3D's readers split convex ones.  OBJ and OFF coordinates are
rounded to float32, as Open3D's readers stored them, so that a part gives the results it
gave before; PLY values keep the type the file declares, as in Open3D.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .._checks import readable_file
from .._open3d import captured_native_output, import_open3d
from ..errors import InvalidInputError, SourceError
from . import Geometry, LoadOptions
from .headers import PlyList, ply_elements, read_ply

__all__ = ["MESH_SUFFIXES", "MeshSource", "fan_triangles", "read_mesh"]

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf")


def read_mesh(path: str | os.PathLike[str]) -> tuple[np.ndarray, np.ndarray]:
    """Read a triangle mesh file.

    Parameters
    ----------
    path : path-like
        A mesh in one of :data:`MESH_SUFFIXES` (matched case-insensitively).

    Returns
    -------
    vertices : (N, 3) float64
        In the file's own frame and units.
    triangles : (M, 3) int64

    Raises
    ------
    SourceError
        Missing, unreadable, empty, corrupt or unsupported file; Open3D's own warning is
        quoted in the message instead of being printed on the console.
    """
    p = readable_file(path)
    suffix = p.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise SourceError(
            f"{p}: unsupported mesh format {p.suffix!r} (expected one of {', '.join(MESH_SUFFIXES)})"
        )
    with np.errstate(all="ignore"):
        vertices, triangles = _READERS[suffix](p)
    if len(vertices) == 0:
        raise SourceError(f"{p}: cannot read a mesh from this file (no vertices)")
    if len(triangles) == 0:
        raise SourceError(f"{p}: the mesh has no triangles ({len(vertices)} vertices only)")
    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    triangles = _indices(p, triangles, len(vertices))
    return vertices, triangles


def _indices(p: Path, triangles, vertex_count: int) -> np.ndarray:
    """*triangles* as (M, 3) int64 after checking each names one of the vertices."""
    t = np.asarray(triangles)
    if np.issubdtype(t.dtype, np.floating):
        whole = np.isfinite(t) & (t == np.floor(t))
        if not whole.all():
            bad = t.reshape(-1)[np.flatnonzero(~whole.reshape(-1))[0]]
            raise SourceError(f"{p}: a face refers to vertex {bad:g}, which is not a whole number")
    t = t.reshape(-1, 3)
    outside = (t < 0) | (t >= vertex_count)
    if outside.any():
        row = int(np.flatnonzero(outside.any(axis=1))[0])
        bad = int(t[row][outside[row]][0])
        raise SourceError(
            f"{p}: triangle {row + 1} refers to vertex {bad} (counted from 0), the file has "
            f"{vertex_count} vertices"
        )
    return t.astype(np.int64)


def fan_triangles(counts: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Split polygons into fans of triangles ``(c0, ci, ci+1)``.

    Parameters
    ----------
    counts : (F,) int
        Corners of each polygon; polygons with fewer than three are dropped.
    corners : (sum(counts),) number
        The polygons' vertex indices, one polygon after the other.

    Returns
    -------
    (M, 3) array of *corners*' type
    """
    counts = np.asarray(counts, dtype=np.int64)
    corners = np.asarray(corners)
    if len(counts) and (counts == 3).all():
        return corners.reshape(-1, 3)
    starts = np.cumsum(counts) - counts
    per_face = np.where(counts >= 3, counts - 2, 0)
    face = np.repeat(np.arange(len(counts)), per_face)
    first = np.cumsum(per_face) - per_face
    k = np.arange(int(per_face.sum())) - np.repeat(first, per_face) + 1
    base = starts[face]
    return np.stack([corners[base], corners[base + k], corners[base + k + 1]], axis=1)


def _read_stl(p: Path) -> tuple[np.ndarray, np.ndarray]:
    """Open3D's STL reader (Assimp): no crash in any fuzz case, and the samples' reader."""
    o3d = import_open3d()
    with captured_native_output() as messages:
        mesh = o3d.io.read_triangle_mesh(str(p), enable_post_processing=False, print_progress=False)
    vertices, triangles = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
    if len(vertices) == 0:
        raise SourceError(f"{p}: cannot read a mesh from this file{_open3d_reason(messages)}")
    return vertices, triangles


def _text(p: Path) -> str:
    # Latin-1 never fails and leaves every ASCII number as it is; names in other
    # encodings (materials, groups) are not used.
    return p.read_bytes().decode("latin-1")


def _numbers(p: Path, rows: list[list[str]], *, lines: list[int], what: str) -> np.ndarray:
    """(len(rows), 3) float32 from the three words of each row, or a one-line error."""
    try:
        values = np.array(rows, dtype=np.float64).reshape(-1, 3)
    except ValueError:
        pass
    else:
        return values.astype(np.float32)
    for row, number in zip(rows, lines, strict=True):
        try:
            [float(w) for w in row]
        except ValueError:
            words = " ".join(row)[:60]
            raise SourceError(
                f"{p}: line {number}: expected three numbers for {what}, got {words!r}"
            ) from None
    raise SourceError(f"{p}: cannot parse the {what}")  # pragma: no cover - numpy refused


def _read_obj(p: Path) -> tuple[np.ndarray, np.ndarray]:
    """Wavefront OBJ: ``v`` and ``f`` statements (``f 1/2/3 ...``, negative = relative)."""
    rows: list[list[str]] = []
    row_lines: list[int] = []
    counts: list[int] = []
    corners: list[int] = []
    for number, line in enumerate(_text(p).replace("\\\n", " ").splitlines(), start=1):
        if "#" in line:
            line = line.split("#", 1)[0]
        words = line.split()
        if not words:
            continue
        if words[0] == "v":
            if len(words) < 4:
                raise SourceError(
                    f"{p}: line {number}: expected 'v X Y Z', got {line.strip()[:60]!r}"
                )
            rows.append(words[1:4])
            row_lines.append(number)
        elif words[0] == "f":
            for word in words[1:]:
                corners.append(_obj_index(p, word, number=number, defined=len(rows)))
            counts.append(len(words) - 1)
    vertices = _numbers(p, rows, lines=row_lines, what="a vertex")
    return vertices, fan_triangles(np.array(counts, np.int64), np.array(corners, np.int64))


def _obj_index(p: Path, word: str, *, number: int, defined: int) -> int:
    head = word.split("/", 1)[0]
    try:
        index = int(head)
    except ValueError:
        raise SourceError(f"{p}: line {number}: {word[:30]!r} is not a vertex number") from None
    if index == 0 or abs(index) > 1 << 62:
        raise SourceError(
            f"{p}: line {number}: vertex number {head[:30]} is out of range "
            "(they count from 1, or back from -1)"
        )
    return index - 1 if index > 0 else defined + index


def _read_ply(p: Path) -> tuple[np.ndarray, np.ndarray]:
    header, elements = read_ply(p)
    vertex = header.element("vertex")
    if vertex is None:
        raise SourceError(f"{p}: cannot read the PLY file (it has no vertex element)")
    missing = [axis for axis in "xyz" if vertex.property(axis) is None]
    if missing:
        raise SourceError(
            f"{p}: cannot read the PLY file (the vertices have no {', '.join(missing)} property)"
        )
    values = elements["vertex"]
    vertices = np.stack([values[a] for a in "xyz"], axis=1).astype(np.float64)
    face = header.element("face")
    prop = face.property("vertex_indices", "vertex_index") if face is not None else None
    if face is None or prop is None or prop.count_type is None:
        return vertices, np.zeros((0, 3), np.int64)
    faces = elements["face"][prop.name]
    assert isinstance(faces, PlyList)
    return vertices, fan_triangles(faces.counts, faces.values)


def _read_off(p: Path) -> tuple[np.ndarray, np.ndarray]:
    """OFF (also COFF, NOFF, STOFF): counts, vertex lines, then ``n i1 ... in`` face lines."""
    text = _text(p)
    raw = text.splitlines()
    if "#" in text:
        raw = [line.split("#", 1)[0] for line in raw]
    numbers = [n for n, line in enumerate(raw, start=1) if line.strip()]
    lines = [raw[n - 1] for n in numbers]
    first = lines[0].split() if lines else []
    if not first or not first[0].endswith("OFF") or first[0].lstrip("STCN") != "OFF":
        raise SourceError(
            f"{p}: not an OFF file (it must start with 'OFF', got {' '.join(first)[:40]!r})"
        )
    sizes = first[1:] or (lines[1].split() if len(lines) > 1 else [])
    skip = 1 if first[1:] else 2
    try:
        n_vertices, n_faces = int(sizes[0]), int(sizes[1])
        if n_vertices < 0 or n_faces < 0:
            raise ValueError
    except (IndexError, ValueError):
        raise SourceError(
            f"{p}: expected the counts 'VERTICES FACES EDGES' after 'OFF', got "
            f"{' '.join(sizes)[:40]!r}"
        ) from None
    if n_vertices + n_faces > len(lines) - skip:
        raise SourceError(
            f"{p}: the OFF header promises {n_vertices} vertices and {n_faces} faces, the file "
            f"has {len(lines) - skip} lines after it (truncated or corrupt)"
        )
    at = skip + n_vertices
    vertices = _off_vertices(p, lines[skip:at], numbers[skip:at])
    counts, corners = _off_faces(p, lines[at : at + n_faces], numbers[at : at + n_faces])
    return vertices, fan_triangles(counts, corners)


def _off_vertices(p: Path, lines: list[str], numbers: list[int]) -> np.ndarray:
    """The first three numbers of each line (colours or normals may follow)."""
    if lines:
        width = len(lines[0].split())
        try:  # the usual file: every line as wide as the first
            table = np.array(" ".join(lines).split(), dtype=np.float64)
        except ValueError:
            table = None
        if (
            width >= 3
            and table is not None
            and table.size == width * len(lines)
            and all(len(line.split()) == width for line in lines)
        ):
            return table.reshape(len(lines), width)[:, :3].astype(np.float32)
    rows = []
    for number, line in zip(numbers, lines, strict=True):
        words = line.split()
        if len(words) < 3:
            raise SourceError(
                f"{p}: line {number}: expected three numbers for a vertex, got "
                f"{line.strip()[:60]!r}"
            )
        rows.append(words[:3])
    return _numbers(p, rows, lines=numbers, what="a vertex")


def _off_faces(p: Path, lines: list[str], numbers: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """Face lines ``N I1 ... IN`` (a colour may follow): the counts and the indices."""
    if lines:
        width = len(lines[0].split())
        try:  # the usual file: every face with as many corners as the first, no colours
            table = np.array(" ".join(lines).split(), dtype=np.int64)
        except (ValueError, OverflowError):
            table = None
        if table is not None and width >= 1 and table.size == width * len(lines):
            table = table.reshape(len(lines), width)
            if (table[:, 0] == width - 1).all():
                return table[:, 0], table[:, 1:].reshape(-1)
    counts: list[int] = []
    corners: list[int] = []
    for number, line in zip(numbers, lines, strict=True):
        words = line.split()
        try:
            count = int(words[0])
            indices = [int(w) for w in words[1 : 1 + count]]
        except ValueError:
            indices, count = [], -1
        if count < 0 or len(indices) != count or any(abs(i) > 1 << 62 for i in indices):
            raise SourceError(
                f"{p}: line {number}: expected a face 'N I1 ... IN', got {line.strip()[:60]!r}"
            )
        counts.append(count)
        corners.extend(indices)
    return np.array(counts, np.int64), np.array(corners, np.int64)


def _read_gltf(p: Path) -> tuple[np.ndarray, np.ndarray]:
    """glTF 2 (.gltf, .glb) through trimesh: every triangle mesh of the default scene."""
    try:
        import trimesh
    except ImportError:  # pragma: no cover - a dependency of o3dgrasp
        raise SourceError(f"{p}: reading glTF needs trimesh (pip install trimesh)") from None
    kind = p.suffix.lower()[1:]
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            scene = trimesh.load_scene(str(p), file_type=kind, skip_materials=True, process=False)
            meshes = [g for g in scene.dump() if isinstance(g, trimesh.Trimesh)]
    except Exception as exc:  # noqa: BLE001 - a damaged file raises anything in trimesh
        reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:120]
        if isinstance(exc, KeyError):  # trimesh looked up a glTF key the file lacks
            reason = f"no {reason} where the glTF layout needs one"
        raise SourceError(f"{p}: cannot read the {kind.upper()} file ({reason})") from None
    if not meshes:
        raise SourceError(f"{p}: the {kind.upper()} file holds no triangle mesh")
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes])
    vertices = np.concatenate([np.asarray(m.vertices, np.float64) for m in meshes])
    triangles = np.concatenate(
        [np.asarray(m.faces, np.int64) + o for m, o in zip(meshes, offsets, strict=False)]
    )
    return vertices, triangles


_READERS: dict[str, Callable[[Path], tuple[np.ndarray, np.ndarray]]] = {
    ".stl": _read_stl,
    ".obj": _read_obj,
    ".ply": _read_ply,
    ".off": _read_off,
    ".glb": _read_gltf,
    ".gltf": _read_gltf,
}


class MeshSource:
    """Triangle meshes: STL, OBJ, PLY with faces, OFF, GLB/GLTF."""

    description = "triangle meshes: STL, OBJ, PLY with faces, OFF, GLB/GLTF"
    suffixes = MESH_SUFFIXES

    def accepts(self, path: Path) -> bool:
        suffix = path.suffix.lower()
        if suffix not in MESH_SUFFIXES:
            return False
        if suffix == ".ply":
            # A PLY whose header parses but lists no faces is a point cloud; one that
            # does not parse stays here, so the user hears why it cannot be read.
            elements = ply_elements(path)
            return elements is None or elements.get("face", 0) > 0
        return True

    def load(self, path: Path, options: LoadOptions) -> Geometry:
        if options.params:
            raise InvalidInputError(
                f"the mesh source takes no options, got {', '.join(sorted(options.params))}"
            )
        vertices, triangles = read_mesh(path)
        return Geometry(vertices, triangles, options.units or "mm")


def _open3d_reason(messages: list[str]) -> str:
    for line in messages:
        text = line.replace("[Open3D WARNING]", "").replace("[Open3D ERROR]", "").strip()
        if text:
            return f" (Open3D: {text})"
    return " (corrupt or not a mesh)"
