"""Picking from a filled bin: which grasps of the parts found in it are free right now.

A pose estimator finds parts in a bin; for each, ``o3dgrasp grasp`` has made grasps.  Given
the bin's scan (world frame), the detections (``POSES.json``) and optionally the bin,
:func:`check_picks` decides for every grasp whether the robot may take it now (tilt,
covered, collision, holds) and in which order to pick the parts::

    from o3dgrasp.picking import PickSettings, check_picks, load_scene

    scene = load_scene("samples/bin/scan.npy", "samples/bin/POSES.json",
                       bin="0,0,0,450,330,150")
    result = check_picks(scene, PickSettings(max_tilt_deg=45))
    for i in result.order:
        picks = result.instances[i]
        print(picks.id, len(picks.free), picks.rejected())

The settings, inputs and verdicts are frozen dataclasses in
:mod:`o3dgrasp.results.picking` (re-exported here), beside the grasp
result types the outputs read.  The modules: :mod:`.inputs` (reading the files),
:mod:`.sensor` (the scan as the sensor's range image and first surface), :mod:`.volumes` (pad points and the gripper's swept volume),
:mod:`.checks` (the verdicts and the order).  This package writes nothing:
``o3dgrasp.document.picks_to_dict`` makes the JSON, ``o3dgrasp.recording.log_picks`` the
recording.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_names

# The settings, inputs and verdicts: plain dataclasses, light to import.
from ..results.picking import (
    FREE,
    REASONS,
    BinGeometry,
    BinScene,
    InstanceGrasps,
    InstancePicks,
    PickResult,
    PickSettings,
)

if TYPE_CHECKING:
    from .checks import check_picks
    from .inputs import box_bin, load_scene, parse_bin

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

_WHERE = {"check_picks": "checks", "box_bin": "inputs", "load_scene": "inputs", "parse_bin": "inputs"}

__getattr__, __dir__ = lazy_names(globals(), _WHERE, __all__)
