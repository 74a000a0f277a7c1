"""The picks document of a bin check (``o3dgrasp pick --out``, docs/formats.md): its
writer and its reader.

Lengths are in the units of ``POSES.json``; per instance its free grasps in pick order
and its rejections per reason; ``order`` the instances to pick, best first.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .. import _checks
from ..errors import InvalidInputError
from ..results.picking import REASONS
from ..settings import UNITS_TO_MM
from .reading import document_units, read_json, rigid_transforms
from .writing import dumps, rounded

if TYPE_CHECKING:
    from ..results import PickResult
    from ..results.picking import ModelFreeResult

__all__ = ["PickedInstance", "PicksDocument", "picks_bytes", "picks_to_dict", "read_picks"]

#: The keys of a free grasp, in the order they are written.
_FREE_KEYS = ("grasp_rank", "gripper", "world_from_tcp", "pre_grasp", "tilt_deg", "score")


def picks_to_dict(result: PickResult) -> dict:
    """The picks document of a bin check (``o3dgrasp pick --out``, docs/formats.md).

    Lengths in the units of ``POSES.json``; per instance its free grasps in order and its
    rejections per reason; ``order`` the instances to pick, best first.
    """
    scene = result.scene
    scale = 1.0 / UNITS_TO_MM[scene.units]
    instances = []
    for inst, picks in zip(scene.instances, result.instances, strict=True):
        k = picks.free
        grasp, pre = picks.world_from_tcp[k].copy(), picks.pre_grasp[k].copy()
        grasp[:, :3, 3] *= scale
        pre[:, :3, 3] *= scale
        grasp, pre = rounded(grasp), rounded(pre)
        tilt, score = rounded(picks.tilt_deg[k]), rounded(inst.score[k])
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
        reason = {"reason": "outside_bin"} if picks.outside_bin else {}
        instances.append({"id": inst.id, "free": free, **reason, "rejected": picks.rejected()})
    return {
        "units": scene.units,
        "order": [scene.instances[i].id for i in result.order],
        "instances": instances,
    }


def picks_bytes(result: PickResult | ModelFreeResult) -> bytes:
    """The picks document as the bytes ``o3dgrasp pick --out`` writes (one free grasp a line);
    of ``pick --model-free`` too."""
    doc = picks_to_dict(result) if hasattr(result, "scene") else model_free_to_dict(result)
    return dumps(doc, one_per_line=("free",)).encode("utf-8")


#: Why a region of ``pick --model-free`` has no grasps at all.
MASS_UNKNOWN = "mass_unknown"


def model_free_to_dict(result: ModelFreeResult) -> dict:
    """The picks document of ``pick --model-free`` (docs/formats.md): ``pick``'s, the regions
    as its instances with their ``area_mm2``, ``centroid``, ``mass_kg`` and ``bounded``, and
    each free grasp's ``holding_force_n``, ``safety_factor`` and ``peel_safety`` (null:
    unknown)."""
    doc = picks_to_dict(result.pick)
    scale = 1.0 / UNITS_TO_MM[result.pick.scene.units]
    out = []
    for item, region, mass, (force, safety, peel), picks in zip(
        doc["instances"], result.regions, result.mass_kg, result.holding,
        result.pick.instances, strict=True,
    ):  # fmt: skip
        k = picks.free
        for g, f, s_, p_ in zip(item["free"], rounded(force[k]), rounded(safety[k]),
                                rounded(peel[k]), strict=True):  # fmt: skip
            g["holding_force_n"] = f
            g["safety_factor"] = s_
            g["peel_safety"] = p_
        head = {
            "id": item["id"],
            "area_mm2": rounded(region.area_mm2),
            "centroid": rounded(region.centroid_mm * scale),
            "part": region.part,
            "center_of_gravity": rounded(region.part_cog_mm * scale),
            "mass_kg": None if mass is None else rounded(mass),
            "bounded": region.bounded,
        }
        reason = {} if picks.verdict.size or mass is not None else {"reason": MASS_UNKNOWN}
        out.append({**head, "free": item["free"], **reason, "rejected": item["rejected"]})
    doc["instances"] = out
    return doc


@dataclass(frozen=True, slots=True)
class PickedInstance:
    """One instance of a picks document: its free grasps (F of them) in pick order.

    ``grippers`` and ``grasp_ranks`` (F,) name each free grasp's gripper and rank in its
    grasps document; ``world_from_tcp`` and ``pre_grasp`` (F, 4, 4) in the document's
    units; ``tilt_deg`` and ``score`` (F,); ``rejected`` the grasps rejected per reason.
    """

    id: str
    grippers: tuple[str, ...]
    grasp_ranks: np.ndarray
    world_from_tcp: np.ndarray
    pre_grasp: np.ndarray
    tilt_deg: np.ndarray
    score: np.ndarray
    rejected: dict[str, int]


@dataclass(frozen=True, slots=True)
class PicksDocument:
    """A picks document read back and checked; ``data`` is it as parsed (:meth:`to_bytes`)."""

    path: str
    units: str
    order: tuple[str, ...]
    instances: tuple[PickedInstance, ...]
    data: dict

    def to_bytes(self) -> bytes:
        """The document as ``o3dgrasp pick --out`` writes it (one free grasp a line)."""
        return dumps(self.data, one_per_line=("free",)).encode("utf-8")


def read_picks(path: str | os.PathLike[str]) -> PicksDocument:
    """Read and check a picks document (the JSON of ``o3dgrasp pick --out``)."""
    where = str(path)
    doc = read_json(path, "picks JSON")
    if not isinstance(doc, dict) or not {"units", "order", "instances"} <= set(doc):
        raise InvalidInputError(
            f"{where}: not a picks document written by `o3dgrasp pick --out` "
            "(it needs `units`, `order` and `instances`)"
        )
    units = document_units(doc, where=where)
    if not isinstance(doc["instances"], list):
        raise InvalidInputError(f"{where}: `instances` must be a list")
    instances = tuple(_instance(where, i, item) for i, item in enumerate(doc["instances"]))
    ids = [inst.id for inst in instances]
    twice = next((n for n in ids if ids.count(n) > 1), None)
    if twice is not None:
        raise InvalidInputError(f"{where}: the instance id {twice!r} is used twice")
    order = doc["order"]
    if not isinstance(order, list) or not all(isinstance(n, str) for n in order):
        raise InvalidInputError(f"{where}: `order` must be a list of instance ids")
    unknown = [n for n in order if n not in ids]
    if unknown:
        raise InvalidInputError(f"{where}: `order` names {unknown[0]!r}, which is no instance")
    return PicksDocument(where, units, tuple(order), instances, doc)


def _instance(where: str, index: int, item: object) -> PickedInstance:
    at = f"{where}: instances[{index}]"
    if not isinstance(item, dict) or not isinstance(item.get("id"), str) or not item["id"]:
        raise InvalidInputError(f"{at}: expected an object with a non-empty `id`")
    at += f" (id {item['id']!r})"
    free, rejected = item.get("free"), item.get("rejected")
    if item.get("reason", "outside_bin") not in ("outside_bin", MASS_UNKNOWN):
        raise InvalidInputError(
            f"{at}: `reason` must be \"outside_bin\" or \"{MASS_UNKNOWN}\", got {item['reason']!r}"
        )
    if not isinstance(free, list) or not all(
        isinstance(g, dict) and set(_FREE_KEYS) <= set(g) for g in free
    ):
        raise InvalidInputError(
            f"{at}: `free` must be a list of grasps with {', '.join(_FREE_KEYS)}"
        )
    if not isinstance(rejected, dict) or set(rejected) - set(REASONS):
        raise InvalidInputError(
            f"{at}: `rejected` must count the grasps per reason ({', '.join(REASONS)})"
        )
    labels = [f"free[{n}]: " for n in range(len(free))]
    names = tuple(g["gripper"] for g in free)
    if not all(isinstance(n, str) and n for n in names):
        raise InvalidInputError(f"{at}: every free grasp must name its `gripper`")

    def column(key: str, check=_checks.number) -> list:
        return [check(f"{lb}{key}", g[key], where=at) for lb, g in zip(labels, free, strict=True)]

    return PickedInstance(
        id=item["id"],
        grippers=names,
        grasp_ranks=np.array(column("grasp_rank", _checks.integer), dtype=np.int64),
        world_from_tcp=rigid_transforms(
            [g["world_from_tcp"] for g in free], name="world_from_tcp", where=at, labels=labels
        ),
        pre_grasp=rigid_transforms(
            [g["pre_grasp"] for g in free], name="pre_grasp", where=at, labels=labels
        ),
        tilt_deg=np.array(column("tilt_deg"), dtype=np.float64),
        score=np.array(column("score"), dtype=np.float64),
        rejected={
            r: _checks.integer(f"rejected.{r}", rejected[r], low=0, where=at)
            for r in REASONS
            if r in rejected
        },
    )
