"""Write the STEP sample parts (and the same geometry as STL) into samples/parts/.

Run from the repository root::

    .venv/bin/python tools/make_step_samples.py            # writes into samples/parts/
    .venv/bin/python tools/make_step_samples.py --out-dir /tmp/step_samples

This file defines the sample parts; their STEP text is written by a small writer of AP214
B-rep solids (tools/step_writer.py), so no CAD kernel (and no LGPL or GPL code) is needed:
every part is a *prism*, a planar region bounded by lines and circular arcs, swept along
the region's normal, with round holes drilled through pairs of its flat sides. Its faces are planes and cylinders, and every edge carries its
images on its two faces (pcurves), as a CAD program writes a plate with drilled holes or a
sheet bent round a radius. Files written:

=========================== ===========================================================
``plate_holes.step``        the 300 x 200 x 2 benchmark plate of ``plate_holes.stl`` with its
                            six round holes (true cylinders), declared in millimetres
``plate_holes_inch.step``   the same plate declared in inches (coordinates / 25.4)
``bent_bracket.step``       a 3 mm sheet bent 90 degrees round a 4 mm inner radius (a real
                            cylindrical bend): 80 mm base along x, 50 mm flange along z,
                            150 mm along y
``bent_bracket.stl``        the same bracket as a fine triangle mesh (arcs as chords of 2
                            degrees: within 0.003 mm of the circles)
``two_bodies.step``         an assembly of two named parts with placements: ``plate_a`` (a
                            120 x 80 x 2 plate with a hole) and ``bracket_b`` (the bent
                            bracket, turned 90 degrees about z and moved 400 mm along x)
=========================== ===========================================================

The writer is also used by ``tools/bench.py`` (a large plate with hundreds of holes) and
by the tests (files with several solids, bad files). Deterministic: rerunning rewrites
byte-identical files.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # tools/ is no package: its siblings
from step_writer import (
    Drill,
    Prism,
    Segment,
    assembly_step,
    hole_loop,
    part_step,
    polygon,
    rectangle_loop,
)

_REPO = Path(__file__).resolve().parents[1]

PLATE_SIZE_MM = (300.0, 200.0)
PLATE_THICKNESS_MM = 2.0
#: The holes of ``o3dgrasp.testing.parts.DEFAULT_PLATE_HOLES`` (x, y, diameter), in mm.
PLATE_HOLES_MM = (
    (55.0, 60.0, 30.0),
    (140.0, 125.0, 40.0),
    (235.0, 55.0, 20.0),
    (90.0, 165.0, 12.0),
    (250.0, 150.0, 25.0),
    (185.0, 35.0, 10.0),
)
BRACKET = {
    "base_mm": 80.0,
    "flange_mm": 50.0,
    "length_mm": 150.0,
    "thickness_mm": 3.0,
    "inner_radius_mm": 4.0,
}
#: Mounting holes through the bracket's base (x, y, diameter) in mm; not symmetric, so
#: that no two grasps tie by a mirror image.
BRACKET_HOLES_MM = ((20.0, 30.0, 9.0), (45.0, 105.0, 12.0), (22.0, 128.0, 6.5))


# ------------------------------------------------------------------------ sample parts
def bracket_loop(
    *, base_mm: float, flange_mm: float, thickness_mm: float, inner_radius_mm: float, **_
) -> list[Segment]:
    """The bent bracket's profile in the (x, z) plane, counter-clockwise in (x, z)."""
    t, r, L, H = thickness_mm, inner_radius_mm, base_mm, flange_mm
    c = (L - t - r, t + r)  # the bend's axis
    return [
        Segment((0.0, 0.0), (c[0], 0.0)),
        Segment((c[0], 0.0), (L, c[1]), c, ccw=True),  # outer bend, radius r + t
        Segment((L, c[1]), (L, H)),
        Segment((L, H), (L - t, H)),
        Segment((L - t, H), (L - t, c[1])),
        Segment((L - t, c[1]), (c[0], t), c, ccw=False),  # inner bend, radius r
        Segment((c[0], t), (0.0, t)),
        Segment((0.0, t), (0.0, 0.0)),
    ]



def plate_prism(
    size_xy=PLATE_SIZE_MM,
    holes=PLATE_HOLES_MM,
    *,
    thickness_mm=PLATE_THICKNESS_MM,
    origin=(0, 0, 0),
) -> Prism:
    """A plate on z in [0, t] spanning [0, w] x [0, h] (plus *origin*), with round holes."""
    w, h = size_xy
    return Prism(
        tuple(rectangle_loop(0.0, 0.0, w, h)),
        tuple(tuple(hole_loop(x, y, d)) for x, y, d in holes),
        origin=tuple(float(c) for c in origin),
        depth=thickness_mm,
    )


def bracket_prism(holes=BRACKET_HOLES_MM, **overrides) -> Prism:
    """The bent bracket: its (x, z) profile swept from y = length to y = 0 (along -y), with
    *holes* ``(x, y, diameter)`` drilled through its base along z."""
    p = {**BRACKET, **overrides}
    t = p["thickness_mm"]
    # Segment 0 is the base's underside (z = 0), segment 6 its top (z = t).
    drills = tuple(Drill(0, 6, (x, y, 0.0), (0.0, 0.0, 1.0), t, d) for x, y, d in holes)
    # The sketch plane is x-z at y = length; u x v = x x z = -y sweeps it to y = 0.
    return Prism(
        tuple(bracket_loop(**p)),
        origin=(0.0, p["length_mm"], 0.0),
        u=(1.0, 0.0, 0.0),
        v=(0.0, 0.0, 1.0),
        depth=p["length_mm"],
        drills=drills,
    )


def _shapes():
    if str(_REPO) not in sys.path:
        sys.path.insert(0, str(_REPO))
    from o3dgrasp.testing import shapes

    return shapes


def bracket_mesh(
    holes=BRACKET_HOLES_MM, *, step_deg: float = 2.0, **overrides
) -> tuple[np.ndarray, np.ndarray]:
    """The bent bracket as a closed, outward triangle mesh in mm (its STL twin): the drilled
    base plate and the bend with its flange, joined where the bend starts."""
    shapes = _shapes()
    p = {**BRACKET, **overrides}
    t, r, L, Y = (p[k] for k in ("thickness_mm", "inner_radius_mm", "base_mm", "length_mm"))
    cx = L - t - r
    base_outer = np.array([[0.0, 0.0], [cx, 0.0], [cx, Y], [0.0, Y]])
    rings = [polygon(hole_loop(x, y, d), step_deg=step_deg) for x, y, d in holes]
    vb, tb = shapes.extrude_polygon(base_outer, rings, thickness_mm=t)
    bend = [s for s in bracket_loop(**p)[1:6]] + [Segment((cx, t), (cx, 0.0))]
    vf, tf = shapes.extrude_profile(polygon(bend, step_deg=step_deg), length_mm=Y)
    vertices = np.concatenate([vb, vf])
    triangles = np.concatenate([tb, tf + len(vb)])
    # Drop the two coincident rectangles where the pieces meet (x = cx), then merge.
    joint = np.all(vertices[triangles][:, :, 0] == cx, axis=1)
    triangles = triangles[~joint]
    unique, inverse = np.unique(vertices, axis=0, return_inverse=True)
    return unique, inverse.reshape(-1)[triangles]


def stl_bytes(vertices: np.ndarray, triangles: np.ndarray) -> bytes:
    """A binary STL (little endian), facet normals from the winding."""
    tri = np.asarray(vertices, dtype=np.float64)[triangles]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    record = np.zeros(len(tri), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    record["n"], record["v"] = normal, tri
    header = b"o3dgrasp tools/make_step_samples.py".ljust(80, b" ")
    return header + np.uint32(len(tri)).tobytes() + record.tobytes()


def rotation_z(deg: float, *, translation=(0.0, 0.0, 0.0)) -> np.ndarray:
    """A (4, 4) rotation about z by *deg*, then *translation* (mm)."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:3, 3] = translation
    return m


def many_holes_plate(holes_per_row: int = 22, rows: int = 20, *, pitch_mm: float = 12.0) -> Prism:
    """A plate with ``rows x holes_per_row`` round holes (two cylindrical faces each)."""
    holes = [
        (pitch_mm * (i + 1), pitch_mm * (j + 1), 0.5 * pitch_mm + 0.05 * ((i * 7 + j * 3) % 11))
        for j in range(rows)
        for i in range(holes_per_row)
    ]
    size = (pitch_mm * (holes_per_row + 1), pitch_mm * (rows + 1))
    return plate_prism(size, holes)


# ----------------------------------------------------------------------------- samples
def sample_files() -> dict[str, bytes]:
    """Every sample file: name -> content."""
    plate = plate_prism()
    bracket = bracket_prism()
    small_plate = plate_prism((120.0, 80.0), ((40.0, 40.0, 20.0),))
    files = {
        "plate_holes.step": part_step([plate], name="plate_holes", unit="mm"),
        "plate_holes_inch.step": part_step([plate], name="plate_holes", unit="in"),
        "bent_bracket.step": part_step([bracket], name="bent_bracket", unit="mm"),
        "two_bodies.step": assembly_step(
            [
                ("plate_a", [small_plate], np.eye(4)),
                ("bracket_b", [bracket], rotation_z(90.0, translation=(400.0, 0.0, 0.0))),
            ],
            name="two_bodies",
        ),
    }
    out = {k: v.encode("ascii") for k, v in files.items()}
    out["bent_bracket.stl"] = stl_bytes(*bracket_mesh())
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--out-dir", type=Path, default=_REPO / "samples" / "parts", help="default samples/parts"
    )
    args = parser.parse_args(argv)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    for name, data in sample_files().items():
        (args.out_dir / name).write_bytes(data)
        print(f"wrote {args.out_dir / name} ({len(data):,} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
