"""The JSON document of a run (docs/formats.md).

Positions and translations are converted from mm back to the part file's units; the
document says which (``"units"``).  Floats are rounded to 1e-9 (of the unit they are in),
so that last-bit noise can never change the bytes of a file.
"""

from __future__ import annotations

import json
import math
from typing import TYPE_CHECKING

import numpy as np

from .grasps import quaternion_xyzw
from .settings import describe

if TYPE_CHECKING:
    from .bin import PickResult
    from .gripper import Gripper
    from .results import GraspResult

__all__ = ["clean", "document_bytes", "dumps", "picks_bytes", "picks_to_dict", "result_to_dict"]


def clean(value):
    """JSON-ready copy: numpy to Python, floats rounded to 1e-9, -0.0 to 0.0, NaN to None."""
    if isinstance(value, dict):
        return {k: clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return clean(value.tolist())
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return round(float(value), 9) + 0.0 if math.isfinite(value) else None
    return value


_GRASP_SCALARS = (
    "score",
    "overlap_gripper",
    "overlap_workpiece",
    "cog",
    "smoothness",
    "roughness_mm",
    "angle_deg",
    "holding_force_n",
    "safety_factor",
    "peel_safety",
)


def _floats(values: list) -> np.ndarray:
    """float64 array of *values*, None (unknown) as NaN, which the document writes as null."""
    return np.array([np.nan if v is None else v for v in values], dtype=np.float64)


def _rounded(array: np.ndarray) -> list:
    """Vectorised :func:`clean` of a float array: rounded, NaN as None, nested lists."""
    a = np.round(np.asarray(array, dtype=np.float64), 9) + 0.0
    if np.isfinite(a).all():
        return a.tolist()
    return clean(a.tolist())


def _robot_poses(poses: np.ndarray, gripper: Gripper, scale: float):
    """(object_from_flange, pre_grasp), each (N, 4, 4), of TCP poses (N, 4, 4) in file units.

    object_from_flange = object_from_tcp @ inv(flange_from_tcp); pre_grasp = the TCP
    backed off along -approach by the approach distance: object_from_tcp @ translation(0,
    0, -d).  *scale* converts the gripper's mm into the poses' units.
    """
    tcp_from_flange = _rigid_inverse(gripper.flange_from_tcp)
    tcp_from_flange[:3, 3] *= scale
    back = np.eye(4)
    back[2, 3] = -gripper.approach_distance_mm * scale
    return poses @ tcp_from_flange, poses @ back


def _rigid_inverse(transform: np.ndarray) -> np.ndarray:
    r, t = transform[:3, :3], transform[:3, 3]
    inverse = np.eye(4)
    inverse[:3, :3] = r.T
    inverse[:3, 3] = -r.T @ t
    return inverse


def _robot_keys(gripper: Gripper, scale: float) -> dict:
    """A gripper entry's flange and straight moves, lengths in file units."""
    flange = np.array(gripper.flange_from_tcp, dtype=np.float64)
    flange[:3, 3] *= scale
    return {
        "flange_from_tcp": flange,
        "approach_distance": gripper.approach_distance_mm * scale,
        "retreat_distance": gripper.retreat_distance_mm * scale,
    }


def result_to_dict(result: GraspResult) -> dict:
    """The JSON document of a run (see docs/formats.md)."""
    from . import __version__

    part = result.part
    scale = 1.0 / part.mm_per_unit
    lo, hi = part.bbox_mm
    settings = result.settings

    def grasp_list(r) -> list[dict]:
        grasps = r.grasps
        if not grasps:
            return []
        poses = np.array([g.object_from_tcp for g in grasps])
        quats = quaternion_xyzw(poses[:, :3, :3])
        poses[:, :3, 3] *= scale
        flange, pre_grasp = _robot_poses(poses, r.gripper, scale)
        columns = {
            "position": poses[:, :3, 3],
            "approach": poses[:, :3, 2],
            "quaternion_xyzw": quats,
            "matrix": poses,
            "object_from_flange": flange,
            "pre_grasp": pre_grasp,
            **{key: _floats([getattr(g, key) for g in grasps]) for key in _GRASP_SCALARS},
        }
        columns = {key: _rounded(value) for key, value in columns.items()}
        pad_overlaps = _rounded(np.array([g.pad_overlaps for g in grasps]))
        tolerance = {
            key: _rounded(_floats([getattr(g, key) for g in grasps]))
            for key in ("tolerance_mm", "tolerance_deg")
        }
        weight = clean(result.part_weight_n)
        symmetry = clean(r.symmetry_deg)
        return [
            {
                "rank": g.rank,
                "score": columns["score"][i],
                "view": g.view,
                "pixel": list(g.pixel),
                **{key: columns[key][i] for key in columns if key != "score"},
                "symmetry_deg": symmetry,
                "pads": [
                    {"overlap": o, "on": on, "sealed": sealed}
                    for o, on, sealed in zip(pad_overlaps[i], g.pads_on, g.sealed, strict=True)
                ],
                "part_weight_n": weight,
                "holds": g.holds,
                **{key: values[i] for key, values in tolerance.items()},
            }
            for i, g in enumerate(grasps)
        ]

    doc = {
        "version": __version__,
        "units": part.units,
        "part": {
            "path": part.path,
            "body": part.body or None,
            "center_of_gravity": part.center_of_gravity_mm * scale,
            "bbox_min": lo * scale,
            "bbox_max": hi * scale,
            "closed": part.closed,
            "triangles": len(part.triangles),
            "mass_kg": result.part_mass_kg,
            "weight_n": result.part_weight_n,
        },
        "settings": describe(settings),
        "views": [
            {
                "name": v.name,
                "direction": v.direction,
                "shape": list(v.shape),
                "valid_pixels": v.valid_pixels,
                "kept": v.kept,
                **({"reason": v.reason} if v.reason else {}),
            }
            for v in result.views
        ],
        "selected_gripper": result.selected.gripper.name,
        "grippers": [
            {
                "name": r.gripper.name,
                "kind": r.gripper.kind,
                "path": r.gripper.path,
                "selection_score": r.selection_score,
                "symmetry_deg": r.symmetry_deg,
                "angles_deg": list(r.angles_deg),
                "switchable": r.gripper.switchable,
                **_robot_keys(r.gripper, scale),
                **({"note": r.note} if r.note else {}),
                "grasps": [],  # filled below, already JSON-ready
            }
            for r in result.grippers
        ],
    }
    doc = clean(doc)
    for entry, r in zip(doc["grippers"], result.grippers, strict=True):
        entry["grasps"] = grasp_list(r)
    return doc


def dumps(document: dict, *, one_per_line: tuple[str, ...] = ("grasps",)) -> str:
    """JSON text: indented, except that each entry of a ``grasps`` list sits on one line.

    One grasp per line keeps files of thousands of grasps readable and diffable, and lets
    the C encoder do the bulk of the work (Python's indenting encoder is ~10x slower).
    *one_per_line* names the lists written that way (a picks document's ``free``).
    """
    lists: list[list] = []

    def mark(value):
        if isinstance(value, dict):
            return {
                k: (_placeholder(lists, v) if k in one_per_line else mark(v))
                for k, v in value.items()
            }
        if isinstance(value, list):
            return [mark(v) for v in value]
        return value

    text = json.dumps(mark(document), indent=1)
    for i, grasps in enumerate(lists):
        lines = ",\n".join(json.dumps(g) for g in grasps)
        # json.dumps writes the placeholder's NUL as \u0000, which real text never contains
        text = text.replace(f'"\\u0000grasps{i}"', f"[\n{lines}\n]" if grasps else "[]", 1)
    return text + "\n"


def _placeholder(lists: list[list], grasps: list) -> str:
    lists.append(grasps)
    return f"\u0000grasps{len(lists) - 1}"


def document_bytes(result: GraspResult) -> bytes:
    """The JSON document of *result* as the bytes ``o3dgrasp grasp --out`` writes."""
    return dumps(result_to_dict(result)).encode("utf-8")


def picks_to_dict(result: PickResult) -> dict:
    """The picks document of a bin check (``o3dgrasp pick --out``, docs/formats.md).

    Lengths in the units of ``POSES.json``; per instance its free grasps in order and its
    rejections per reason; ``order`` the instances to pick, best first.
    """
    from .settings import UNITS_TO_MM

    scene = result.scene
    scale = 1.0 / UNITS_TO_MM[scene.units]
    instances = []
    for inst, picks in zip(scene.instances, result.instances, strict=True):
        k = picks.free
        grasp, pre = picks.world_from_tcp[k].copy(), picks.pre_grasp[k].copy()
        grasp[:, :3, 3] *= scale
        pre[:, :3, 3] *= scale
        grasp, pre = _rounded(grasp), _rounded(pre)
        tilt, score = _rounded(picks.tilt_deg[k]), _rounded(inst.score[k])
        names = [inst.grippers[j].name for j in inst.gripper_index[k]]
        ranks = inst.rank[k].tolist()
        free = [
            {
                "grasp_rank": ranks[n],
                "gripper": names[n],
                "world_from_tcp": grasp[n],
                "pre_grasp": pre[n],
                "tilt_deg": tilt[n],
                "score": score[n],
            }
            for n in range(len(k))
        ]
        instances.append({"id": inst.id, "free": free, "rejected": picks.rejected()})
    return {
        "units": scene.units,
        "order": [scene.instances[i].id for i in result.order],
        "instances": instances,
    }


def picks_bytes(result: PickResult) -> bytes:
    """The picks document as the bytes ``o3dgrasp pick --out`` writes (one free grasp a line)."""
    return dumps(picks_to_dict(result), one_per_line=("free",)).encode("utf-8")
