"""The grasps document of a run (``o3dgrasp grasp --out``, docs/formats.md): its writer
and its one reader.

Positions and translations are converted from mm back to the part file's units; the
document says which (``"units"``).  :func:`document_bytes` writes it;
:func:`read_grasps_document` reads it back as :class:`GraspsDocument`, checked once, for
every command that starts from the file (``export``, ``pick``): the poses must be 4 x 4
rigid transforms, lengths are in the document's ``units``.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .. import _checks, _gc
from ..errors import InvalidInputError
from ..grasps import quaternion_xyzw
from ..settings import UNITS_TO_MM, describe
from .reading import document_units, read_json, rigid_transforms
from .writing import clean, dumps

if TYPE_CHECKING:
    from ..gripper import Gripper
    from ..results import GraspResult

__all__ = [
    "GraspsDocument",
    "GripperGrasps",
    "document_bytes",
    "read_grasps_document",
    "result_to_dict",
]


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
    from .. import __version__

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
                "kind": r.gripper.kind.name,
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




# ------------------------------------------------------------------------------- reading


@dataclass(frozen=True, slots=True)
class GripperGrasps:
    """One gripper's grasps as arrays, in rank order, lengths in the document's units.

    Attributes
    ----------
    name, kind, path : str
        The gripper entry's ``name``, ``kind`` and ``path`` (as written: relative paths
        are relative to where ``o3dgrasp grasp`` ran, or to the document).
    switchable : bool
    ranks : (N,) int64
    scores : (N,) float64
        H_c at each grasp.
    holds : tuple of bool or None
    pads_on : (N, P) bool
        Each pad's ``on`` (P: the pads of every grasp of this gripper).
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
    switchable: bool
    ranks: np.ndarray
    scores: np.ndarray
    holds: tuple[bool | None, ...]
    pads_on: np.ndarray
    sealed: np.ndarray
    object_from_tcp: np.ndarray
    object_from_flange: np.ndarray | None
    pre_grasp: np.ndarray | None
    flange_from_tcp: np.ndarray | None
    approach_distance: float | None
    retreat_distance: float | None

    def __len__(self) -> int:
        return len(self.ranks)

    def first(self, count: int) -> GripperGrasps:
        """The best *count* grasps (the first in rank order)."""
        import dataclasses

        cut = {
            f.name: getattr(self, f.name)[:count]
            for f in dataclasses.fields(self)
            if f.name in _PER_GRASP and getattr(self, f.name) is not None
        }
        return dataclasses.replace(self, **cut)


#: The fields of :class:`GripperGrasps` with one entry per grasp.
_PER_GRASP = (
    "ranks", "scores", "holds", "pads_on", "sealed", "object_from_tcp", "object_from_flange",
    "pre_grasp",
)  # fmt: skip


@dataclass(frozen=True, slots=True)
class GraspsDocument:
    """A grasps document read back and checked.

    ``part_path``, ``part_body``, ``part_bbox`` ((6,) min then max, in ``units``, or None)
    and ``part_triangles`` (or None) describe the part it was made for; ``pixel_size`` is
    the run's (None if not recorded); ``data`` is the whole document as parsed, which
    :meth:`to_bytes` writes back byte for byte.
    """

    path: str
    units: str
    part_path: str
    part_body: str | None
    part_bbox: np.ndarray | None
    part_triangles: int | None
    pixel_size: float | None
    weights_sum: float | None
    selected: str
    grippers: tuple[GripperGrasps, ...]
    data: dict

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

    def to_bytes(self) -> bytes:
        """The document as ``o3dgrasp grasp --out`` writes it (one grasp a line)."""
        return dumps(self.data).encode("utf-8")


def read_grasps_document(path: str | os.PathLike[str]) -> GraspsDocument:
    """Read and check a grasps document (the JSON of ``o3dgrasp grasp --out``).

    Raises
    ------
    SourceError
        The file is missing or unreadable.
    InvalidInputError
        It is not JSON, not a grasps document, or holds a value that is not what
        ``o3dgrasp grasp`` writes, e.g. a pose that is not a rigid transform (the message
        names the file, the gripper, the grasp's rank and the key).
    """
    where = str(path)
    doc = read_json(path, "grasps JSON")
    if not isinstance(doc, dict) or not {"units", "grippers", "selected_gripper"} <= set(doc):
        raise InvalidInputError(
            f"{where}: not a grasps document written by `o3dgrasp grasp --out` "
            "(it needs `units`, `selected_gripper` and `grippers`)"
        )
    units = document_units(doc, where=where)
    if not isinstance(doc["grippers"], list) or not doc["grippers"]:
        raise InvalidInputError(f"{where}: `grippers` must be a non-empty list")
    check_version(doc, where=where)
    grippers = tuple(_gripper(where, i, g) for i, g in enumerate(doc["grippers"], 1))
    names = [g.name for g in grippers]
    twice = next((n for n in names if names.count(n) > 1), None)
    if twice is not None:
        raise InvalidInputError(f"{where}: two grippers are named {twice!r}")
    selected = doc["selected_gripper"]
    if selected not in names:
        raise InvalidInputError(f"{where}: `selected_gripper` {selected!r} is not one of `grippers`")
    part = doc.get("part") if isinstance(doc.get("part"), dict) else {}
    settings = doc.get("settings") if isinstance(doc.get("settings"), dict) else {}
    pixel = settings.get("pixel_size")
    triangles = part.get("triangles")
    return GraspsDocument(
        path=where,
        units=units,
        part_path=str(part.get("path", "")),
        part_body=part.get("body") if isinstance(part.get("body"), str) else None,
        part_bbox=_bbox(part),
        part_triangles=triangles if isinstance(triangles, int) else None,
        pixel_size=float(pixel) if _is_number(pixel) and pixel > 0 else None,
        weights_sum=_weights_sum(settings),
        selected=selected,
        grippers=grippers,
        data=doc,
    )


def check_version(doc: dict, *, where: str) -> str:
    """The o3dgrasp version that wrote *doc*; refused when absent or of a later major version
    (whose layout this one cannot know)."""
    from .. import __version__

    version = doc.get("version")
    major = version.split(".")[0] if isinstance(version, str) else ""
    if not major.isdigit():
        raise InvalidInputError(
            f"{where}: the document has no `version` (o3dgrasp writes one): not a grasps "
            "document of `o3dgrasp grasp --out`"
        )
    if int(major) > int(__version__.split(".")[0]):
        raise InvalidInputError(
            f"{where}: written by o3dgrasp {version}, newer than this o3dgrasp {__version__}: "
            "update o3dgrasp to read it"
        )
    return version


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _bbox(part: dict) -> np.ndarray | None:
    """``bbox_min`` then ``bbox_max`` as (6,), None if absent or not six numbers."""
    try:
        box = np.array(list(part["bbox_min"]) + list(part["bbox_max"]), np.float64)
    except (KeyError, TypeError, ValueError):
        return None
    return box if box.shape == (6,) and np.isfinite(box).all() else None


def _weights_sum(settings: dict) -> float | None:
    """The sum of the eq. 4 weights (the largest H_c possible), None if not given."""
    weights = settings.get("weights")
    if not isinstance(weights, dict):
        return None
    values = [v for v in weights.values() if _is_number(v)]
    total = float(sum(values))
    return total if values and total > 0 else None


def _gripper(where: str, index: int, entry: object) -> GripperGrasps:
    if not isinstance(entry, dict) or not isinstance(entry.get("name"), str):
        raise InvalidInputError(f"{where}: gripper #{index} has no `name`")
    name = entry["name"]
    at = f"{where}: gripper {name}"
    grasps = entry.get("grasps")
    if not isinstance(grasps, list) or not all(isinstance(g, dict) for g in grasps):
        raise InvalidInputError(f"{at}: `grasps` must be a list of grasps")
    for g in grasps:
        for key in ("rank", "score", "matrix"):
            if key not in g:
                raise InvalidInputError(f"{at}: a grasp has no `{key}`")
    ranks = np.array([_checks.integer("rank", g["rank"], where=at) for g in grasps], np.int64)
    labels = [f"grasp {r}: " for r in ranks]
    scores = np.array(
        [_checks.number(f"{lb}score", g["score"], where=at) for lb, g in zip(labels, grasps, strict=True)],
        dtype=np.float64,
    )
    holds = tuple(g.get("holds") for g in grasps)
    for lb, h in zip(labels, holds, strict=True):
        if h is not None and not isinstance(h, bool):
            raise InvalidInputError(f"{at}: {lb}`holds` must be true, false or null")
    pads_on, sealed = _pads(at, grasps, labels)
    poses = {
        key: _optional_poses(at, key, grasps=grasps, labels=labels)
        for key in ("object_from_flange", "pre_grasp")
    }
    flange_from_tcp = None
    if "flange_from_tcp" in entry:
        flange = rigid_transforms([entry["flange_from_tcp"]], name="flange_from_tcp", where=at)
        flange_from_tcp = flange[0]
    distances = {
        key: None
        if entry.get(key) is None
        else _checks.number(key, entry[key], low=0.0, where=at)
        for key in ("approach_distance", "retreat_distance")
    }
    return GripperGrasps(
        name=name,
        kind=str(entry.get("kind", "")),
        path=str(entry.get("path", "")),
        switchable=entry.get("switchable") is True,
        ranks=ranks,
        scores=scores,
        holds=holds,
        pads_on=pads_on,
        sealed=sealed,
        object_from_tcp=rigid_transforms(
            [g["matrix"] for g in grasps], name="matrix", where=at, labels=labels
        ),
        **poses,
        flange_from_tcp=flange_from_tcp,
        **distances,
    )


def _pads(at: str, grasps: list[dict], labels: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Each grasp's pads' ``on`` (N, P) and whether every switched-on pad seals (N,)."""
    on, sealed = [], []
    for lb, g in zip(labels, grasps, strict=True):
        pads = g.get("pads")
        if not isinstance(pads, list) or not all(
            isinstance(p, dict) and isinstance(p.get("on"), bool) for p in pads
        ):
            raise InvalidInputError(
                f"{at}: {lb}`pads` must be a list of pads, each with `on` true or false"
            )
        on.append([p["on"] for p in pads])
        sealed.append(any(on[-1]) and all(p.get("sealed") is not False for p in pads if p["on"]))
    counts = sorted({len(x) for x in on})
    if len(counts) > 1:
        raise InvalidInputError(f"{at}: its grasps have {counts} pads; each must have the same")
    width = counts[0] if counts else 0
    return np.array(on, dtype=bool).reshape(len(on), width), np.array(sealed, dtype=bool)


def _optional_poses(at: str, key: str, *, grasps: list, labels: list[str]) -> np.ndarray | None:
    """The grasps' *key* poses, None if no grasp has them (an older document)."""
    has = [key in g for g in grasps]
    if not grasps:
        return np.zeros((0, 4, 4))
    if not any(has):
        return None
    if not all(has):
        raise InvalidInputError(f"{at}: {labels[has.index(False)]}has no `{key}` (the others do)")
    return rigid_transforms([g[key] for g in grasps], name=key, where=at, labels=labels)
