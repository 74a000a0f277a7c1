"""Reading back the grasps document that ``o3dgrasp grasp --out`` wrote (docs/formats.md).

The exports start from the file, not from a run, so that a cell's grasps can be turned
into any robot format later without computing them again.  Everything a format needs is
checked here, once, with one-line errors naming the file, the gripper and the grasp: the
poses must be 4 x 4 rigid transforms, lengths are in the document's ``units``.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import _checks
from ..errors import InvalidInputError, SourceError
from ..settings import UNITS_TO_MM

__all__ = ["GraspsDocument", "GripperGrasps", "read_document"]

#: How far a stored rotation may be from orthonormal: the document rounds to 1e-9.
_ORTHONORMAL_TOLERANCE = 1e-6


@dataclass(frozen=True, slots=True)
class GripperGrasps:
    """One gripper's grasps as arrays, in rank order, lengths in the document's units.

    Attributes
    ----------
    name, kind, path : str
        The gripper entry's ``name``, ``kind`` and ``path``.
    ranks : (N,) int64
    scores : (N,) float64
        H_c at each grasp.
    holds : tuple of bool or None
    sealed : (N,) bool
        Every switched-on pad seals (a magnet: some pad is on).
    object_from_tcp : (N, 4, 4) float64
        The grasps' ``matrix``.
    object_from_flange, pre_grasp : (N, 4, 4) float64 or None
        None in a document written before o3dgrasp had them.
    flange_from_tcp : (4, 4) float64 or None
    approach_distance, retreat_distance : float or None
    """

    name: str
    kind: str
    path: str
    ranks: np.ndarray
    scores: np.ndarray
    holds: tuple[bool | None, ...]
    sealed: np.ndarray
    object_from_tcp: np.ndarray
    object_from_flange: np.ndarray | None
    pre_grasp: np.ndarray | None
    flange_from_tcp: np.ndarray | None
    approach_distance: float | None
    retreat_distance: float | None

    def __len__(self) -> int:
        return len(self.ranks)


@dataclass(frozen=True, slots=True)
class GraspsDocument:
    """The parts of a grasps document the exports use."""

    path: str
    units: str
    part_path: str
    weights_sum: float | None
    selected: str
    grippers: tuple[GripperGrasps, ...]

    @property
    def mm_per_unit(self) -> float:
        return UNITS_TO_MM[self.units]

    def gripper(self, name: str | None = None) -> GripperGrasps:
        """The gripper named *name*; the selected one (the best) without a name."""
        wanted = self.selected if name is None else name
        for g in self.grippers:
            if g.name == wanted:
                return g
        names = ", ".join(g.name for g in self.grippers)
        raise InvalidInputError(f"{self.path}: no gripper named {wanted!r} (it has {names})")


def read_document(path: str | os.PathLike[str]) -> GraspsDocument:
    """Read and check a grasps document (the JSON of ``o3dgrasp grasp --out``).

    Raises
    ------
    SourceError
        The file is missing or unreadable.
    InvalidInputError
        It is not JSON, not a grasps document, or holds a pose that is not a rigid
        transform (the message names the gripper and the grasp's rank).
    """
    p = Path(path)
    if not p.is_file():
        raise SourceError(f"{p}: no such file" if not p.exists() else f"{p}: not a file")
    try:
        doc = json.loads(p.read_bytes().decode("utf-8"))
    except UnicodeDecodeError:
        raise InvalidInputError(f"{p}: not a grasps JSON file (not UTF-8 text)") from None
    except json.JSONDecodeError as exc:
        raise InvalidInputError(f"{p}: not a valid JSON file ({exc})") from None
    except OSError as exc:
        raise SourceError(f"{p}: cannot read ({exc.strerror})") from None
    where = str(p)
    if not isinstance(doc, dict) or not {"units", "grippers", "selected_gripper"} <= set(doc):
        raise InvalidInputError(
            f"{p}: not a grasps document written by `o3dgrasp grasp --out` "
            "(it needs `units`, `selected_gripper` and `grippers`)"
        )
    units = _checks.choice("units", doc["units"], UNITS_TO_MM, where=where)
    if not isinstance(doc["grippers"], list) or not doc["grippers"]:
        raise InvalidInputError(f"{p}: `grippers` must be a non-empty list")
    grippers = tuple(_gripper(where, i, g) for i, g in enumerate(doc["grippers"], 1))
    selected = doc["selected_gripper"]
    if selected not in {g.name for g in grippers}:
        raise InvalidInputError(f"{p}: `selected_gripper` {selected!r} is not one of `grippers`")
    part = doc.get("part") if isinstance(doc.get("part"), dict) else {}
    return GraspsDocument(
        path=where,
        units=units,
        part_path=str(part.get("path", "")),
        weights_sum=_weights_sum(doc.get("settings")),
        selected=selected,
        grippers=grippers,
    )


def _weights_sum(settings: object) -> float | None:
    """The sum of the eq. 4 weights (the largest H_c possible), None if not given."""
    weights = settings.get("weights") if isinstance(settings, dict) else None
    if not isinstance(weights, dict):
        return None
    values = [v for v in weights.values() if isinstance(v, int | float) and math.isfinite(v)]
    total = float(sum(values))
    return total if values and total > 0 else None


def _gripper(where: str, index: int, entry: object) -> GripperGrasps:
    if not isinstance(entry, dict) or not isinstance(entry.get("name"), str):
        raise InvalidInputError(f"{where}: gripper #{index} has no `name`")
    name = entry["name"]
    what = f"gripper {name}"
    grasps = entry.get("grasps")
    if not isinstance(grasps, list) or not all(isinstance(g, dict) for g in grasps):
        raise InvalidInputError(f"{where}: {what}: `grasps` must be a list of grasps")
    for g in grasps:
        for key in ("rank", "score", "matrix"):
            if key not in g:
                raise InvalidInputError(f"{where}: {what}: a grasp has no `{key}`")
    ranks = np.array(
        [_checks.integer("rank", g["rank"], where=f"{where}: {what}") for g in grasps],
        dtype=np.int64,
    )
    scores = np.array(
        [
            _checks.number(f"grasp {r} score", g["score"], where=f"{where}: {what}")
            for r, g in zip(ranks, grasps, strict=True)
        ],
        dtype=np.float64,
    )
    holds = tuple(g.get("holds") for g in grasps)
    for r, h in zip(ranks, holds, strict=True):
        if h is not None and not isinstance(h, bool):
            raise InvalidInputError(
                f"{where}: {what}: grasp {r}: `holds` must be true, false or null"
            )
    tcp = _poses(where, what, "matrix", items=grasps, ranks=ranks)
    flange = _optional_poses(where, what, "object_from_flange", grasps=grasps, ranks=ranks)
    pre = _optional_poses(where, what, "pre_grasp", grasps=grasps, ranks=ranks)
    flange_from_tcp = None
    if "flange_from_tcp" in entry:
        flange_from_tcp = _poses(
            where, what, "flange_from_tcp", items=[entry], ranks=np.array([1])
        )[0]
    distances = {
        key: None
        if entry.get(key) is None
        else _checks.number(key, entry[key], low=0.0, where=f"{where}: {what}")
        for key in ("approach_distance", "retreat_distance")
    }
    return GripperGrasps(
        name=name,
        kind=str(entry.get("kind", "")),
        path=str(entry.get("path", "")),
        ranks=ranks,
        scores=scores,
        holds=holds,
        sealed=np.array([_sealed(g.get("pads")) for g in grasps], dtype=bool),
        object_from_tcp=tcp,
        object_from_flange=flange,
        pre_grasp=pre,
        flange_from_tcp=flange_from_tcp,
        **distances,
    )


def _sealed(pads: object) -> bool:
    """Every switched-on pad seals (``sealed`` null, a magnet: some pad is on)."""
    if not isinstance(pads, list):
        return False
    on = [p for p in pads if isinstance(p, dict) and p.get("on")]
    return bool(on) and all(p.get("sealed") is not False for p in on)


def _optional_poses(where, what, key, *, grasps, ranks) -> np.ndarray | None:
    has = [key in g for g in grasps]
    if not grasps:
        return np.zeros((0, 4, 4))
    if not any(has):
        return None
    if not all(has):
        r = ranks[has.index(False)]
        raise InvalidInputError(f"{where}: {what}: grasp {r} has no `{key}` (the others do)")
    return _poses(where, what, key, items=grasps, ranks=ranks)


def _poses(where: str, what: str, key: str, *, items: list, ranks: np.ndarray) -> np.ndarray:
    """The 4 x 4 rigid transforms items[i][key] as (N, 4, 4), checked all at once."""
    if not items:
        return np.zeros((0, 4, 4))
    try:
        poses = np.array([item[key] for item in items], dtype=np.float64)
    except (TypeError, ValueError):
        poses = None
    if poses is None or poses.shape != (len(items), 4, 4):
        bad = next(
            (i for i, item in enumerate(items) if np.shape(_as_array(item[key])) != (4, 4)), 0
        )
        raise InvalidInputError(
            f"{where}: {what}: {_grasp(key, ranks[bad])}`{key}` must be a 4 x 4 matrix "
            "(a list of 4 rows of 4 numbers)"
        )
    r = poses[:, :3, :3]
    error = np.abs(np.swapaxes(r, 1, 2) @ r - np.eye(3)).max(axis=(1, 2))
    bottom = np.abs(poses[:, 3] - (0.0, 0.0, 0.0, 1.0)).max(axis=1)
    bad = ~(
        np.isfinite(poses).all(axis=(1, 2)) & (error <= _ORTHONORMAL_TOLERANCE) & (bottom <= 1e-9)
    )
    bad |= np.linalg.det(np.where(np.isfinite(r), r, 0.0)) <= 0
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InvalidInputError(
            f"{where}: {what}: {_grasp(key, ranks[i])}`{key}` is not a rigid transform "
            "(finite, an orthonormal rotation with determinant +1, last row 0 0 0 1)"
        )
    return poses


def _grasp(key: str, rank) -> str:
    return "" if key == "flange_from_tcp" else f"grasp {int(rank)}: "


def _as_array(value: object):
    try:
        return np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        return None
