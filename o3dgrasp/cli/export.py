"""``o3dgrasp export``: a grasps document in a robot's or a planner's format."""

from __future__ import annotations

import argparse
import sys

from ..errors import InvalidInputError
from ..exports import FORMATS, ROTATIONS, UNITS

HELP = "write the grasps of a grasps JSON as ROS, MoveIt, GraspGen or CSV"


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "export",
        help=HELP,
        description=(
            "Read the JSON that 'o3dgrasp grasp --out' wrote and write one gripper's grasps, "
            "in rank order, for robot software: a ROS geometry_msgs/PoseArray of the TCP "
            "poses (YAML), MoveIt moveit_msgs/Grasp messages posed at the flange (YAML), "
            "NVIDIA GraspGen's suction-grasp JSON, or a CSV table. Conventions: "
            "docs/formats.md, Exports."
        ),
        epilog=(
            "example: o3dgrasp export grasps.json --format csv --units mm --rotation quat-wxyz "
            "--out grasps_abb.csv"
        ),
    )
    p.add_argument("document", metavar="GRASPS.json", help="the JSON of 'o3dgrasp grasp --out'")
    p.add_argument("--format", "-f", required=True, choices=tuple(FORMATS), help="what to write")
    p.add_argument(
        "--out",
        "-o",
        required=True,
        metavar="FILE",
        help="output file (written atomically); - writes it to standard output",
    )
    p.add_argument(
        "--units", choices=UNITS, default="m", help="length unit of the export (default m)"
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


def run(args: argparse.Namespace) -> int:
    from .._files import STDOUT, Outputs
    from ..exports import ExportOptions, export_bytes, read_document

    if args.rotation is not None and args.format != "csv":
        raise InvalidInputError("--rotation applies to --format csv only")
    if args.flange_link is not None and args.format != "moveit-grasps":
        raise InvalidInputError("--flange-link applies to --format moveit-grasps only")
    for option, value in (("--frame", args.frame), ("--flange-link", args.flange_link)):
        if value is not None and not value.strip():
            raise InvalidInputError(f"{option} must name a frame, got {value!r}")
    options = ExportOptions(
        units=args.units,
        frame=args.frame,
        rotation=args.rotation or "quat-xyzw",
        flange_link=args.flange_link or "tool0",
    )
    to_stdout = args.out == STDOUT
    with Outputs(inputs=[args.document]) as outputs:
        out = None if to_stdout else outputs.file(args.out, "--out")
        document = read_document(args.document)
        grasps = document.gripper(args.gripper)
        data = export_bytes(document, args.format, grasps, options=options)
        if out is not None:
            outputs.stage(out, data)
        outputs.commit()
    if to_stdout:
        sys.stdout.buffer.write(data)
        sys.stdout.flush()
    if not args.quiet:
        say = sys.stderr if to_stdout else sys.stdout
        where = "standard output" if to_stdout else args.out
        print(
            f"wrote {len(grasps)} grasps of {grasps.name} as {args.format} ({args.units}) "
            f"to {where}",
            file=say,
        )
    return 0
