"""The result types every output reads: plain frozen dataclasses, filled by the steps.

- :mod:`.grasping`: a grasp run (``generate_grasps``): the heatmaps of each view, the grid
  picks, the grasps and each gripper's result, in the part file's object frame, mm.
- :mod:`.picking`: a pick check on a filled bin (``o3dgrasp.picking.check_picks``): its
  settings, its inputs and its verdicts, in the world frame, mm.

Outputs (``document``, ``figures``, ``recording``) import these types from here, never
from the applications that fill them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_names

if TYPE_CHECKING:
    from .grasping import (
        TERMS,
        CellPicks,
        GoodAnchors,
        Grasp,
        GraspResult,
        GripperResult,
        Normalised,
        ViewHeatmaps,
        heatmap_name,
    )
    from .picking import (
        FREE,
        REASONS,
        BinGeometry,
        BinScene,
        InstanceGrasps,
        InstancePicks,
        PickResult,
        PickSettings,
    )

__all__ = [
    "FREE",
    "REASONS",
    "TERMS",
    "BinGeometry",
    "BinScene",
    "CellPicks",
    "GoodAnchors",
    "Grasp",
    "GraspResult",
    "GripperResult",
    "InstanceGrasps",
    "InstancePicks",
    "Normalised",
    "PickResult",
    "PickSettings",
    "ViewHeatmaps",
    "heatmap_name",
]

_WHERE = {
    **dict.fromkeys(
        (
            "TERMS",
            "CellPicks",
            "GoodAnchors",
            "Grasp",
            "GraspResult",
            "GripperResult",
            "Normalised",
            "ViewHeatmaps",
            "heatmap_name",
        ),
        "grasping",
    ),
    **dict.fromkeys(
        (
            "FREE",
            "REASONS",
            "BinGeometry",
            "BinScene",
            "InstanceGrasps",
            "InstancePicks",
            "PickResult",
            "PickSettings",
        ),
        "picking",
    ),
}

__getattr__, __dir__ = lazy_names(globals(), _WHERE, __all__)
