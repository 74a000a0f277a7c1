"""The mesh source: STL, OBJ, PLY, OFF, GLB/GLTF triangle meshes read through Open3D.

Returns the raw vertices and triangles in the file's own frame and units; checking and
conversion to millimetres happen in :mod:`o3dgrasp.part`.  Registered as the ``mesh``
entry point of ``o3dgrasp.sources`` (:class:`MeshSource`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .._open3d import captured_native_output, import_open3d
from ..errors import InvalidInputError, SourceError
from . import Geometry, LoadOptions
from .headers import ply_elements

__all__ = ["MESH_SUFFIXES", "MeshSource", "read_mesh"]

MESH_SUFFIXES = (".stl", ".obj", ".ply", ".off", ".glb", ".gltf")
# Open3D's legacy reader drops OBJ quads ("Skipping non-triangle primitive") and cannot
# read some GLB files; its tensor reader (Assimp) triangulates and reads them.
_TENSOR_READER_SUFFIXES = (".obj", ".glb", ".gltf")


def check_readable(path: str | os.PathLike[str]) -> Path:
    """Raise :class:`SourceError` unless *path* is a non-empty, readable regular file."""
    p = Path(path)
    if not p.exists():
        raise SourceError(f"{p}: no such file")
    if not p.is_file():
        raise SourceError(f"{p}: not a regular file")
    if not os.access(p, os.R_OK):
        raise SourceError(f"{p}: not readable (permission denied)")
    if p.stat().st_size == 0:
        raise SourceError(f"{p}: the file is empty")
    return p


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
    p = check_readable(path)
    suffix = p.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise SourceError(
            f"{p}: unsupported mesh format {p.suffix!r} (expected one of {', '.join(MESH_SUFFIXES)})"
        )
    o3d = import_open3d()
    vertices = triangles = None
    with captured_native_output() as messages:
        if suffix in _TENSOR_READER_SUFFIXES:
            try:
                mesh = o3d.t.io.read_triangle_mesh(str(p))
                if "indices" in mesh.triangle and len(mesh.triangle.indices) > 0:
                    vertices = mesh.vertex.positions.numpy()
                    triangles = mesh.triangle.indices.numpy()
            except (IndexError, RuntimeError):  # Assimp failures surface as IndexError
                pass
        if triangles is None:  # also tells "vertices but no triangles" apart from junk
            mesh = o3d.io.read_triangle_mesh(
                str(p), enable_post_processing=False, print_progress=False
            )
            vertices, triangles = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
    if vertices is None or len(vertices) == 0:
        detail = _open3d_reason(messages)
        raise SourceError(f"{p}: cannot read a mesh from this file{detail}")
    if triangles is None or len(triangles) == 0:
        raise SourceError(f"{p}: the mesh has no triangles ({len(vertices)} vertices only)")
    return np.asarray(vertices, dtype=np.float64), np.asarray(triangles, dtype=np.int64)


class MeshSource:
    """Triangle meshes (STL, OBJ, PLY with faces, OFF, GLB/GLTF) read through Open3D."""

    description = "triangle meshes: STL, OBJ, PLY with faces, OFF, GLB/GLTF (Open3D)"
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
        return Geometry(vertices, triangles, options.units)


def _open3d_reason(messages: list[str]) -> str:
    for line in messages:
        text = line.replace("[Open3D WARNING]", "").replace("[Open3D ERROR]", "").strip()
        if text:
            return f" (Open3D: {text})"
    return " (corrupt or not a mesh)"
