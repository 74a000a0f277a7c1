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

import logging
from typing import TYPE_CHECKING

from ._lazy import lazy_names

if TYPE_CHECKING:  # what IDEs and type checkers see; at run time the names load lazily
    from .errors import InvalidInputError, O3dGraspError, SourceError
    from .gripper import Gripper, load_gripper
    from .part import Part, load_bodies, load_part
    from .pipeline import generate_grasps
    from .results import Grasp, GraspResult, GripperResult
    from .selection import rank_grippers
    from .settings import Settings, Weights

__version__ = "0.2.0"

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
    "load_bodies",
    "load_gripper",
    "load_part",
    "rank_grippers",
]

_WHERE = {
    "load_part": "part",
    "load_bodies": "part",
    "Part": "part",
    "load_gripper": "gripper",
    "Gripper": "gripper",
    "generate_grasps": "pipeline",
    "rank_grippers": "selection",
    "GraspResult": "results",
    "GripperResult": "results",
    "Grasp": "results",
    "Settings": "settings",
    "Weights": "settings",
    "O3dGraspError": "errors",
    "InvalidInputError": "errors",
    "SourceError": "errors",
}

logging.getLogger(__name__).addHandler(logging.NullHandler())

__getattr__, __dir__ = lazy_names(globals(), _WHERE, __all__)
