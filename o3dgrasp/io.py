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

    def grasp_list(grasps) -> list[dict]:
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
        return [
            {
                "rank": g.rank,
                "score": columns["score"][i],
                "view": g.view,
                "pixel": list(g.pixel),
                **{key: columns[key][i] for key in columns if key != "score"},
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
        },
        "settings": {
            "length_unit": "mm",
            "pixel_size": settings.pixel_size_mm,
            "grid": list(settings.grid_mm),
            "weights": settings.weights.as_dict(),
            "views": settings.views,
            "min_view_fraction": settings.min_view_fraction,
            "cog": settings.cog,
            "smoothness": settings.smoothness,
            "max_grasps": settings.max_grasps,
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
                **({"note": r.note} if r.note else {}),
                "grasps": [],  # filled below, already JSON-ready
            }
            for r in result.grippers
        ],
    }
    doc = _clean(doc)
    for entry, r in zip(doc["grippers"], result.grippers, strict=True):
        entry["grasps"] = grasp_list(r.grasps)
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
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_json(path: str | os.PathLike[str], document: dict) -> None:
    """Write a JSON document atomically (sorted as given, indented, final newline)."""
    write_atomic(path, (json.dumps(document, indent=1) + "\n").encode("utf-8"))
