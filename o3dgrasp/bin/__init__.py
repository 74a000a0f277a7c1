"""Picking from a filled bin: which grasps of the parts found in it are free right now.

A pose estimator finds parts in a bin; for each, ``o3dgrasp grasp`` has made grasps.  Given
the bin's scan (world frame), the detections (``POSES.json``) and optionally the bin,
:func:`check_picks` decides for every grasp whether the robot may take it now (tilt,
covered, collision, holds) and in which order to pick the parts::

    from o3dgrasp.bin import PickSettings, check_picks, load_scene

    scene = load_scene("samples/bin/scan.npy", "samples/bin/POSES.json",
                       bin="0,0,0,450,330,150")
    result = check_picks(scene, PickSettings(max_tilt_deg=45))
    for i in result.order:
        picks = result.instances[i]
        print(picks.id, len(picks.free), picks.rejected())

Modules: :mod:`.model` (settings, inputs and verdicts as frozen dataclasses),
:mod:`.inputs` (reading the files), :mod:`.sensor` (the scan as the sensor's range image
and first surface), :mod:`.volumes` (pad points and the gripper's swept volume),
:mod:`.checks` (the verdicts and the order).  This package writes nothing:
``o3dgrasp.document.picks_to_dict`` makes the JSON, ``o3dgrasp.recording.log_picks`` the
recording.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .checks import check_picks
    from .inputs import box_bin, load_scene, parse_bin
    from .model import (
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
    "BinGeometry",
    "BinScene",
    "InstanceGrasps",
    "InstancePicks",
    "PickResult",
    "PickSettings",
    "box_bin",
    "check_picks",
    "load_scene",
    "parse_bin",
]

_WHERE = {
    "check_picks": "checks",
    "box_bin": "inputs",
    "load_scene": "inputs",
    "parse_bin": "inputs",
    **{
        name: "model"
        for name in (
            "FREE",
            "REASONS",
            "BinGeometry",
            "BinScene",
            "InstanceGrasps",
            "InstancePicks",
            "PickResult",
            "PickSettings",
        )
    },
}


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
