"""``o3dgrasp grid``: measurement points for the linear-axis rig (paper 5.1)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._lab import add_geometry_options, settings_from
from ._options import part_request

HELP = "measurement points on a regular grid over a view of the part, for the rig"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "grid",
        help=HELP,
        description=(
            "Place measurement points on a regular grid over one view of PART, keep those "
            "where the gripper's anchor (TCP) is on material, and write them as CSV in the "
            "part file's frame and units (id, x, y, z, approach_x, approach_y, approach_z) "
            "in the order the rig should visit them, with a PNG of the points drawn over "
            "the part. Append the measured pressures as columns p1, p2, ... and pass the "
            "file to 'o3dgrasp evaluate'."
        ),
        epilog=(
            "example: o3dgrasp grid samples/parts/hex_plate.stl "
            "--gripper samples/grippers/pad_small.toml --spacing 15 --out points.csv"
        ),
    )
    p.add_argument("part", metavar="PART", help="part mesh: STL, OBJ, PLY, OFF, GLB or GLTF")
    p.add_argument("--gripper", "-g", metavar="G.toml", required=True, help="gripper file")
    p.add_argument(
        "--spacing",
        type=float,
        default=15.0,
        metavar="D",
        help="grid spacing in the part's units (default 15; the paper used 10-20 mm)",
    )
    p.add_argument(
        "--out", "-o", metavar="POINTS.csv", required=True, help="CSV to write (atomically)"
    )
    p.add_argument(
        "--png",
        metavar="FILE.png",
        help="picture of the points over the part (default: the CSV's name with .png)",
    )
    p.add_argument(
        "--keep-collisions",
        action="store_true",
        help="also keep points where the pad would hit higher material (left out by default)",
    )
    add_geometry_options(p, heatmaps=False)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from .. import _checks
    from .._files import Outputs
    from ..errors import InvalidInputError
    from ..figures import require_matplotlib

    _checks.positive("--spacing", args.spacing)
    settings = settings_from(args)
    with Outputs(inputs=[args.part, args.gripper]) as outputs:
        out = outputs.file(args.out, "--out")
        png = Path(args.png) if args.png else out.with_suffix(".png")
        if png.resolve() == out.resolve():
            raise InvalidInputError(
                f"{png}: the picture would overwrite the CSV; give another --png"
            )
        png = outputs.file(png, "--png")
        require_matplotlib()
        message = _grid(args, settings=settings, outputs=outputs, csv_path=out, png_path=png)
        outputs.commit()
    if not args.quiet:
        print(message)
        print(f"wrote {out} and {png}")
    return 0


def _grid(args: argparse.Namespace, *, settings, outputs, csv_path: Path, png_path: Path) -> str:
    """Place the grid, stage its CSV and picture; the summary line to print."""
    from .. import heatmaps as hm
    from .. import lab
    from ..errors import InvalidInputError
    from ..figures import grid_png
    from ..gripper import load_gripper
    from ..part import load_part
    from ..projection import project_part

    gripper = load_gripper(args.gripper)
    part = load_part(part_request(args, args.part))
    views = project_part(
        part,
        pixel_size_mm=settings.pixel_size_mm,
        view_axes=settings.view_axes,
        min_view_fraction=settings.min_view_fraction,
    )
    view = next(v for v in views if v.name == args.view)
    if not view.mask.any():
        raise InvalidInputError(f"{args.part}: view {args.view} sees nothing of the part")
    exclude = None
    if not args.keep_collisions:
        exclude = hm.collision_mask(
            view.mask,
            view.height_mm,
            gripper.footprint(settings.pixel_size_mm),
            compliance_mm=gripper.compliance_mm,
        )
    spacing_mm = args.spacing * part.mm_per_unit
    grid = lab.grid_points(
        view,
        spacing_mm=spacing_mm,
        extent_mm=lab.part_extent_mm(view, part.vertices_mm),
        exclude=exclude,
    )
    if len(grid) == 0:
        raise InvalidInputError(
            f"{args.part}: no grid point at {args.spacing:g} {part.units} spacing lies on the "
            f"part in view {args.view}; try a smaller --spacing"
        )
    outputs.stage(csv_path, lab.grid_csv(grid, mm_per_unit=part.mm_per_unit).encode("utf-8"))
    picture = grid_png(
        view,
        grid,
        part_name=Path(args.part).stem,
        gripper=gripper,
        units=part.units,
        mm_per_unit=part.mm_per_unit,
    )
    outputs.stage(png_path, picture)
    note = f"; {grid.skipped} left out where {gripper.name} would collide" if grid.skipped else ""
    kept = "" if view.kept else f" (note: view {view.name} is discarded by grasp: {view.reason})"
    return (
        f"{len(grid)} points, {args.spacing:g} {part.units} apart, in view {view.name} of "
        f"{args.part}{note}{kept}"
    )
