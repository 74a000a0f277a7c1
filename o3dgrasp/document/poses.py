"""``POSES.json``, the parts a pose estimator found in a bin (docs/formats.md): its reader
and its writer::

    {"units": "mm",
     "instances": [{"id": "a1", "grasps": "hex_plate.json",
                    "world_from_object": [[1, 0, 0, 120], [0, 1, 0, 80], [0, 0, 1, 2], [0, 0, 0, 1]]}]}

Each instance names the grasps JSON that ``o3dgrasp grasp`` wrote for its part, a path
relative to ``POSES.json``.  The poses are rigid within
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

__all__ = ["PoseEntry", "PosesDocument", "poses_bytes", "read_poses"]

_POSES_KEYS = {"units", "instances"}
_INSTANCE_KEYS = {"id", "grasps", "world_from_object"}


@dataclass(frozen=True, slots=True)
class PoseEntry:
    """One detection of ``POSES.json``: its id, grasps JSON and pose (translation in mm)."""

    id: str
    grasps_path: Path
    world_from_object: np.ndarray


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
        missing = sorted(_INSTANCE_KEYS - set(item))
        if missing:
            raise InvalidInputError(f"{where}: `{missing[0]}` is missing")
        if not isinstance(ident, str) or not ident.strip():
            raise InvalidInputError(f"{where}: `id` must be a non-empty string, got {ident!r}")
        if ident in seen:
            raise InvalidInputError(
                f"{where}: the id is used twice (also instances[{seen[ident]}])"
            )
        seen[ident] = i
        grasps = item["grasps"]
        if not isinstance(grasps, str) or not grasps:
            raise InvalidInputError(f"{where}: `grasps` must be the path of a grasps JSON")
        matrix = rigid_transforms(
            [item["world_from_object"]],
            name="world_from_object",
            where=where,
            tolerance=DETECTED_POSE_TOLERANCE,
        )[0]
        matrix[:3, 3] *= scale
        grasps_path = Path(grasps) if os.path.isabs(grasps) else p.parent / grasps
        if not grasps_path.is_file():
            raise SourceError(f"{where}: the grasps file {grasps_path} does not exist")
        entries.append(PoseEntry(ident, grasps_path, matrix))
    return PosesDocument(str(p), units, tuple(entries), doc)


def poses_bytes(units: str, instances: Sequence[dict]) -> bytes:
    """``POSES.json`` as o3dgrasp writes it: one detection a line.

    *instances* are JSON-ready dicts (``id``, ``grasps``, ``world_from_object``).
    """
    lines = ",\n".join("  " + json.dumps(i) for i in instances)
    return ('{"units": ' + json.dumps(units) + ',\n "instances": [\n' + lines + "\n ]}\n").encode()
