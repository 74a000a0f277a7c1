"""Build a synthetic filled bin for ``o3dgrasp pick``: scan, POSES.json and grasps JSONs.

    python tools/make_bin_scene.py samples/bin                      # the demo bin (six cases)
    python tools/make_bin_scene.py /tmp/bin --random 10 --seed 3    # ten random parts in layers
    python tools/make_bin_scene.py /tmp/bin --pose-error-mm 0.5 --pose-error-deg 0.3
    python tools/make_bin_scene.py /tmp/locate --sheet 10 --seed 3   # for o3dgrasp locate

Sample parts (samples/parts/*.stl) are dropped into a 450 x 330 x 150 mm box one after
another at their spots and yaws, each lowered until it rests on what lies below, so that
none interpenetrates (o3dgrasp.testing.bins).  The demo bin holds a hexagon fully covered
by a ribbed plate lying upside down on it, a slotted plate partly under a strip, a
hexagon leaning on the wall and a free L-bracket.  The bin is scanned from straight above
(o3dgrasp.testing.scans.synthetic_scan: first hits, noise along the normal, outliers);
the poses go to POSES.json (optionally with errors), and each part's grasps are made with
o3dgrasp's API (generate_grasps, document_bytes), with paths relative to the folder.
Deterministic for a seed.  Prints the command that checks the scene.

--sheet N writes a scene for ``o3dgrasp locate`` instead (o3dgrasp.testing.sheet_bins):
N sheet-metal parts (the sample parts and a Z-bracket, a U-channel, a notched plate and a
washer) dropped in layers at random spots, yaws and tilts, some upside down, brackets on
either flange; scanned by a pinhole sensor 1 m above the bin's centre (noise along the
rays, no return at grazing incidence, outliers); the scan, the part files and TRUTH.json
(poses and visible fractions).  --pixel-size, --grid, --max-grasps, --gripper, --density
and the pose errors do not apply to it.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        epilog=__doc__.split("\n\n", 1)[1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("folder", type=Path, help="where to write the scene (made if missing)")
    parser.add_argument(
        "--random", type=int, metavar="N", help="N random parts instead of the demo"
    )
    parser.add_argument(
        "--sheet",
        type=int,
        metavar="N",
        help="a scene for o3dgrasp locate: N sheet-metal parts, pinhole scan, TRUTH.json",
    )
    parser.add_argument(
        "--max-tilt",
        type=float,
        default=20.0,
        metavar="DEG",
        help="--sheet: largest tilt of a part (default 20)",
    )
    parser.add_argument(
        "--spacing",
        type=float,
        default=1.0,
        metavar="MM",
        help="--sheet: pixel spacing on the bin's floor (default 1)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--gripper",
        action="append",
        metavar="NAME",
        help="sample gripper(s) the grasps are made for (default pad_small)",
    )
    parser.add_argument(
        "--pixel-size", type=float, default=2.0, metavar="MM", help="of the grasps (default 2)"
    )
    parser.add_argument(
        "--grid", type=float, default=10.0, metavar="MM", help="grasp grid (default 10)"
    )
    parser.add_argument("--max-grasps", type=int, metavar="N", help="grasps per gripper at most")
    parser.add_argument(
        "--density",
        type=float,
        default=0.5,
        metavar="PER_MM2",
        help="scan points per mm² (default 0.5)",
    )
    parser.add_argument(
        "--noise", type=float, default=0.2, metavar="MM", help="scan noise (default 0.2)"
    )
    parser.add_argument("--pose-error-mm", type=float, default=0.0, metavar="MM")
    parser.add_argument("--pose-error-deg", type=float, default=0.0, metavar="DEG")
    parser.add_argument(
        "--scan-name",
        default="scan.npy",
        help="scan file name; .npy (float32) or a point-cloud suffix",
    )
    args = parser.parse_args(argv)
    if args.sheet:
        return _sheet_scene(args)

    from o3dgrasp.settings import Settings
    from o3dgrasp.testing import bins

    if args.random:
        parts = bins.random_layout(args.random, seed=args.seed)
    else:
        parts = bins.demo_layout(seed=args.seed)
    scan = bins.scan_bin(parts, points_per_mm2=args.density, noise_mm=args.noise, seed=args.seed)
    settings = Settings(
        pixel_size_mm=args.pixel_size, grid_mm=(args.grid, args.grid), max_grasps=args.max_grasps
    )
    written = bins.write_scene(
        args.folder,
        parts,
        scan,
        settings=settings,
        grippers=tuple(args.gripper or ("pad_small",)),
        pose_error_mm=args.pose_error_mm,
        pose_error_deg=args.pose_error_deg,
        seed=args.seed,
        scan_name=args.scan_name,
    )
    x, y, z = bins.DEMO_BIN
    for p in parts:
        print(f"{p.id:<20} {p.name:<18} {p.role}")
    print(f"wrote {', '.join(str(p) for p in written.values())}")
    print(
        f"check it: o3dgrasp pick --scene {written['scan']} --poses {written['poses']} "
        f"--bin 0,0,0,{x:g},{y:g},{z:g}"
    )
    return 0


def _sheet_scene(args) -> int:
    """Write the --sheet scene (o3dgrasp.testing.sheet_bins) and list its instances."""
    from o3dgrasp.testing import sheet_bins

    parts = sheet_bins.sheet_layout(args.sheet, seed=args.seed, max_tilt_deg=args.max_tilt)
    sensor = sheet_bins.default_sensor()
    scan = sheet_bins.pinhole_scan(
        parts, sensor_mm=sensor, spacing_mm=args.spacing, noise_mm=args.noise, seed=args.seed
    )
    visible = sheet_bins.visible_fractions(parts, sensor_mm=sensor)
    written = sheet_bins.write_locate_scene(
        args.folder, parts, scan, sensor_mm=sensor, visible=visible, scan_name=args.scan_name
    )
    for p, f in zip(parts, visible, strict=True):
        print(f"{p.id:<20} {p.name:<18} visible {f:5.3f}  {p.role}")
    print(f"{len(scan)} scan points; wrote {', '.join(str(p) for p in written.values())}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
