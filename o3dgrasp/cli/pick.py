"""``o3dgrasp pick``: the grasps of the parts found in a filled bin that are free right now."""

from __future__ import annotations

import argparse
import logging
import sys
import time
from dataclasses import fields

from ..results.picking import PickSettings
from ._modelfree import add_model_free_options
from ._options import add_viewer_options, finish_outputs, picks_recorder, say_written, xyz

HELP = "choose, for the parts found in a filled bin, the grasps that are free right now"

_log = logging.getLogger(__name__)
# The field defaults, read without building a PickSettings (which imports numpy).
_DEFAULT = {f.name: f.default for f in fields(PickSettings)}


def add_parser(sub: argparse._SubParsersAction) -> None:
    from ..settings import UNITS_TO_MM

    p = sub.add_parser(
        "pick",
        help=HELP,
        description=(
            "Check every grasp of every detected part against the bin's scan: within the "
            "tilt, every switched-on pad on surface the scan sees, the gripper's swept "
            "volume free of the scan and the bin, and holding. Prints the pick order and "
            "writes the free grasps in the world frame (docs/formats.md)."
        ),
        epilog=(
            "example: o3dgrasp pick --scene samples/bin/scan.npy --poses samples/bin/POSES.json "
            "--bin 0,0,0,450,330,150 --out picks.json"
        ),
    )
    p.add_argument(
        "--scene",
        metavar="SCAN",
        required=True,
        help="the bin's point cloud in the world frame (PLY, PCD, XYZ, PTS, NPY)",
    )
    found = p.add_mutually_exclusive_group(required=True)
    found.add_argument(
        "--poses",
        metavar="POSES.json",
        help="the detections: units and instances with id, grasps JSON and world_from_object",
    )
    found.add_argument(
        "--grasps",
        action="append",
        metavar="GRASPS.json",
        help="instead of --poses: locate the parts these grasps JSONs name in the scan, as "
        "'o3dgrasp locate' does, and pick from them (repeatable; lengths in the first one's units)",
    )
    found.add_argument(
        "--model-free",
        action="store_true",
        help="no poses and no CAD: grasp the scan's own smooth regions (with -g gripper "
        "files, --bin, and --thickness for the mass; docs/picking.md)",
    )
    p.add_argument(
        "--min-fitness",
        type=float,
        default=0.8,
        metavar="F",
        help="with --grasps: as for 'o3dgrasp locate' (default 0.8)",
    )
    p.add_argument(
        "--poses-out",
        metavar="POSES.json",
        help="with --grasps: also write the poses located (atomically)",
    )
    p.add_argument(
        "--bin",
        metavar="BOX|MESH",
        help="the bin: its inner box xmin,ymin,zmin,xmax,ymax,zmax (world frame, the poses' "
        "units) or a mesh file; without it only the scan constrains the gripper",
    )
    p.add_argument(
        "--bin-clearance",
        type=float,
        default=_DEFAULT["bin_clearance_mm"],
        metavar="MM",
        help="below the rim the bin's walls are solid: a grasp whose pads (at the grasp, "
        "along the approach, at the pre-grasp) or swept body come nearer a wall than this "
        f"collides (default {_DEFAULT['bin_clearance_mm']:g})",
    )
    p.add_argument(
        "--max-tilt",
        type=float,
        default=_DEFAULT["max_tilt_deg"],
        metavar="DEG",
        help=f"largest angle of the approach from straight down (default {_DEFAULT['max_tilt_deg']:g})",
    )
    p.add_argument(
        "--sensor",
        type=xyz,
        metavar="X,Y,Z",
        help="the sensor's position (world frame, the poses' units); default: far above "
        "along --up (an orthographic view)",
    )
    p.add_argument(
        "--up",
        default="+z",
        metavar="DIR",
        help="the world's up: +z (default), -y, ... or X,Y,Z",
    )
    p.add_argument(
        "--tolerance",
        type=float,
        default=_DEFAULT["surface_tolerance_mm"],
        metavar="MM",
        help="how far scan points may lie from a part's surface and still show it, and "
        "material above the contact plane still be the part's own (with the gripper's "
        f"compliance); keep it below the sheet thickness (default {_DEFAULT['surface_tolerance_mm']:g})",
    )
    p.add_argument(
        "--min-seen",
        type=float,
        default=_DEFAULT["min_seen_fraction"],
        metavar="F",
        help="fraction of each switched-on pad's material the scan must see "
        f"(default {_DEFAULT['min_seen_fraction']:g})",
    )
    p.add_argument(
        "--approach-distance",
        type=float,
        metavar="MM",
        help="straight approach from the pre-grasp (default: the gripper's, else 50)",
    )
    p.add_argument(
        "--allow-unknown-holds",
        action="store_true",
        help="count grasps whose holding is unknown (null: no mass) as holding",
    )
    p.add_argument(
        "-g",
        "--gripper",
        action="append",
        metavar="NAME|G.toml",
        help="only the grasps of this gripper (repeatable; default: every gripper of each "
        "grasps JSON); with --model-free: a gripper file (repeatable, required)",
    )
    add_model_free_options(p)
    p.add_argument(
        "--scan-units",
        choices=tuple(UNITS_TO_MM),
        help="the scan's length unit (default: the poses' units)",
    )
    p.add_argument(
        "--scan-pixel",
        type=float,
        metavar="MM",
        help="pixel of the sensor's range image (default: 1.5 x the scan's point spacing)",
    )
    p.add_argument(
        "--out",
        "-o",
        metavar="FILE.json",
        help="write the picks as JSON (atomically); - writes it to standard output, and the "
        "table to standard error",
    )
    rec = p.add_argument_group("Rerun recording", "the scan, the parts and their grasps by verdict")
    rec.add_argument("--rrd", metavar="FILE.rrd", help="write a recording file (atomically)")
    add_viewer_options(rec)
    p.set_defaults(run=run)


def settings_from_args(args: argparse.Namespace) -> PickSettings:
    """The :class:`PickSettings` of the command's options (errors in the options' words)."""
    from ..errors import InvalidInputError
    from ..settings import UNITS_TO_MM
    from ..sources.pointcloud import parse_direction

    up = tuple(parse_direction(args.up, "--up"))
    sensor = None
    if args.sensor is not None:
        sensor = tuple(x * UNITS_TO_MM[_units(args)] for x in args.sensor)
    names = {
        "max_tilt_deg": "--max-tilt",
        "surface_tolerance_mm": "--tolerance",
        "min_seen_fraction": "--min-seen",
        "approach_distance_mm": "--approach-distance",
        "scan_pixel_mm": "--scan-pixel",
        "bin_clearance_mm": "--bin-clearance",
    }
    try:
        return PickSettings(
            max_tilt_deg=args.max_tilt,
            up=up,
            sensor_mm=sensor,
            surface_tolerance_mm=args.tolerance,
            min_seen_fraction=args.min_seen,
            approach_distance_mm=args.approach_distance,
            allow_unknown_holds=args.allow_unknown_holds,
            scan_pixel_mm=args.scan_pixel,
            bin_clearance_mm=args.bin_clearance,
        )
    except InvalidInputError as exc:
        text = str(exc)
        for field, option in names.items():
            text = text.replace(f"`{field}`", f"`{option}`")
        raise InvalidInputError(text) from None


def _units(args: argparse.Namespace) -> str:
    """The unit of the run's lengths: POSES.json's, or with --grasps the first grasps JSON's
    (with --model-free the scan's)."""
    if args.model_free:
        return args.scan_units or "mm"
    if args.poses is not None:
        from ..document.poses import read_poses

        return read_poses(args.poses).units
    from ..document.grasps import read_grasps_document

    return read_grasps_document(args.grasps[0]).units


def _located_scene(args: argparse.Namespace, settings: PickSettings, outputs):
    """``--grasps``: locate the parts in the scan; the scene of what was found."""
    from ..errors import InvalidInputError
    from ..locating import locate_parts
    from ..locating.inputs import check_scale, load_parts
    from ..picking.inputs import located_scene, parse_bin, read_scan
    from ..results.locating import LocateSettings

    grippers = tuple(args.gripper) if args.gripper else None
    parts, units, grasps = load_parts(args.grasps, _units(args), grippers=grippers)
    outputs.add_inputs([p.path for p in parts])
    scan = read_scan(args.scene, units=args.scan_units or units)
    check_scale(args.scene, scan, parts)
    bin_geometry = parse_bin(args.bin, units=units) if args.bin else None
    try:
        how = LocateSettings(up=settings.up, sensor_mm=settings.sensor_mm,
                             min_fitness=args.min_fitness, scan_pixel_mm=settings.scan_pixel_mm)  # fmt: skip
    except InvalidInputError as exc:
        raise InvalidInputError(str(exc).replace("`min_fitness`", "`--min-fitness`")) from None
    located = locate_parts(scan, list(parts), settings=how, bin_geometry=bin_geometry,
                           scan_path=args.scene, units=units)  # fmt: skip
    return located, located_scene(scan, located, grasps, scan_path=args.scene, bin=bin_geometry,
                                  poses_path="<located>")  # fmt: skip


def run(args: argparse.Namespace) -> int:
    import os

    from .._files import STDOUT, Outputs
    from ..document import picks_bytes
    from ..errors import InvalidInputError
    from ..picking import check_picks, load_scene

    if args.poses_out and not args.grasps:
        raise InvalidInputError("`--poses-out` writes what --grasps located: give --grasps")
    settings = settings_from_args(args)
    if args.model_free:
        from ._modelfree import run_model_free

        return run_model_free(args, settings)
    from ._modelfree import check_not_model_free

    check_not_model_free(args)
    to_stdout = args.out == STDOUT
    with Outputs(inputs=[args.scene, *([args.poses] if args.poses else args.grasps)]) as outputs:
        out = outputs.file(args.out, "--out") if args.out and not to_stdout else None
        rrd = outputs.file(args.rrd, "--rrd") if args.rrd else None
        poses_out = outputs.file(args.poses_out, "--poses-out") if args.poses_out else None
        if args.connect:
            from ..recording import check_viewer_url

            check_viewer_url(args.connect)
        t0 = time.perf_counter()
        if args.grasps:
            located, scene = _located_scene(args, settings, outputs)
            if poses_out is not None:
                from ..document.poses import located_bytes

                folder = os.path.abspath(os.path.dirname(os.path.abspath(args.poses_out)))
                outputs.stage(poses_out, located_bytes(located, folder=folder))
        else:
            scene = load_scene(
                args.scene,
                args.poses,
                bin=args.bin,
                scan_units=args.scan_units,
                grippers=tuple(args.gripper) if args.gripper else None,
            )
        outputs.add_inputs(scene.files)  # the files the grasps JSONs name: none is an output
        _log.info("loaded the scene in %.3f s", time.perf_counter() - t0)
        result = check_picks(scene, settings)
        _log.info(
            "checks: %s",
            ", ".join(f"{k} {v * 1000:.0f} ms" for k, v in result.timings_s.items()),
        )
        data = picks_bytes(result)
        finish_outputs(outputs, args, out=out, rrd=rrd, data=data,
                       record=picks_recorder(result))  # fmt: skip
    if to_stdout:
        sys.stdout.write(data.decode("utf-8"))
        sys.stdout.flush()
    if not args.quiet:
        say = sys.stderr if to_stdout else sys.stdout
        print_summary(result, file=say)
        say_written(args, to_stdout=to_stdout, file=say, also=[args.poses_out] if args.poses_out else ())
    return 0


def print_summary(result, *, file=None) -> None:
    """The table a user reads: the scene, then one line per instance in pick order."""
    file = file or sys.stdout

    def say(line: str = "") -> None:
        print(line, file=file)

    scene = result.scene
    s = result.settings
    where = (
        "far above (orthographic)"
        if s.sensor_mm is None
        else "at (" + ", ".join(f"{x:g}" for x in s.sensor_mm) + ") mm"
    )
    say(
        f"scan: {scene.scan_path} ({len(scene.scan_mm)} points; range image "
        f"{result.pixel_mm:.2g} mm pixels; sensor {where})"
    )
    if scene.bin is None:
        say("bin: none given (only the scan constrains the gripper)")
    elif scene.bin.box_mm is not None:
        lo, hi = scene.bin.box_mm
        say(
            "bin: box ("
            + ", ".join(f"{x:g}" for x in lo)
            + ") .. ("
            + ", ".join(f"{x:g}" for x in hi)
            + ") mm"
        )
    else:
        say(f"bin: mesh {scene.bin.path}")
    where = "located in the scan" if scene.poses_path == "<located>" else scene.poses_path
    say(f"poses: {where} ({len(scene.instances)} instances, units {scene.units})")
    picked = {i: n + 1 for n, i in enumerate(result.order)}
    rows = [*result.order, *(i for i in range(len(scene.instances)) if i not in picked)]
    width = max([8, *(len(i.id) for i in scene.instances)])
    from ..settings import UNITS_TO_MM

    scale = 1.0 / UNITS_TO_MM[scene.units]
    say(
        f"{'pick':>4}  {'instance':<{width}}  {'grasps':>6}  {'free':>5}  {'tilt':>5}  "
        f"{'covered':>7}  {'collision':>9}  {'holds':>5}  {'outside':>7}  {'exposed':>7}  "
        f"{'height':>7}  best free grasp"
    )
    for i in rows:
        inst, p = scene.instances[i], result.instances[i]
        r = p.rejected()
        if len(p.free):
            k = p.free[0]
            best = (
                f"#{inst.rank[k]} {inst.grippers[inst.gripper_index[k]].name} "
                f"(score {inst.score[k]:.3f}, tilt {p.tilt_deg[k]:.0f}°)"
            )
        else:
            best = "outside the bin" if p.outside_bin else "no free grasp"
        say(
            f"{picked.get(i, '–'):>4}  {inst.id:<{width}}  {inst.count:6d}  {len(p.free):5d}  "
            f"{r['tilt']:5d}  {r['covered']:7d}  {r['collision']:9d}  {r['holds']:5d}  "
            f"{r['outside_bin']:7d}  {p.exposure:7.2f}  {p.height_mm * scale:7.1f}  {best}"
        )
    if not result.order:
        say("no instance has a free grasp")
