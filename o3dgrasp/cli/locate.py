"""``o3dgrasp locate``: find the parts in a filled bin's scan from their CAD; write POSES.json."""

from __future__ import annotations

import argparse
import logging
import os
import sys
from pathlib import Path

from ._options import add_viewer_options, finish_outputs, say_written, xyz

HELP = "find each part in a filled bin's scan from its CAD and write their poses (POSES.json)"

_log = logging.getLogger(__name__)


def add_parser(sub: argparse._SubParsersAction) -> None:
    from ..settings import UNITS_TO_MM

    p = sub.add_parser(
        "locate",
        help=HELP,
        description=(
            "Find every instance of the given parts in the scan of a filled bin: the scan's "
            "smooth regions are matched to the parts' planar faces, aligned on their outlines "
            "and checked against what the sensor sees. Only verified poses are reported; "
            "writes the POSES.json that 'o3dgrasp pick --poses' reads (docs/locating.md)."
        ),
        epilog=(
            "example: o3dgrasp locate --scene samples/bin/scan.npy --part samples/bin/hex_plate.json "
            "--part samples/bin/l_bracket.json --bin 0,0,0,450,330,150 --out POSES.json"
        ),
    )
    p.add_argument("--scene", metavar="SCAN", required=True,
                   help="the bin's point cloud in the world frame (PLY, PCD, XYZ, PTS, NPY)")  # fmt: skip
    p.add_argument(
        "--part",
        action="append",
        required=True,
        metavar="PART",
        help="a part to look for: its mesh or STEP file, or the grasps JSON 'o3dgrasp grasp' "
        "wrote for it (then POSES.json feeds 'pick --poses'); repeatable",
    )
    p.add_argument("--bin", metavar="BOX|MESH",
                   help="the bin: its inner box xmin,ymin,zmin,xmax,ymax,zmax (world frame, "
                   "--units) or a mesh file; without it the floor is the lowest large flat region")  # fmt: skip
    p.add_argument("--sensor", type=xyz, metavar="X,Y,Z",
                   help="the sensor's position (world frame, --units); default: far above "
                   "along --up (an orthographic view)")  # fmt: skip
    p.add_argument("--up", default="+z", metavar="DIR",
                   help="the world's up: +z (default), -y, ... or X,Y,Z")  # fmt: skip
    p.add_argument("--units", choices=tuple(UNITS_TO_MM),
                   help="unit of mesh parts, POSES.json, --bin and --sensor, and of the scan "
                   "unless --scan-units (default: the first part's, mm for a mesh)")  # fmt: skip
    p.add_argument("--scan-units", choices=tuple(UNITS_TO_MM),
                   help="the scan's length unit (default: --units)")  # fmt: skip
    p.add_argument("--min-fitness", type=float, default=0.8, metavar="F",
                   help="report a pose only when at least this share of the part's surface "
                   "that faces the sensor and is not covered is confirmed by the scan (default 0.8)")  # fmt: skip
    p.add_argument("--out", "-o", metavar="POSES.json",
                   help="write the poses (atomically); - writes them to standard output, and "
                   "the table to standard error")  # fmt: skip
    rec = p.add_argument_group("Rerun recording", "the scan coloured by instance, the posed parts")
    rec.add_argument("--rrd", metavar="FILE.rrd", help="write a recording file (atomically)")
    add_viewer_options(rec)
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from .._files import STDOUT, Outputs
    from ..document.poses import located_bytes
    from ..errors import InvalidInputError
    from ..locating import locate_parts
    from ..locating.inputs import check_scale, load_parts
    from ..picking.inputs import parse_bin, read_scan
    from ..results.locating import LocateSettings
    from ..settings import UNITS_TO_MM
    from ..sources.pointcloud import parse_direction

    to_stdout = args.out == STDOUT
    with Outputs(inputs=[args.scene, *args.part]) as outputs:
        out = outputs.file(args.out, "--out") if args.out and not to_stdout else None
        rrd = outputs.file(args.rrd, "--rrd") if args.rrd else None
        if args.connect:
            from ..recording import check_viewer_url

            check_viewer_url(args.connect)
        parts, units, _ = load_parts(args.part, args.units)
        outputs.add_inputs([p.path for p in parts])
        scan = read_scan(args.scene, units=args.scan_units or units)
        check_scale(args.scene, scan, parts)
        bin_geometry = parse_bin(args.bin, units=units) if args.bin else None
        scale = UNITS_TO_MM[units]
        sensor = None if args.sensor is None else tuple(x * scale for x in args.sensor)
        try:
            settings = LocateSettings(up=tuple(parse_direction(args.up, "--up")),
                                      sensor_mm=sensor, min_fitness=args.min_fitness)  # fmt: skip
        except InvalidInputError as exc:
            raise InvalidInputError(str(exc).replace("`min_fitness`", "`--min-fitness`")) from None
        result = locate_parts(scan, list(parts), settings=settings, bin_geometry=bin_geometry,
                              scan_path=args.scene, units=units)  # fmt: skip
        _log.info("locate: %s", ", ".join(f"{k} {v * 1000:.0f} ms" for k, v in result.timings_s.items()))
        folder = Path(args.out).parent if out is not None else Path.cwd()
        data = located_bytes(result, folder=os.path.abspath(folder))

        def record(rec):
            from ..recording.locate import log_located

            log_located(result, rec, bin_geometry=bin_geometry)

        finish_outputs(outputs, args, out=out, rrd=rrd, data=data, record=record)
    if to_stdout:
        sys.stdout.write(data.decode("utf-8"))
        sys.stdout.flush()
    if not args.quiet:
        say = sys.stderr if to_stdout else sys.stdout
        print_table(result, file=say)
        say_written(args, to_stdout=to_stdout, file=say)
    return 0


def print_table(result, *, file=None) -> None:
    """One line per instance found, then the regions no part explains."""
    from ..settings import UNITS_TO_MM

    file = file or sys.stdout
    scale = 1.0 / UNITS_TO_MM[result.units]
    print(f"scan: {result.scan_path} ({len(result.scan_mm)} points; range image "
          f"{result.pixel_mm:.2g} mm pixels)", file=file)  # fmt: skip
    width = max([8, *(len(i.id) for i in result.instances)])
    print(f"{'instance':<{width}}  {'part':<20}  {'fitness':>7}  {'rmse mm':>7}  {'visible':>7}  "
          f"{'symmetric':>9}  position ({result.units})", file=file)  # fmt: skip
    for inst in result.instances:
        name = Path(result.parts[inst.part_index].path).name
        at = ", ".join(f"{v * scale:.4g}" for v in inst.world_from_object[:3, 3])
        print(f"{inst.id:<{width}}  {name:<20}  {inst.fitness:7.3f}  {inst.rmse_mm:7.2f}  "
              f"{inst.visible_fraction:7.2f}  {len(inst.symmetric_to):9d}  ({at})", file=file)  # fmt: skip
    if not result.instances:
        print("no instance found", file=file)
    for region in result.unexplained:
        at = ", ".join(f"{v * scale:.4g}" for v in region.centre_mm)
        print(f"unexplained region: {region.area_mm2:.0f} mm² at ({at})", file=file)
