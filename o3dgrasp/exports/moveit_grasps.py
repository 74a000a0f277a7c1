"""``moveit-grasps``: a list of moveit_msgs/Grasp in YAML.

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
is the gripper's approach or retreat distance, in ``--units``; ``min_distance`` is
:data:`MIN_DISTANCE_FRACTION` of it: MoveIt's ``ApproachAndTranslateStage`` searches at
most ``desired_distance`` and accepts only a path longer than ``min_distance``, so equal
distances would reject every grasp.  The headers are ROS 2's, or ROS 1's with ``--ros 1``
(MoveIt 1's pick pipeline reads these messages).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ..errors import InvalidInputError
from ._convert import header, length_factor, pose_messages, scaled, yaml_bytes

if TYPE_CHECKING:
    from ..document.grasps import GraspsDocument, GripperGrasps
    from . import ExportOptions

__all__ = ["MIN_DISTANCE_FRACTION", "export", "grasp_messages"]

#: ``min_distance`` as a fraction of ``desired_distance``: MoveIt accepts an approach or a
#: retreat that got at least this far.
MIN_DISTANCE_FRACTION = 0.5


def _empty_posture(ros: int) -> dict:
    """trajectory_msgs/JointTrajectory with no joints: a vacuum or magnet has no fingers."""
    return {"header": header("", ros), "joint_names": [], "points": []}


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

    for key in ("approach_distance", "retreat_distance"):
        if not getattr(grasps, key) > 0:
            raise InvalidInputError(
                f"{document.path}: gripper {grasps.name} has `{key}` 0: MoveIt needs a "
                "straight move of some length (0 < min_distance < desired_distance); give "
                f"the gripper file an {key} and run `o3dgrasp grasp` again"
            )

    def translation(direction: np.ndarray, distance: float) -> dict:
        d = float(np.round(distance * factor, 9)) + 0.0
        return {
            "direction": {
                "header": header(options.flange_link, options.ros),
                "vector": dict(zip("xyz", direction.tolist(), strict=True)),
            },
            "desired_distance": d,
            "min_distance": float(np.round(d * MIN_DISTANCE_FRACTION, 9)) + 0.0,
        }

    pre = translation(approach, grasps.approach_distance)
    post = translation(-approach + 0.0, grasps.retreat_distance)
    return [
        {
            "id": f"{grasps.name}/{int(rank)}",
            "pre_grasp_posture": _empty_posture(options.ros),
            "grasp_posture": _empty_posture(options.ros),
            "grasp_pose": {"header": header(options.frame, options.ros), "pose": pose},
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
