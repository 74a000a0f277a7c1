"""Gripper files: a TOML file (or its parsed dict) -> a checked :class:`Gripper`.

Every key is checked with a one-line message naming the file, the key and the value; the
keys of a kind (``vacuum_kpa``, ``holding_n_per_cm2``, ...) are read by the kind
(:mod:`.kinds`), the ``[[body]]`` tables by :mod:`.body`.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

import numpy as np

from .. import _checks
from ..errors import InvalidInputError, SourceError
from .body import body_elements
from .kinds import KINDS, Kind, check_kind_keys, kind_named
from .pads import DEFAULT_APPROACH_DISTANCE_MM, DEFAULT_RETREAT_DISTANCE_MM, Gripper, Pad

__all__ = ["flange_from_tool_length", "gripper_from_dict", "load_gripper"]

#: The keys every gripper file may give; each kind adds its own (:data:`~.kinds.KINDS`).
_COMMON_KEYS = {
    "name",
    "kind",
    "compliance",
    "pads",
    "mesh",
    "contact_tolerance",
    "mesh_units",
    "switchable",
    "pad_min_overlap",
    "angle_step",
    # where the robot holds the gripper, and its straight moves in and out (_robot_keys)
    "flange_from_tcp",
    "tool_length",
    "approach_distance",
    "retreat_distance",
    "body",  # [[body]]: what stands above the contact surface (body.py)
}
_PAD_KEYS = {
    "circle": {"shape", "diameter", "x", "y"},
    "rect": {"shape", "width", "height", "x", "y", "angle"},
}


def gripper_from_dict(data: dict, *, path: str = "<memory>", name: str = "gripper") -> Gripper:
    """Build a :class:`Gripper` from the parsed contents of a gripper TOML file.

    Raises
    ------
    InvalidInputError
        Unknown keys or shapes, missing or non-positive sizes, pads and mesh both or
        neither given.
    """
    keys = _COMMON_KEYS.union(*(k.keys for k in KINDS.values()))
    _checks.known_keys(data, keys, where=path, what="the gripper")
    gname = data.get("name", name)
    if not isinstance(gname, str) or not gname.strip():
        raise InvalidInputError(f"{path}: `name` must be a non-empty string, got {gname!r}")
    kind = kind_named(data.get("kind", "vacuum"), where=path)
    compliance = _checks.length("compliance", data.get("compliance", 1.0), where=path)
    common = {"path": path, **_holding_keys(path, kind, data), **_robot_keys(path, data)}
    common.update(body_elements(data, path=path))
    has_pads, has_mesh = "pads" in data, "mesh" in data
    if has_pads == has_mesh:
        raise InvalidInputError(
            f"{path}: give either [[pads]] or `mesh`, not {'both' if has_pads else 'neither'}"
        )
    if has_pads:
        for key in ("contact_tolerance", "mesh_units"):
            if key in data:
                raise InvalidInputError(f"{path}: `{key}` only applies to a mesh gripper")
        pads = data["pads"]
        if not isinstance(pads, list) or not pads or not all(isinstance(p, dict) for p in pads):
            raise InvalidInputError(f"{path}: `pads` must be a non-empty list of [[pads]] tables")
        gripper = Gripper(
            gname,
            kind,
            compliance,
            tuple(_pad(path, i, p) for i, p in enumerate(pads, 1)),
            **common,
        )
        _check_disjoint(gripper)
        gripper.kind.check(gripper, data)
        return gripper
    tolerance = _checks.positive(
        "contact_tolerance", data.get("contact_tolerance", 0.5), where=path
    )
    mesh_path = data["mesh"]
    if not isinstance(mesh_path, str):
        raise InvalidInputError(f"{path}: `mesh` must be a file path, got {mesh_path!r}")
    units = data.get("mesh_units", "mm")
    full = Path(path).parent / mesh_path if path != "<memory>" else Path(mesh_path)
    tris = _contact_triangles(full, tolerance, units)
    return Gripper(
        gname, kind, compliance, contact_triangles_mm=tris, mesh_path=str(full), **common
    )


def _holding_keys(path: str, kind: Kind, data: dict) -> dict:
    """The keys of orientation, pad switching and holding force (the kind's own), checked."""
    out: dict = {}
    switchable = data.get("switchable", False)
    if not isinstance(switchable, bool):
        raise InvalidInputError(f"{path}: `switchable` must be true or false, got {switchable!r}")
    out["switchable"] = switchable
    fraction = _checks.positive("pad_min_overlap", data.get("pad_min_overlap", 0.9), where=path)
    if fraction > 1:
        raise InvalidInputError(f"{path}: `pad_min_overlap` must be in (0, 1], got {fraction!r}")
    out["pad_min_overlap"] = fraction
    if "angle_step" in data:  # at most 720 angles: the footprints of each are rasterised
        out["angle_step_deg"] = _checks.number(
            "angle_step", data["angle_step"], low=0.5, high=360.0, where=path
        )
    check_kind_keys(kind, data, path=path)
    out.update(kind.read(data, path=path))
    return out


def _robot_keys(path: str, data: dict) -> dict:
    """``flange_from_tcp`` (or ``tool_length``), ``approach_distance``, ``retreat_distance``."""
    out: dict = {}
    if "flange_from_tcp" in data and "tool_length" in data:
        raise InvalidInputError(
            f"{path}: give `flange_from_tcp` or `tool_length`, not both (a tool length L "
            "is flange_from_tcp = translation(0, 0, L))"
        )
    if "tool_length" in data:
        length = _checks.length("tool_length", data["tool_length"], low_open=False, where=path)
        out["flange_from_tcp"] = flange_from_tool_length(length)
    elif "flange_from_tcp" in data:
        out["flange_from_tcp"] = _checks.rigid_transform(
            "flange_from_tcp", data["flange_from_tcp"], where=path
        )
    for key, default in (
        ("approach_distance", DEFAULT_APPROACH_DISTANCE_MM),
        ("retreat_distance", DEFAULT_RETREAT_DISTANCE_MM),
    ):
        out[f"{key}_mm"] = _checks.length(key, data.get(key, default), low_open=False, where=path)
    return out


def flange_from_tool_length(length_mm: float) -> np.ndarray:
    """``flange_from_tcp`` of a straight tool: the TCP *length_mm* ahead of the flange along z."""
    t = np.eye(4)
    t[2, 3] = length_mm
    return t


def _check_disjoint(gripper: Gripper) -> None:
    """Pads must not overlap: the per-pad areas and the holding force add them up."""
    if len(gripper.pads) < 2:
        return
    masks = gripper.pad_footprints(gripper.radius_mm / 100)
    shared = masks.sum(axis=0) > 1
    if shared.any():
        i, j = np.flatnonzero(masks[:, shared].any(axis=1))[:2]
        raise InvalidInputError(f"{gripper.path}: pads #{i + 1} and #{j + 1} overlap")


def _pad(source: str, index: int, table: dict) -> Pad:
    where = f"[[pads]] #{index}"
    shape = table.get("shape")
    if shape not in _PAD_KEYS:
        raise InvalidInputError(
            f"{source}: {where}: unknown pad shape {shape!r} (expected one of {', '.join(_PAD_KEYS)})"
        )
    _checks.known_keys(table, _PAD_KEYS[shape], where=source, what=where)
    x = _checks.coordinate(f"{where} x", table.get("x", 0.0), where=source)
    y = _checks.coordinate(f"{where} y", table.get("y", 0.0), where=source)
    if shape == "circle":
        if "diameter" not in table:
            raise InvalidInputError(f"{source}: {where}: a circle pad needs `diameter`")
        return Pad(
            "circle",
            x,
            y,
            diameter_mm=_checks.length(f"{where} diameter", table["diameter"], where=source),
        )
    for key in ("width", "height"):
        if key not in table:
            raise InvalidInputError(f"{source}: {where}: a rect pad needs `width` and `height`")
    return Pad(
        "rect",
        x,
        y,
        width_mm=_checks.length(f"{where} width", table["width"], where=source),
        height_mm=_checks.length(f"{where} height", table["height"], where=source),
        angle_deg=_checks.number(f"{where} angle", table.get("angle", 0.0), where=source),
    )


def _contact_triangles(mesh_path: Path, tolerance_mm: float, units: str) -> np.ndarray:
    from ..part import make_part
    from ..sources.mesh import read_mesh

    vertices, triangles = read_mesh(mesh_path)
    part = make_part(vertices, triangles, path=str(mesh_path), units=units)
    v, t = part.vertices_mm, part.triangles
    _checks.within_reach(v, where=str(mesh_path), what=f"the gripper mesh (mesh_units = {units})")
    tip = v[:, 2].max()  # the extreme along the approach axis touches the part first
    near = (tip - v[t, 2] <= tolerance_mm).all(axis=1)
    tris = v[t[near]][:, :, :2]
    e1, e2 = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    tris = tris[area > 1e-9]
    if len(tris) == 0:
        raise InvalidInputError(
            f"{mesh_path}: no faces with a contact area within contact_tolerance={tolerance_mm} mm "
            "of the mesh's extreme point along +z (the approach axis)"
        )
    return tris


def load_gripper(path: str | os.PathLike[str]) -> Gripper:
    """Load a gripper TOML file.

    Examples
    --------
    A 20 mm round pad::

        name = "pad20"
        kind = "vacuum"        # or "magnetic"
        compliance = 1.0       # mm the contact surface can conform
        [[pads]]
        shape = "circle"       # "circle" (diameter) or "rect" (width, height[, angle])
        diameter = 20.0
        x = 0.0
        y = 0.0
    """
    p = Path(path)
    if not p.is_file():
        raise SourceError(f"{p}: no such gripper file")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise InvalidInputError(f"{p}: not a valid TOML file ({exc})") from None
    except OSError as exc:
        raise SourceError(f"{p}: cannot read ({exc.strerror})") from None
    return gripper_from_dict(data, path=str(p), name=p.stem)
