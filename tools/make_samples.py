"""Write the sample part and gripper meshes (binary STL, millimetres).

Run from the repository root::

    .venv/bin/python tools/make_samples.py            # writes into samples/
    .venv/bin/python tools/make_samples.py --out-dir /tmp/samples

The geometry comes from :mod:`o3dgrasp.testing` (exact, watertight meshes); this script
only converts it to Open3D meshes and writes ``parts/*.stl`` and
``grippers/cup_mesh.stl`` under the output folder.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

_REPO = Path(__file__).resolve().parents[1]

#: Part files: name -> the :mod:`o3dgrasp.testing.parts` builder that makes it (its defaults).
PARTS: dict[str, str] = {
    "plate_holes.stl": "plate_with_holes",
    "hex_plate.stl": "hexagon_plate",
    "rect_plate_slots.stl": "rect_plate_with_slots",
    "l_bracket.stl": "l_bracket",
    "ribbed_plate.stl": "ribbed_plate",
    "card_guide.stl": "card_guide",
    "narrow_strip.stl": "narrow_strip",
}


def _shapes():
    """Import :mod:`o3dgrasp.testing.shapes`, also when run from an uninstalled checkout."""
    if str(_REPO) not in sys.path:
        sys.path.insert(0, str(_REPO))
    from o3dgrasp.testing import shapes

    return shapes


def _volume_mm3(vertices: np.ndarray, triangles: np.ndarray) -> float:
    """The enclosed volume as the part loader computes it."""
    from o3dgrasp.part import mesh_properties

    return mesh_properties(vertices, triangles)[1]


def _import_open3d():
    """Open3D, loading the bundled libusb first where the system lacks it."""
    if str(_REPO) not in sys.path:
        sys.path.insert(0, str(_REPO))
    from o3dgrasp._open3d import import_open3d

    return import_open3d()


def cup_mesh(
    *,
    body_diameter_mm: float = 30.0,
    body_length_mm: float = 40.0,
    cup_diameter_mm: float = 25.0,
    cup_length_mm: float = 10.0,
    segments: int = 64,
) -> tuple[np.ndarray, np.ndarray]:
    """A suction-cup gripper as one closed solid, in the gripper frame.

    z is the approach direction (from the robot towards the part); the cup's contact
    face is the disc of ``cup_diameter_mm`` at z = 0, the extreme along +z.  The cup
    ring spans z in ``[-cup_length, 0]`` and the body cylinder the
    ``body_length_mm`` below it.

    Returns
    -------
    vertices_mm : (N, 3) float64
    triangles : (M, 3) int64
    """
    rb, rc = 0.5 * body_diameter_mm, 0.5 * cup_diameter_mm
    z_cup = -cup_length_mm
    z_bottom = z_cup - body_length_mm
    profile = [(0.0, z_bottom), (rb, z_bottom), (rb, z_cup), (rc, z_cup), (rc, 0.0), (0.0, 0.0)]
    return _shapes().revolve_profile(profile, segments=segments)


def write_stl(path: Path, vertices: np.ndarray, triangles: np.ndarray, *, o3d=None) -> None:
    """Write a binary STL with per-triangle normals."""
    o3d = o3d or _import_open3d()
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.asarray(vertices, dtype=np.float64)),
        o3d.utility.Vector3iVector(np.asarray(triangles, dtype=np.int32)),
    )
    mesh.compute_triangle_normals()
    path.parent.mkdir(parents=True, exist_ok=True)
    if not o3d.io.write_triangle_mesh(str(path), mesh, write_ascii=False):
        raise OSError(f"{path}: Open3D could not write the file")


def main(argv: Sequence[str] | None = None) -> int:
    """Write every sample file; print one line per file."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out-dir",
        type=Path,
        default=_REPO / "samples",
        help="output folder (default: samples/ of this checkout); "
        "parts/ and grippers/ are created inside",
    )
    args = parser.parse_args(argv)
    shapes = _shapes()
    o3d = _import_open3d()
    jobs = [(Path("parts") / name, getattr(shapes, builder)) for name, builder in PARTS.items()]
    jobs.append((Path("grippers") / "cup_mesh.stl", cup_mesh))
    for rel, build in jobs:
        vertices, triangles = build()
        path = args.out_dir / rel
        write_stl(path, vertices, triangles, o3d=o3d)
        size = vertices.max(axis=0) - vertices.min(axis=0)
        print(
            f"wrote {path}: {len(triangles)} triangles, "
            f"bbox {size[0]:g} x {size[1]:g} x {size[2]:g} mm, "
            f"volume {_volume_mm3(vertices, triangles):.6g} mm^3, "
            f"{path.stat().st_size} bytes"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
