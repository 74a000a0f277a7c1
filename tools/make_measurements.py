"""Write the synthetic measurement file samples/measurements/hex_plate_pad_small.csv.

Not real data: it stands in for a rig run so that ``o3dgrasp evaluate`` and the docs'
worked example have a file to read.  How it is made (fixed seed, so rerunning it rewrites
byte-identical files):

1. the measurement points: ``o3dgrasp grid samples/parts/hex_plate.stl --gripper
   samples/grippers/pad_small.toml --spacing 15`` (view +z, 1 mm pixels);
2. the *true* pad overlap at each point: the share of the pad's contact area on material,
   from the pad rasterised at 0.05 mm against the part projected at 0.05 mm (twenty times
   finer than the heatmaps, so independent of their pixel grid);
3. the vacuum pressure: ``p = 60 + 360 * overlap**3`` mbar (a pad that leaks loses its
   vacuum fast), plus Gaussian noise from ``numpy.random.default_rng(20210605)``: one
   offset per point (sigma 30 mbar, what the overlap does not explain: seal, surface)
   and one per repeat (sigma 8 mbar, five repeats), rounded to 0.1 mbar.

Run from the repository root::

    .venv/bin/python tools/make_measurements.py
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

_REPO = Path(__file__).resolve().parents[1]
PART = _REPO / "samples/parts/hex_plate.stl"
GRIPPER = _REPO / "samples/grippers/pad_small.toml"
SPACING_MM = 15.0
FINE_PIXEL_MM = 0.05
REPEATS = 5
POINT_NOISE_MBAR = 30.0
REPEAT_NOISE_MBAR = 8.0
SEED = 20210605


def pressure_mbar(overlap: np.ndarray) -> np.ndarray:
    """The known monotone function of the true pad overlap (0..1) the file is made from."""
    return 60.0 + 360.0 * np.asarray(overlap, dtype=np.float64) ** 3


def true_overlap(part, gripper, points_mm: np.ndarray, *, view_name: str = "+z") -> np.ndarray:
    """Share of the gripper's contact area on material at each object-frame point (fine grid)."""
    from o3dgrasp import projection

    # The fine raster is twenty times the heatmaps' resolution: no memory limit is asked
    # for (the pipeline's), since only the projection is made.
    views = projection.project_part(part, pixel_size_mm=FINE_PIXEL_MM)
    view = next(v for v in views if v.name == view_name)
    footprint = gripper.footprint(FINE_PIXEL_MM)
    k = footprint.shape[0] // 2
    mask = np.pad(view.mask, k)
    xy = view.object_to_pixel_xy(points_mm)
    cols = np.floor(xy[:, 0] / FINE_PIXEL_MM).astype(int) + k
    rows = np.floor(xy[:, 1] / FINE_PIXEL_MM).astype(int) + k
    di, dj = np.nonzero(footprint)
    on = mask[rows[:, None] + di[None, :] - k, cols[:, None] + dj[None, :] - k]
    return on.mean(axis=1)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--out",
        default=str(_REPO / "samples/measurements/hex_plate_pad_small.csv"),
        help="the CSV to write",
    )
    args = parser.parse_args(argv)
    if str(_REPO) not in sys.path:
        sys.path.insert(0, str(_REPO))
    from o3dgrasp import lab
    from o3dgrasp._files import write_atomic
    from o3dgrasp.gripper import load_gripper
    from o3dgrasp.part import load_part
    from o3dgrasp.projection import project_part

    part = load_part(PART)
    gripper = load_gripper(GRIPPER)
    view = next(v for v in project_part(part) if v.name == "+z")
    grid = lab.grid_points(
        view, spacing_mm=SPACING_MM, extent_mm=lab.part_extent_mm(view, part.vertices_mm)
    )
    overlap = true_overlap(part, gripper, grid.points_mm)
    rng = np.random.default_rng(SEED)
    per_point = pressure_mbar(overlap) + rng.normal(0.0, POINT_NOISE_MBAR, len(grid))
    repeats = per_point[:, None] + rng.normal(0.0, REPEAT_NOISE_MBAR, (len(grid), REPEATS))
    lines = lab.grid_csv(grid, mm_per_unit=part.mm_per_unit).splitlines()
    lines[0] += "," + ",".join(f"p{i}" for i in range(1, REPEATS + 1))
    for n, row in enumerate(repeats, start=1):
        lines[n] += "," + ",".join(f"{v:.1f}" for v in row)
    text = "\n".join(lines) + "\n"
    write_atomic(args.out, text.encode("utf-8"), inputs=[PART, GRIPPER])
    print(f"wrote {args.out}: {len(grid)} points x {REPEATS} repeats")
    return 0


if __name__ == "__main__":
    sys.exit(main())
