"""``POSES.json``, the parts a pose estimator found in a bin (docs/formats.md): its reader
and its writer::

    {"units": "mm",
     "instances": [{"id": "a1", "grasps": "hex_plate.json",
                    "world_from_object": [[1, 0, 0, 120], [0, 1, 0, 80], [0, 0, 1, 2], [0, 0, 0, 1]]}]}

Each instance names the grasps JSON that ``o3dgrasp grasp`` wrote for its part, a path
relative to ``POSES.json``.  ``o3dgrasp locate`` adds ``part`` (the part file, relative
too; then ``grasps`` is there only when locate was given the grasps JSON), ``fitness``,
``rmse_mm``, ``visible_fraction`` and ``symmetric_to`` (the poses that put a symmetric
part onto itself).  The poses are rigid within
:data:`~o3dgrasp.document.reading.DETECTED_POSE_TOLERANCE` (estimators often compute in
float32); translations are in ``units``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import _checks
from ..errors import InvalidInputError, SourceError
from ..settings import UNITS_TO_MM
from .reading import DETECTED_POSE_TOLERANCE, document_units, read_json, rigid_transforms

__all__ = ["PoseEntry", "PosesDocument", "located_bytes", "poses_bytes", "read_poses"]

_POSES_KEYS = {"units", "instances"}
_REQUIRED_KEYS = {"id", "world_from_object"}
#: The keys ``o3dgrasp locate`` adds (read and checked, not used by ``pick``).
_LOCATE_KEYS = {"part", "fitness", "rmse_mm", "visible_fraction", "symmetric_to"}
_INSTANCE_KEYS = _REQUIRED_KEYS | {"grasps"} | _LOCATE_KEYS


@dataclass(frozen=True, slots=True)
class PoseEntry:
    """One detection of ``POSES.json``: its id, grasps JSON and pose (translation in mm);
    ``grasps_path`` is None for an entry of ``locate`` that names only its part file."""

    id: str
    grasps_path: Path | None
    world_from_object: np.ndarray
    part_path: Path | None = None


@dataclass(frozen=True, slots=True)
class PosesDocument:
    """``POSES.json`` read back: its units and entries; ``data`` as parsed (:meth:`to_bytes`)."""

    path: str
    units: str
    entries: tuple[PoseEntry, ...]
    data: dict

    def to_bytes(self) -> bytes:
        return poses_bytes(self.data["units"], self.data["instances"])


def read_poses(path: str | os.PathLike[str]) -> PosesDocument:
    """Read and check ``POSES.json`` (translations converted to mm in the entries)."""
    p = Path(path)
    doc = read_json(p, "poses file")
    if not isinstance(doc, dict):
        raise InvalidInputError(f"{p}: expected a JSON object with `units` and `instances`")
    _checks.known_keys(doc, _POSES_KEYS, where=str(p), what="the poses file")
    units = document_units(doc, where=str(p), what="the poses")
    instances = doc.get("instances")
    if not isinstance(instances, list):
        raise InvalidInputError(f"{p}: `instances` must be a list of detections")
    scale = UNITS_TO_MM[units]
    entries, seen = [], {}
    for i, item in enumerate(instances):
        where = f"{p}: instances[{i}]"
        if not isinstance(item, dict):
            raise InvalidInputError(
                f"{where}: expected an object with {', '.join(sorted(_INSTANCE_KEYS))}"
            )
        ident = item.get("id")
        if isinstance(ident, str) and ident:
            where += f" (id {ident!r})"
        _checks.known_keys(item, _INSTANCE_KEYS, where=where, what="a detection")
        missing = sorted(_REQUIRED_KEYS - set(item))
        if not missing and "grasps" not in item and "part" not in item:
            missing = ["grasps"]
        if missing:
            raise InvalidInputError(f"{where}: `{missing[0]}` is missing")
        if not isinstance(ident, str) or not ident.strip():
            raise InvalidInputError(f"{where}: `id` must be a non-empty string, got {ident!r}")
        if ident in seen:
            raise InvalidInputError(
                f"{where}: the id is used twice (also instances[{seen[ident]}])"
            )
        seen[ident] = i
        matrix = rigid_transforms(
            [item["world_from_object"]],
            name="world_from_object",
            where=where,
            tolerance=DETECTED_POSE_TOLERANCE,
        )[0]
        matrix[:3, 3] *= scale
        _check_locate_keys(item, where)
        grasps_path = part_path = None
        if "grasps" in item:
            grasps_path = _file(item["grasps"], p, where, key="grasps", what="a grasps JSON")
        if "part" in item:
            part_path = _file(item["part"], p, where, key="part", what="a part file")
        entries.append(PoseEntry(ident, grasps_path, matrix, part_path))
    return PosesDocument(str(p), units, tuple(entries), doc)


def _file(value, p: Path, where: str, *, key: str, what: str) -> Path:
    if not isinstance(value, str) or not value:
        raise InvalidInputError(f"{where}: `{key}` must be the path of {what}")
    path = Path(value) if os.path.isabs(value) else p.parent / value
    if not path.is_file():
        raise SourceError(f"{where}: the {key} file {path} does not exist")
    return path


def _check_locate_keys(item: dict, where: str) -> None:
    """The keys ``locate`` adds: numbers in range, and ``symmetric_to`` rigid 4 x 4s."""
    for key, high in (("fitness", 1.0), ("visible_fraction", 1.0), ("rmse_mm", np.inf)):
        if key in item:
            _checks.number(key, item[key], low=0.0, high=high, where=where)
    if "symmetric_to" in item:
        others = item["symmetric_to"]
        if not isinstance(others, list):
            raise InvalidInputError(f"{where}: `symmetric_to` must be a list of 4 x 4 poses")
        if others:
            rigid_transforms(others, name="symmetric_to", where=where,
                             tolerance=DETECTED_POSE_TOLERANCE)  # fmt: skip


def poses_bytes(units: str, instances: Sequence[dict]) -> bytes:
    """``POSES.json`` as o3dgrasp writes it: one detection a line.

    *instances* are JSON-ready dicts (``id``, ``grasps``, ``world_from_object``).
    """
    lines = ",\n".join("  " + json.dumps(i) for i in instances)
    return ('{"units": ' + json.dumps(units) + ',\n "instances": [\n' + lines + "\n ]}\n").encode()


def located_bytes(result, *, folder: str) -> bytes:
    """``POSES.json`` of a locate run (:class:`~o3dgrasp.results.locating.LocateResult`):
    paths relative to *folder* (where the file goes), translations in the run's units."""
    scale = 1.0 / UNITS_TO_MM[result.units]

    def rel(path: str) -> str:
        return Path(os.path.relpath(os.path.abspath(path), folder)).as_posix()

    def pose(m: np.ndarray) -> list:
        out = m.copy()
        out[:3, 3] *= scale
        return np.round(out, 6).tolist()

    instances = []
    for inst in result.instances:
        part = result.parts[inst.part_index]
        item = {"id": inst.id, "part": rel(part.path)}
        if part.grasps_path:
            item["grasps"] = rel(part.grasps_path)
        item["world_from_object"] = pose(inst.world_from_object)
        item["fitness"] = round(float(inst.fitness), 4)
        item["rmse_mm"] = round(float(inst.rmse_mm), 4)
        item["visible_fraction"] = round(float(inst.visible_fraction), 4)
        if len(inst.symmetric_to):
            item["symmetric_to"] = [pose(m) for m in inst.symmetric_to]
        instances.append(item)
    return poses_bytes(result.units, instances)
