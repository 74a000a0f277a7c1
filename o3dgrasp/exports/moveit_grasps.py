"""``moveit-grasps``: a list of ROS 2 moveit_msgs/Grasp in YAML.

MoveIt plans a grasp for the end effector's *parent link*, the robot's flange, so
``grasp_pose`` is the flange's pose (``object_from_flange``, the TCP pose through the
gripper's ``flange_from_tcp``) in the part file's frame (``--frame``).  The approach and
retreat (moveit_msgs/GripperTranslation) are directions of motion given in the flange
link's own frame, ``direction.header.frame_id`` = ``--flange-link``: MoveIt takes a
direction whose frame is the end effector's parent link as local to that link and
rotates it with the link's pose at the grasp (any other frame_id is read as a fixed
frame of the planning scene).  The approach moves along the TCP's +z (into the part), the
retreat back along its -z; in the flange frame these are the TCP's z axis turned by
``flange_from_tcp``, (0, 0, +1) and (0, 0, -1) for a straight tool.  ``desired_distance``
= ``min_distance`` = the gripper's approach or retreat distance, in ``--units``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import InvalidInputError
from ._convert import header, length_factor, pose_messages, scaled, yaml_bytes

if TYPE_CHECKING:
    from ..document.grasps import GraspsDocument, GripperGrasps
    from . import ExportOptions

__all__ = ["export", "grasp_messages"]


def _empty_posture() -> dict:
    """trajectory_msgs/JointTrajectory with no joints: a vacuum or magnet has no fingers."""
    return {"header": header(""), "joint_names": [], "points": []}


def grasp_messages(
    document: GraspsDocument, grasps: GripperGrasps, options: ExportOptions
) -> list[dict]:
    """The Grasp messages as dicts, in rank order."""
    missing = [
        key
        for key in (
            "object_from_flange",
            "flange_from_tcp",
            "approach_distance",
            "retreat_distance",
        )
        if getattr(grasps, key) is None
    ]
    if missing:
        raise InvalidInputError(
            f"{document.path}: gripper {grasps.name} has no `{missing[0]}` (written by an older "
            "o3dgrasp, without flanges): run `o3dgrasp grasp` again to export it for MoveIt"
        )
    factor = length_factor(document.units, options.units)
    flange_poses = pose_messages(scaled(grasps.object_from_flange, factor))
    approach = grasps.flange_from_tcp[:3, 2] + 0.0  # the TCP's +z, in the flange frame

    def translation(direction: np.ndarray, distance: float) -> dict:
        d = float(np.round(distance * factor, 9)) + 0.0
        return {
            "direction": {
                "header": header(options.flange_link),
                "vector": dict(zip("xyz", direction.tolist(), strict=True)),
            },
            "desired_distance": d,
            "min_distance": d,
        }

    pre = translation(approach, grasps.approach_distance)
    post = translation(-approach + 0.0, grasps.retreat_distance)
    return [
        {
            "id": f"{grasps.name}/{int(rank)}",
            "pre_grasp_posture": _empty_posture(),
            "grasp_posture": _empty_posture(),
            "grasp_pose": {"header": header(options.frame), "pose": pose},
            "grasp_quality": float(score),
            "pre_grasp_approach": pre,
            "post_grasp_retreat": post,
            "post_place_retreat": post,
            "max_contact_force": 0.0,
            "allowed_touch_objects": [],
        }
        for rank, score, pose in zip(grasps.ranks, grasps.scores, flange_poses, strict=True)
    ]


def export(document: GraspsDocument, grasps: GripperGrasps, options: ExportOptions) -> bytes:
    return yaml_bytes(grasp_messages(document, grasps, options))
