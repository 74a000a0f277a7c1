"""Grasps for robot software: the grasps document in ROS, MoveIt, GraspGen and CSV form.

Each format is one module with ``export(document, grasps, options) -> bytes``; they read
the document ``o3dgrasp grasp --out`` wrote (:func:`read_document`), never a run, and the
caller writes the bytes through :mod:`o3dgrasp._files`.  The conventions (which link,
which frame, quaternion order, units) are in docs/formats.md, "Exports".

- ``ros-posearray`` (:mod:`.ros_posearray`): geometry_msgs/PoseArray of the TCP poses, YAML.
- ``moveit-grasps`` (:mod:`.moveit_grasps`): a list of moveit_msgs/Grasp, YAML, posed at
  the flange (the end effector's parent link) with approach and retreat.
- ``graspgen`` (:mod:`.graspgen`): NVIDIA GraspGen's suction-grasp JSON.
- ``csv`` (:mod:`.csv_table`): one row per grasp, with the rotation as a robot
  controller wants it (:data:`ROTATIONS`).

:mod:`.suctionnet` is the one export of a picks document (``o3dgrasp pick --out``): its
free grasps in pick order as SuctionNet-1Billion's rows.

Nothing heavy is imported here: the CLI reads :data:`FORMATS` for ``--help``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from ..document.grasps import GraspsDocument, GripperGrasps

__all__ = [
    "FORMATS",
    "METRE_FORMATS",
    "ROS_FORMATS",
    "ROS_VERSIONS",
    "ROTATIONS",
    "UNITS",
    "ExportOptions",
    "export_bytes",
    "read_document",
]

#: Format name -> the module that writes it.
FORMATS = {
    "ros-posearray": "ros_posearray",
    "moveit-grasps": "moveit_grasps",
    "graspgen": "graspgen",
    "csv": "csv_table",
}
#: The rotation columns of the CSV export: quaternion x y z w, quaternion w x y z (ABB),
#: rotation vector in radians (UR), Euler Z-Y'-X'' angles A B C in degrees (KUKA).
ROTATIONS = ("quat-xyzw", "quat-wxyz", "rotvec", "euler-zyx-deg")
#: Length units of the exports.
UNITS = ("m", "mm")
#: The formats ROS software reads: metres (REP 103) and ROS frame names.
ROS_FORMATS = ("ros-posearray", "moveit-grasps")
#: The formats whose readers take metres only.
METRE_FORMATS = (*ROS_FORMATS, "graspgen")
#: The ROS versions whose headers the ROS formats write.
ROS_VERSIONS = (1, 2)


@dataclass(frozen=True, slots=True)
class ExportOptions:
    """How to write an export.

    ``units``: lengths (translations, distances); ``frame``: the ``frame_id`` of the
    poses (the part file's frame, as the robot's TF tree names it); ``rotation``: the CSV
    rotation columns; ``flange_link``: the MoveIt end effector's parent link (the
    flange), the frame of the approach and retreat directions; ``ros``: the ROS whose
    headers the ROS exports write (1: ``seq`` and ``stamp {secs, nsecs}``, 2: ``stamp
    {sec, nanosec}``); ``decimals``: the CSV's decimals of every number (None: 6 for
    positions in m, 4 in mm, at most 6 for rotations and scores).
    """

    units: str = "m"
    frame: str = "object"
    rotation: str = "quat-xyzw"
    flange_link: str = "tool0"
    ros: int = 2
    decimals: int | None = None


def read_document(path) -> GraspsDocument:
    """Read and check a grasps document: :func:`o3dgrasp.document.read_grasps_document`."""
    from ..document.grasps import read_grasps_document

    return read_grasps_document(path)


def export_bytes(
    document: GraspsDocument, fmt: str, grasps: GripperGrasps, *, options: ExportOptions
) -> bytes:
    """The export of one gripper's *grasps* from *document* in format *fmt*."""
    from .. import _checks

    _checks.choice("format", fmt, FORMATS)
    _checks.choice("units", options.units, UNITS)
    _checks.choice("rotation", options.rotation, ROTATIONS)
    module = importlib.import_module(f".{FORMATS[fmt]}", __name__)
    return module.export(document, grasps, options)
