"""Results out: the JSON document, and atomic file writes.

Positions and translations are converted from mm back to the part file's units; the
document says which (``"units"``).  Floats are rounded to 1e-9 (of the unit they are in),
so that last-bit noise can never change the bytes of a file.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import SourceError
from .grasps import quaternion_xyzw

if TYPE_CHECKING:
    from .pipeline import GraspResult

__all__ = ["check_writable", "result_to_dict", "write_atomic", "write_json"]


def _clean(value):
    """JSON-ready copy: numpy to Python, floats rounded to 1e-9, -0.0 to 0.0, NaN to None."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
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
)


def _rounded(array: np.ndarray) -> list:
    """Vectorised :func:`_clean` of a float array: rounded, NaN as None, nested lists."""
    a = np.round(np.asarray(array, dtype=np.float64), 9) + 0.0
    if np.isfinite(a).all():
        return a.tolist()
    return _clean(a.tolist())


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
        columns = {
            "position": poses[:, :3, 3],
            "approach": poses[:, :3, 2],
            "quaternion_xyzw": quats,
            "matrix": poses,
            **{key: np.array([getattr(g, key) for g in grasps]) for key in _GRASP_SCALARS},
        }
        columns = {key: _rounded(value) for key, value in columns.items()}
        pad_overlaps = _rounded(np.array([g.pad_overlaps for g in grasps]))
        weight = _clean(result.part_weight_n)
        symmetry = _clean(r.symmetry_deg)
        return [
            {
                "rank": g.rank,
                "score": columns["score"][i],
                "view": g.view,
                "pixel": list(g.pixel),
                **{key: columns[key][i] for key in columns if key != "score"},
                "symmetry_deg": symmetry,
                "pads": [
                    {"overlap": o, "on": on}
                    for o, on in zip(pad_overlaps[i], g.pads_on, strict=True)
                ],
                "part_weight_n": weight,
                "holds": g.holds,
            }
            for i, g in enumerate(grasps)
        ]

    doc = {
        "version": __version__,
        "units": part.units,
        "part": {
            "path": part.path,
            "center_of_gravity": part.center_of_gravity_mm * scale,
            "bbox_min": lo * scale,
            "bbox_max": hi * scale,
            "closed": part.closed,
            "triangles": len(part.triangles),
            "mass_kg": result.part_mass_kg,
            "weight_n": result.part_weight_n,
        },
        "settings": {
            "length_unit": "mm",
            "pixel_size": settings.pixel_size_mm,
            "grid": list(settings.grid_mm),
            "pick_tolerance": settings.pick_tolerance,
            "weights": settings.weights.as_dict(),
            "views": settings.views,
            "min_view_fraction": settings.min_view_fraction,
            "cog": settings.cog,
            "smoothness": settings.smoothness,
            "max_grasps": settings.max_grasps,
            "angle_step_deg": settings.angle_step_deg,
            "density_g_cm3": settings.density_g_cm3,
            "mass_kg": settings.mass_kg,
            "accel_m_s2": settings.accel_m_s2,
            "min_safety": settings.min_safety,
        },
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
                **({"note": r.note} if r.note else {}),
                "grasps": [],  # filled below, already JSON-ready
            }
            for r in result.grippers
        ],
    }
    doc = _clean(doc)
    for entry, r in zip(doc["grippers"], result.grippers, strict=True):
        entry["grasps"] = grasp_list(r)
    return doc


def check_writable(path: str | os.PathLike[str]) -> Path:
    """Fail early (before any work) if *path* cannot be written."""
    p = Path(path)
    parent = p.parent if str(p.parent) else Path(".")
    if p.is_dir():
        raise SourceError(f"{p}: is a directory, not an output file")
    if not parent.is_dir():
        raise SourceError(f"{p}: the directory {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise SourceError(f"{p}: the directory {parent} is not writable")
    return p


def write_atomic(path: str | os.PathLike[str], data: bytes) -> None:
    """Write *data* to a temporary file beside *path*, then rename it over *path*."""
    p = check_writable(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        # mkstemp creates the file private (0600); give it the mode a plain open() would
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def dumps(document: dict) -> str:
    """JSON text: indented, except that each entry of a ``grasps`` list sits on one line.

    One grasp per line keeps files of thousands of grasps readable and diffable, and lets
    the C encoder do the bulk of the work (Python's indenting encoder is ~10x slower).
    """
    lists: list[list] = []

    def mark(value):
        if isinstance(value, dict):
            return {
                k: (_placeholder(lists, v) if k == "grasps" else mark(v)) for k, v in value.items()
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


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_json(path: str | os.PathLike[str], document: dict) -> None:
    """Write a JSON document (see :func:`dumps`) atomically."""
    write_atomic(path, dumps(document).encode("utf-8"))
