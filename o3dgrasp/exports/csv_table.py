"""``csv``: one row per grasp, in rank order, for robot controllers that read tables.

Columns: ``rank, gripper, score, holds`` (``true``, ``false``, or empty when the part's
mass is unknown), the TCP position ``x_<unit>, y_<unit>, z_<unit>`` in ``--units``, and
the TCP orientation in the part file's frame as ``--rotation`` asks:

- ``quat-xyzw``: ``qx, qy, qz, qw`` (unit quaternion, qw >= 0);
- ``quat-wxyz``: ``qw, qx, qy, qz`` (the same, scalar first: ABB's q1..q4);
- ``rotvec``: ``rx_rad, ry_rad, rz_rad``, the rotation vector (axis x angle, radians; UR);
- ``euler-zyx-deg``: ``a_deg, b_deg, c_deg``, R = Rz(A) · Ry(B) · Rx(C), degrees (KUKA's
  A B C; at B = ±90° only A - C or A + C is defined, and C is written 0).

Every rotation comes from the grasp's ``matrix`` through scipy's ``Rotation``.  Numbers
are fixed-point, never in exponent notation: positions with 6 decimals in m and 4 in mm,
rotations and scores with at most 6 (trailing zeros dropped); ``--decimals N`` writes
every number with N.
"""

from __future__ import annotations

import csv
import io
import warnings
from typing import TYPE_CHECKING

import numpy as np

from ._convert import length_factor, quaternions_xyzw, scaled

if TYPE_CHECKING:
    from ..document.grasps import GraspsDocument, GripperGrasps
    from . import ExportOptions

__all__ = ["ROTATION_COLUMNS", "export", "rotation_columns"]

#: The header of the rotation columns of each ``--rotation``.
ROTATION_COLUMNS = {
    "quat-xyzw": ("qx", "qy", "qz", "qw"),
    "quat-wxyz": ("qw", "qx", "qy", "qz"),
    "rotvec": ("rx_rad", "ry_rad", "rz_rad"),
    "euler-zyx-deg": ("a_deg", "b_deg", "c_deg"),
}


def rotation_columns(rotations: np.ndarray, rotation: str) -> np.ndarray:
    """(N, 3) rotation matrices as the (N, k) columns of *rotation* (:data:`ROTATION_COLUMNS`)."""
    from scipy.spatial.transform import Rotation

    if len(rotations) == 0:
        return np.zeros((0, len(ROTATION_COLUMNS[rotation])))
    poses = np.zeros((len(rotations), 4, 4))
    poses[:, :3, :3] = rotations
    if rotation == "quat-xyzw":
        return quaternions_xyzw(poses)
    if rotation == "quat-wxyz":
        return quaternions_xyzw(poses)[:, [3, 0, 1, 2]]
    r = Rotation.from_matrix(rotations)
    if rotation == "rotvec":
        return r.as_rotvec() + 0.0
    with warnings.catch_warnings():  # gimbal lock (B = ±90°): scipy sets C = 0, as documented
        warnings.simplefilter("ignore", UserWarning)
        return r.as_euler("ZYX", degrees=True) + 0.0  # intrinsic Z, Y', X'': A, B, C


def _holds(value: bool | None) -> str:
    return "" if value is None else "true" if value else "false"


#: Default decimals of positions per unit (1e-6 m, 1e-4 mm: a micrometre and finer than
#: any robot repeats), and at most this many for rotations and scores.
POSITION_DECIMALS = {"m": 6, "mm": 4}
DECIMALS = 6


def fixed(values: np.ndarray, decimals: int, *, trim: bool = False) -> list[str]:
    """Each value in fixed-point notation with *decimals* decimals (never an exponent;
    -0 as 0); with *trim*, trailing zeros dropped (at most *decimals*)."""
    texts = []
    for v in np.asarray(values, dtype=np.float64).ravel().tolist():
        text = f"{v:.{decimals}f}"
        if text.lstrip("-").strip("0.") == "":
            text = text.lstrip("-")  # -0.000 is 0.000
        if trim and "." in text:
            text = text.rstrip("0")
            text += "0" if text.endswith(".") else ""
        texts.append(text)
    return texts


def export(document: GraspsDocument, grasps: GripperGrasps, options: ExportOptions) -> bytes:
    unit = options.units
    poses = scaled(grasps.object_from_tcp, length_factor(document.units, unit))
    rotation = rotation_columns(poses[:, :3, :3], options.rotation)
    given = options.decimals
    places = POSITION_DECIMALS[unit] if given is None else given
    trim = given is None  # the defaults write at most DECIMALS for rotations and scores
    angle_places = DECIMALS if given is None else given
    scores = fixed(grasps.scores, angle_places, trim=trim)
    positions = np.array(fixed(poses[:, :3, 3], places), dtype=object).reshape(-1, 3)
    angles = np.array(fixed(rotation, angle_places, trim=trim), dtype=object).reshape(
        len(rotation), len(ROTATION_COLUMNS[options.rotation])
    )
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(
        [
            "rank",
            "gripper",
            "score",
            "holds",
            f"x_{unit}",
            f"y_{unit}",
            f"z_{unit}",
            *ROTATION_COLUMNS[options.rotation],
        ]
    )
    for i, rank in enumerate(grasps.ranks.tolist()):
        writer.writerow(
            [
                rank,
                grasps.name,
                scores[i],
                _holds(grasps.holds[i]),
                *positions[i],
                *angles[i],
            ]
        )
    return out.getvalue().encode("utf-8")
