"""Shared conversions of the exports: units, quaternions, ROS message pieces, YAML."""

from __future__ import annotations

import numpy as np

from ..settings import UNITS_TO_MM

__all__ = ["header", "length_factor", "pose_messages", "quaternions_xyzw", "scaled", "yaml_bytes"]


def length_factor(document_units: str, units: str) -> float:
    """Multiply a length in *document_units* by this to have it in *units*."""
    return UNITS_TO_MM[document_units] / UNITS_TO_MM[units]


def scaled(poses: np.ndarray, factor: float) -> np.ndarray:
    """Copy of (..., 4, 4) *poses* with the translations times *factor*.

    Translations are rounded to 1e-9 of the new unit (so that 156.5 mm is written
    0.1565 m, not 0.15650000000000003); rotations are left exact.
    """
    out = np.array(poses, dtype=np.float64)
    out[..., :3, 3] = np.round(out[..., :3, 3] * factor, 9) + 0.0
    return out


def quaternions_xyzw(poses: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions (x, y, z, w), w >= 0, of the rotations of (N, 4, 4) poses."""
    from scipy.spatial.transform import Rotation

    if len(poses) == 0:
        return np.zeros((0, 4))
    return Rotation.from_matrix(poses[:, :3, :3]).as_quat(canonical=True) + 0.0


def header(frame_id: str, ros: int = 2) -> dict:
    """A std_msgs/Header of ROS *ros*: time zero ("now" is the publisher's), the frame.

    ROS 2's has ``stamp {sec, nanosec}``; ROS 1's a ``seq`` and ``stamp {secs, nsecs}``.
    """
    if ros == 1:
        return {"seq": 0, "stamp": {"secs": 0, "nsecs": 0}, "frame_id": frame_id}
    return {"stamp": {"sec": 0, "nanosec": 0}, "frame_id": frame_id}


def pose_messages(poses: np.ndarray) -> list[dict]:
    """geometry_msgs/Pose of each (N, 4, 4) pose: position x y z, orientation x y z w."""
    quats = quaternions_xyzw(poses).tolist()
    positions = poses[:, :3, 3].tolist()
    return [
        {
            "position": dict(zip("xyz", p, strict=True)),
            "orientation": dict(zip("xyzw", q, strict=True)),
        }
        for p, q in zip(positions, quats, strict=True)
    ]


def yaml_bytes(data) -> bytes:
    """Block-style YAML in the order given, as UTF-8 (PyYAML's safe dumper)."""
    import yaml

    class Dumper(yaml.SafeDumper):
        def ignore_aliases(self, data) -> bool:
            return True  # repeated pieces (one approach for all grasps) are written out

    text = yaml.dump(
        data, Dumper=Dumper, sort_keys=False, default_flow_style=False, allow_unicode=True
    )
    return text.encode("utf-8")
