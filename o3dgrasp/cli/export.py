"""``o3dgrasp export``: a grasps document in a robot's or a planner's format."""

from __future__ import annotations

import argparse
import logging
import sys

from ..errors import InvalidInputError
from ..exports import FORMATS, METRE_FORMATS, ROS_FORMATS, ROS_VERSIONS, ROTATIONS, UNITS

HELP = "write the grasps of a grasps JSON as ROS, MoveIt, GraspGen or CSV (a picks JSON as SuctionNet)"

_log = logging.getLogger(__name__)
#: The format that reads a picks document (``pick --out``), not a grasps document.
SUCTIONNET = "suctionnet"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help=HELP,
        description=(
            "Read the JSON that 'o3dgrasp grasp --out' wrote and write one gripper's grasps, "
            "in rank order, for robot software: a ROS geometry_msgs/PoseArray of the TCP "
            "poses (YAML), MoveIt moveit_msgs/Grasp messages posed at the flange (YAML), "
            "NVIDIA GraspGen's suction-grasp JSON, or a CSV table; or the free grasps of a "
            "picks JSON ('o3dgrasp pick --out') as SuctionNet-1Billion's rows. Conventions: "
            "docs/formats.md, Exports."
        ),
        epilog=(
            "example: o3dgrasp export grasps.json --format csv --units mm --rotation quat-wxyz "
            "--out grasps_abb.csv"
        ),
    )
    p.add_argument(
        "document",
        metavar="GRASPS.json",
        help="the JSON of 'o3dgrasp grasp --out' (with --format suctionnet: of 'o3dgrasp pick --out')",
    )
    p.add_argument(
        "--format", "-f", required=True, choices=(*FORMATS, SUCTIONNET), help="what to write"
    )
    p.add_argument(
        "--out",
        "-o",
        required=True,
        metavar="FILE",
        help="output file (written atomically); - writes it to standard output",
    )
    p.add_argument(
        "--units",
        choices=UNITS,
        default="m",
        help="length unit of the export (default m; ROS, MoveIt and GraspGen read metres "
        "only, REP 103: mm is for csv)",
    )
    p.add_argument(
        "--ros",
        type=int,
        choices=ROS_VERSIONS,
        help="ros-posearray, moveit-grasps: the headers of ROS 2 (stamp sec, nanosec; the "
        "default) or ROS 1 (seq, stamp secs, nsecs: MoveIt 1's pick)",
    )
    p.add_argument(
        "--decimals",
        type=int,
        metavar="N",
        help="csv: every number with N decimals (default: positions 6 in m, 4 in mm; "
        "rotations and scores at most 6)",
    )
    p.add_argument(
        "--max-grasps",
        type=int,
        metavar="N",
        help="only the best N grasps (default: every grasp of the gripper)",
    )
    p.add_argument(
        "--frame",
        default="object",
        metavar="NAME",
        help="frame_id of the poses (ros-posearray, moveit-grasps): the part file's frame as "
        "the robot's TF tree names it (default object)",
    )
    p.add_argument(
        "--gripper",
        "-g",
        metavar="NAME",
        help="the gripper whose grasps to export (default: the selected, best one)",
    )
    p.add_argument(
        "--rotation",
        choices=ROTATIONS,
        help="csv: the rotation columns: quaternion x y z w (default), w x y z (ABB), "
        "rotation vector in radians (UR), Euler ZYX A B C in degrees (KUKA)",
    )
    p.add_argument(
        "--flange-link",
        metavar="LINK",
        help="moveit-grasps: the end effector's parent link, the frame of the approach and "
        "retreat directions (default tool0)",
    )
    p.set_defaults(run=run)


#: Linux's limit of one command-line argument (MAX_ARG_STRLEN, 32 pages).
ROS_ARGUMENT_BYTES = 128 * 1024


def _options(args: argparse.Namespace):
    """The ExportOptions of the command line, each option checked against the format."""
    from ..exports import ExportOptions

    fmt = args.format
    only = {
        "--rotation": (args.rotation, ("csv",)),
        "--decimals": (args.decimals, ("csv",)),
        "--flange-link": (args.flange_link, ("moveit-grasps",)),
        "--ros": (args.ros, ROS_FORMATS),
    }
    for option, (value, formats) in only.items():
        if value is not None and fmt not in formats:
            raise InvalidInputError(f"{option} applies to --format {' or '.join(formats)} only")
    if fmt in METRE_FORMATS and args.units != "m":
        raise InvalidInputError(
            f"--units {args.units}: {fmt} is read in metres only (ROS REP 103, GraspGen); "
            "--units mm is for --format csv"
        )
    for option, value in (("--frame", args.frame), ("--flange-link", args.flange_link)):
        if value is not None and not value.strip():
            raise InvalidInputError(f"{option} must name a frame, got {value!r}")
        if value is not None and fmt in ROS_FORMATS and value.startswith("/"):
            raise InvalidInputError(
                f"{option} {value}: ROS 2 frame ids have no leading '/'; give {value.lstrip('/')}"
            )
    if args.decimals is not None and not 0 <= args.decimals <= 12:
        raise InvalidInputError(f"--decimals must be an integer from 0 to 12, got {args.decimals}")
    if args.max_grasps is not None and args.max_grasps < 1:
        raise InvalidInputError(f"--max-grasps must be an integer >= 1, got {args.max_grasps}")
    return ExportOptions(
        units=args.units,
        frame=args.frame,
        rotation=args.rotation or "quat-xyzw",
        flange_link=args.flange_link or "tool0",
        ros=args.ros or 2,
        decimals=args.decimals,
    )


def run(args: argparse.Namespace) -> int:
    from .._files import STDOUT, Outputs
    from ..exports import export_bytes, read_document

    if args.format == SUCTIONNET:
        return _suctionnet(args)
    options = _options(args)
    to_stdout = args.out == STDOUT
    with Outputs(inputs=[args.document]) as outputs:
        out = None if to_stdout else outputs.file(args.out, "--out")
        document = read_document(args.document)
        grasps = document.gripper(args.gripper)
        if args.max_grasps is not None:
            grasps = grasps.first(args.max_grasps)
        data = export_bytes(document, args.format, grasps, options=options)
        if out is not None:
            outputs.stage(out, data)
        outputs.commit()
    if to_stdout:
        sys.stdout.buffer.write(data)
        sys.stdout.flush()
    if args.format in ROS_FORMATS and len(data) > ROS_ARGUMENT_BYTES:
        # grasps take about the same room each; 5 % spare for their digits' lengths
        fit = max(1, int(len(grasps) * ROS_ARGUMENT_BYTES / len(data) * 0.95))
        _log.warning(
            "%s is %d KiB, more than one command-line argument may be on Linux (128 KiB): "
            "`ros2 topic pub TOPIC TYPE \"$(cat FILE)\"` cannot take it; keep the best %d "
            "grasps with --max-grasps %d, or publish the file from a node (docs/formats.md)",
            "the export" if to_stdout else args.out,
            -(-len(data) // 1024),
            fit,
            fit,
        )
    if not args.quiet:
        say = sys.stderr if to_stdout else sys.stdout
        where = "standard output" if to_stdout else args.out
        print(
            f"wrote {len(grasps)} grasps of {grasps.name} as {args.format} ({args.units}) "
            f"to {where}",
            file=say,
        )
    return 0



def _suctionnet(args: argparse.Namespace) -> int:
    """``--format suctionnet``: a picks JSON's free grasps as SuctionNet-1Billion's rows."""
    from pathlib import Path

    from .._files import STDOUT, Outputs
    from ..document import read_picks
    from ..exports.suctionnet import suction_rows, suctionnet_bytes

    given = {"--ros": args.ros, "--decimals": args.decimals, "--rotation": args.rotation,
             "--flange-link": args.flange_link, "--max-grasps": args.max_grasps}  # fmt: skip
    for option, value in given.items():
        if value is not None:
            raise InvalidInputError(f"{option} does not apply to --format suctionnet")
    if args.frame != "object":
        raise InvalidInputError("--frame does not apply to --format suctionnet (world frame)")
    suffix = Path(args.out).suffix.lower() if args.out != STDOUT else ""
    if suffix not in (".npy", ".npz"):
        raise InvalidInputError(
            f"--out {args.out}: --format suctionnet writes a .npy (numpy.save) or .npz "
            "(numpy.savez) file"
        )
    with Outputs(inputs=[args.document]) as outputs:
        out = outputs.file(args.out, "--out")
        rows = suction_rows(read_picks(args.document), gripper=args.gripper, units=args.units)
        outputs.stage(out, suctionnet_bytes(rows, npz=suffix == ".npz"))
        outputs.commit()
    if not args.quiet:
        print(f"wrote {len(rows)} free grasps as suctionnet ({args.units}) to {args.out}")
    return 0
