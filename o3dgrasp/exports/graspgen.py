"""``graspgen``: NVIDIA GraspGen's suction-grasp JSON.

The layout is the one GraspGen's suction data generation writes (its
``grasp_gen/dataset/suction.py``, "ACRONYM dataset file format")::

    {"object": {"file": ..., "scale": ...},
     "gripper": {...},
     "grasps": {"transforms": N x 4 x 4, "suction_points": N x 3, "approach_vectors": N x 3,
                "object_in_gripper": N, "is_sealed": N, "score": N}}

In that file a grasp's transform is the suction cup's frame as GraspGen's suction
gripper asset defines it: origin at the cup's contact centre, z along the surface normal
*out of* the part (the cup's body lies along +z, its rim in the xy plane), and
``approach_vectors`` are that same normal.  Our TCP's z points into the part, so
``transforms[i] = matrix · R_y(180°)`` (x and z negated, y kept): the half turn that
GraspGen's gripper configuration lists as ``transform_offset_from_asset_to_graspgen_
convention`` ([[0, 0, 0], [0, 1, 0, 0]]) turns it back into GraspGen's own convention,
z = approach, which is our TCP pose.  ``standoff_distance`` is 0: the transforms sit on
the surface.  Lengths are metres unless ``--units mm``; ``object.scale`` turns the part
file's coordinates into them (0.001 for a part in mm).
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import numpy as np

from ..errors import InvalidInputError
from ._convert import length_factor, scaled

if TYPE_CHECKING:
    from ..document.grasps import GraspsDocument, GripperGrasps
    from . import ExportOptions

__all__ = ["CUP_FROM_TCP", "export", "graspgen_document"]

#: The GraspGen suction cup frame in our TCP frame: a half turn about y.
CUP_FROM_TCP = np.diag([-1.0, 1.0, -1.0, 1.0])


def graspgen_document(
    document: GraspsDocument, grasps: GripperGrasps, options: ExportOptions
) -> dict:
    """The GraspGen suction-grasp document as a dict."""
    if not len(grasps):
        raise InvalidInputError(
            f"{document.path}: gripper {grasps.name} has no grasps: GraspGen's loader "
            "(np.array(transforms)[np.array(object_in_gripper)]) cannot index empty lists"
        )
    factor = length_factor(document.units, options.units)
    transforms = (
        scaled(grasps.object_from_tcp, factor) @ CUP_FROM_TCP
    )  # CUP_FROM_TCP is its own inverse
    total = document.weights_sum
    scores = grasps.scores / total if total else grasps.scores
    gripper = {
        "name": grasps.name,
        "kind": grasps.kind,
        "file": grasps.path,
        "standoff_distance": 0.0,
    }
    if grasps.flange_from_tcp is not None:
        gripper["flange_from_tcp"] = scaled(grasps.flange_from_tcp, factor).tolist()
    return {
        "object": {"file": document.part_path, "scale": factor},
        "gripper": gripper,
        "grasps": {
            "transforms": transforms.tolist(),
            "suction_points": transforms[:, :3, 3].tolist(),
            "approach_vectors": (transforms[:, :3, 2] + 0.0).tolist(),
            "object_in_gripper": [h is True for h in grasps.holds],
            "is_sealed": grasps.sealed.tolist(),
            "score": scores.tolist(),
        },
    }


def export(document: GraspsDocument, grasps: GripperGrasps, options: ExportOptions) -> bytes:
    return (json.dumps(graspgen_document(document, grasps, options)) + "\n").encode("utf-8")
