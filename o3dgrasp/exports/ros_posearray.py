"""``ros-posearray``: the TCP poses as a geometry_msgs/PoseArray in YAML (ROS 2, or ROS 1
with ``--ros 1``).

One pose per grasp, in rank order, in the part file's frame (``header.frame_id`` =
``--frame``); positions in ``--units``, orientation the unit quaternion (x, y, z, w) with
w >= 0.  The text is what ``ros2 topic pub TOPIC geometry_msgs/msg/PoseArray "$(cat
FILE)"`` takes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ._convert import header, length_factor, pose_messages, scaled, yaml_bytes

if TYPE_CHECKING:
    from ..document.grasps import GraspsDocument, GripperGrasps
    from . import ExportOptions

__all__ = ["export", "pose_array"]


def pose_array(document: GraspsDocument, grasps: GripperGrasps, options: ExportOptions) -> dict:
    """The PoseArray message as a dict."""
    poses = scaled(grasps.object_from_tcp, length_factor(document.units, options.units))
    return {"header": header(options.frame, options.ros), "poses": pose_messages(poses)}


def export(document: GraspsDocument, grasps: GripperGrasps, options: ExportOptions) -> bytes:
    return yaml_bytes(pose_array(document, grasps, options))
