"""The JSON document of a run (docs/formats.md).

Positions and translations are converted from mm back to the part file's units; the
document says which (``"units"``).  Floats are rounded to 1e-9 (of the unit they are in),
so that last-bit noise can never change the bytes of a file.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from . import _gc
from .grasps import quaternion_xyzw
from .settings import describe

if TYPE_CHECKING:
    from .results import PickResult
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


def result_to_dict(result: GraspResult, *, max_grasps: int | None = None) -> dict:
    """The JSON document of a run (see docs/formats.md) as Python values.

    *max_grasps* keeps only the best that many grasps of each gripper (for a summary);
    :func:`document_bytes` writes the whole document much faster than ``dumps`` of this.
    """
    doc = _header(result)
    for entry, r in zip(doc["grippers"], result.grippers, strict=True):
        grasps = r.grasps[:max_grasps]
        entry["grasps"] = _grasp_dicts(_grasp_fields(result, r, grasps), len(grasps))
    return doc


def document_bytes(result: GraspResult) -> bytes:
    """The JSON document of *result* as the bytes ``o3dgrasp grasp --out`` writes.

    Equal to ``dumps(result_to_dict(result)).encode()``, but each grasp line comes from one
    %-format of its values (:func:`_grasp_lines`), not from a dict per grasp: on 60,000
    grasps 0.8 s instead of 4.3 s, and without the dicts' memory.
    """
    doc = _header(result)
    lines = []
    for entry, r in zip(doc["grippers"], result.grippers, strict=True):
        entry["grasps"] = []
        lines.append(_grasp_lines(_grasp_fields(result, r, r.grasps), len(r.grasps)))
    return dumps(doc, lines=lines).encode("utf-8")


def _header(result: GraspResult) -> dict:
    """The document without its grasps (each gripper's ``grasps`` list empty)."""
    from . import __version__

    part = result.part
    scale = 1.0 / part.mm_per_unit
    lo, hi = part.bbox_mm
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
        "settings": describe(result.settings),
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
                "grasps": [],
            }
            for r in result.grippers
        ],
    }
    return clean(doc)


class _PerGrasp:
    """One JSON value per grasp: ``values`` (JSON-ready Python values) and ``slot``, what
    fills the grasp line's ``%r`` (``values`` themselves: ints and finite floats, whose
    repr is their JSON text) or ``%s`` (their JSON texts)."""

    __slots__ = ("format", "slot", "values")

    def __init__(self, values: list, texts: list[str] | None = None) -> None:
        self.values = values
        self.slot = values if texts is None else texts
        self.format = "%r" if texts is None else "%s"

    @classmethod
    def floats(cls, array: np.ndarray) -> _PerGrasp:
        """Rounded to 1e-9 like :func:`clean`; NaN and infinities as null."""
        a = np.round(np.asarray(array, dtype=np.float64), 9) + 0.0
        values = a.tolist()
        if not np.isfinite(a).all():
            values = [v if math.isfinite(v) else None for v in values]
        distinct = set(values)
        if None not in distinct and 2 * len(distinct) > len(values):
            return cls(values)
        # Few distinct values (a flat part's rotations, a pad's full overlap): each is
        # written once and the line takes its text (repr is most of a line's cost).
        texts = {v: "null" if v is None else repr(v) for v in distinct}
        return cls(values, [texts[v] for v in values])

    @classmethod
    def ints(cls, array: np.ndarray) -> _PerGrasp:
        return cls(np.asarray(array, dtype=np.int64).tolist())

    @classmethod
    def literals(cls, values: list) -> _PerGrasp:
        """True, False or None each."""
        return cls(values, [_LITERALS[v] for v in values])

    @classmethod
    def strings(cls, values: list[str]) -> _PerGrasp:
        texts = {v: json.dumps(v) for v in set(values)}
        return cls(values, [texts[v] for v in values])


_LITERALS = {True: "true", False: "false", None: "null"}


def _grasp_fields(result: GraspResult, r, grasps: Sequence) -> dict:
    """A grasp's JSON object with a :class:`_PerGrasp` for each value that differs between
    grasps (arrays as lists of them) and JSON-ready constants for the others: the one
    description of a grasp entry, read by :func:`_grasp_dicts` and :func:`_grasp_lines`."""
    if not grasps:
        return {}
    scale = 1.0 / result.part.mm_per_unit
    floats, literals = _PerGrasp.floats, _PerGrasp.literals

    def matrix(m: np.ndarray) -> list:
        return [[floats(m[:, i, j]) for j in range(m.shape[2])] for i in range(m.shape[1])]

    def vector(v: np.ndarray) -> list:
        return [floats(v[:, j]) for j in range(v.shape[1])]

    poses = np.array([g.object_from_tcp for g in grasps])
    quats = quaternion_xyzw(poses[:, :3, :3])
    poses[:, :3, 3] *= scale
    flange, pre_grasp = _robot_poses(poses, r.gripper, scale)
    pixels = np.array([g.pixel for g in grasps], dtype=np.int64)
    overlaps = np.array([g.pad_overlaps for g in grasps], dtype=np.float64)
    scalar = {key: floats(_floats([getattr(g, key) for g in grasps])) for key in _GRASP_SCALARS}
    return {
        "rank": _PerGrasp.ints(np.array([g.rank for g in grasps])),
        "score": scalar.pop("score"),
        "view": _PerGrasp.strings([g.view for g in grasps]),
        "pixel": [_PerGrasp.ints(pixels[:, 0]), _PerGrasp.ints(pixels[:, 1])],
        "position": vector(poses[:, :3, 3]),
        "approach": vector(poses[:, :3, 2]),
        "quaternion_xyzw": vector(quats),
        "matrix": matrix(poses),
        "object_from_flange": matrix(flange),
        "pre_grasp": matrix(pre_grasp),
        **scalar,
        "symmetry_deg": clean(r.symmetry_deg),
        "pads": [
            {
                "overlap": floats(overlaps[:, p]),
                "on": literals([g.pads_on[p] for g in grasps]),
                "sealed": literals([g.sealed[p] for g in grasps]),
            }
            for p in range(overlaps.shape[1])
        ],
        "part_weight_n": clean(result.part_weight_n),
        "holds": literals([g.holds for g in grasps]),
        **{
            key: floats(_floats([getattr(g, key) for g in grasps]))
            for key in ("tolerance_mm", "tolerance_deg")
        },
    }


def _grasp_dicts(fields: dict, n: int) -> list[dict]:
    """The grasp entries as dicts (the reference for :func:`_grasp_lines`)."""

    def value(node, i: int):
        if isinstance(node, dict):
            return {k: value(v, i) for k, v in node.items()}
        if isinstance(node, list):
            return [value(v, i) for v in node]
        return node.values[i] if isinstance(node, _PerGrasp) else node

    with _gc.paused():
        return [value(fields, i) for i in range(n)]


def _grasp_lines(fields: dict, n: int) -> list[str]:
    """The grasp entries as JSON lines, as ``json.dumps`` writes their dicts."""
    if not n:
        return []
    slots: list[list] = []

    def template(node) -> str:
        if isinstance(node, dict):
            items = (f"{json.dumps(k)}: {template(v)}" for k, v in node.items())
            return "{" + ", ".join(items) + "}"
        if isinstance(node, list):
            return "[" + ", ".join(template(v) for v in node) + "]"
        if isinstance(node, _PerGrasp):
            slots.append(node.slot)
            return node.format
        return json.dumps(node).replace("%", "%%")

    line = template(fields)
    with _gc.paused():  # tuples of floats only: nothing for the collector to find
        return [line % values for values in zip(*slots, strict=True)]


def dumps(
    document: dict,
    *,
    one_per_line: tuple[str, ...] = ("grasps",),
    lines: Sequence[list[str]] | None = None,
) -> str:
    """JSON text: indented, except that each entry of a ``grasps`` list sits on one line.

    One grasp per line keeps files of thousands of grasps readable and diffable, and lets
    the C encoder do the bulk of the work (Python's indenting encoder is ~10x slower).
    *one_per_line* names the lists written that way (a picks document's ``free``).
    *lines*, if given, are those lists' entries already as JSON lines, in document order
    (the lists themselves are then empty).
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
    if lines is None:
        lines = [[json.dumps(g) for g in entries] for entries in lists]
    for i, entries in enumerate(lines):
        body = ",\n".join(entries)
        # json.dumps writes the placeholder's NUL as \u0000, which real text never contains
        text = text.replace(f'"\\u0000grasps{i}"', f"[\n{body}\n]" if entries else "[]", 1)
    return text + "\n"


def _placeholder(lists: list[list], grasps: list) -> str:
    lists.append(grasps)
    return f"\u0000grasps{len(lists) - 1}"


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
