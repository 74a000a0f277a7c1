"""o3dgrasp: grasps for vacuum and magnetic grippers on flat workpieces, from CAD or scans.

The public API, for tooling scripts::

    from o3dgrasp import load_part, load_gripper, generate_grasps, Settings

    part = load_part("samples/parts/plate_holes.stl", units="mm")
    grippers = [load_gripper("samples/grippers/pad_small.toml"),
                load_gripper("samples/grippers/pad_large.toml")]
    result = generate_grasps(part, grippers, Settings(pixel_size_mm=1.0))
    best = result.selected                      # the gripper that fits best
    pose = best.grasps[0].object_from_tcp       # 4x4, object frame, mm

Names are imported lazily so that ``import o3dgrasp`` (and ``o3dgrasp --help``) stays
instant; Open3D and SciPy load only when geometry is processed.
"""

from __future__ import annotations

import importlib
import logging

__version__ = "0.1.0"

__all__ = [
    "Grasp",
    "GraspResult",
    "Gripper",
    "GripperResult",
    "InvalidInputError",
    "O3dGraspError",
    "Part",
    "Settings",
    "SourceError",
    "Weights",
    "__version__",
    "generate_grasps",
    "load_gripper",
    "load_part",
    "select_gripper",
]

_WHERE = {
    "load_part": "part",
    "Part": "part",
    "load_gripper": "gripper",
    "Gripper": "gripper",
    "generate_grasps": "pipeline",
    "select_gripper": "pipeline",
    "GraspResult": "pipeline",
    "GripperResult": "pipeline",
    "Grasp": "grasps",
    "Settings": "settings",
    "Weights": "settings",
    "O3dGraspError": "errors",
    "InvalidInputError": "errors",
    "SourceError": "errors",
}

logging.getLogger(__name__).addHandler(logging.NullHandler())


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
