"""Names a recording's modules share: steps, entity names, paths and colours.

The entity tree they spell is documented in docs/recording.md and is part of the interface;
a view's part of a path is :func:`o3dgrasp.projection.view_slug` of its name.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..results import TERMS, heatmap_name
from ..settings import DEFAULT_VIEWER_URL  # noqa: F401 - the recording's own name for it

if TYPE_CHECKING:
    from ..results import GripperResult

#: The ``step`` timeline: index = step value, in pipeline order.
STEPS = ("inputs", "projection", "heatmaps", "fusion", "cells", "spacing", "grasps", "selection")
STEP = {name: i for i, name in enumerate(STEPS)}

#: The raw heatmaps (paper 3.2-3.4): entity names, which are also ViewHeatmaps attributes.
RAW_HEATMAPS = ("H_o", "H_og", "H_ow", "H_cog", "roughness_mm", "H_s")
#: The normalised heatmaps (eq. 4) under ``normalised/``: entity name -> term of eq. 4.
NORMALISED_HEATMAPS = {heatmap_name(term): term for term in TERMS}

#: Colours (RGB) shared with tools/recording_picture.py.
COLOURS = {
    "part": (175, 180, 190),
    "cog": (230, 40, 40),
    "view_kept": (70, 200, 90),
    "view_discarded": (150, 150, 150),
    "axis_x": (230, 50, 50),
    "axis_y": (50, 190, 50),
    "axis_z": (60, 110, 240),
    "approach": (255, 150, 0),
    "footprint": (0, 180, 255),
    "grid": (255, 255, 255, 90),
    "best": (200, 200, 200),
    "dropped": (255, 50, 50),
    "kept": (40, 230, 40),
    "grasp": (0, 230, 255),
    "grasp_low": (80, 80, 220),
    "grasp_high": (255, 215, 0),
}


def entity_path(root: str, *parts: str) -> str:
    """The entity path of *parts* under *root*: ``("/", "world", "part")`` -> ``"/world/part"``."""
    base = "/" + root.strip("/") if root.strip("/") else ""
    return base + "/" + "/".join(parts) if parts else base or "/"


def gripper_keys(rr, results: tuple[GripperResult, ...]) -> list[str]:
    """One entity-path name per gripper: its name, escaped, made unique."""
    keys: list[str] = []
    for r in results:
        key = rr.escape_entity_path_part(r.gripper.name)
        base, n = key, 2
        while key in keys:
            key, n = f"{base}_{n}", n + 1
        keys.append(key)
    return keys
