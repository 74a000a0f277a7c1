"""Grippers (paper 3.1): their files, kinds, contact footprints, angle plans and bodies.

- :mod:`.pads`: :class:`Pad` and :class:`Gripper`, the contact surface rasterised as
  footprints b_g, its rotational symmetry;
- :mod:`.kinds`: how pads hold (vacuum, magnetic, a registered kind), :data:`KINDS`;
- :mod:`.plan`: :func:`angle_plan`, the orientations to evaluate and the rasters at each;
- :mod:`.files`: :func:`load_gripper` and :func:`gripper_from_dict` (the TOML keys);
- :mod:`.body`: the ``[[body]]`` elements above the contact surface.
"""

from __future__ import annotations

from .body import BodyElement
from .files import flange_from_tool_length, gripper_from_dict, load_gripper
from .kinds import KINDS, Kind, register_kind
from .pads import DEFAULT_APPROACH_DISTANCE_MM, DEFAULT_RETREAT_DISTANCE_MM, Gripper, Pad
from .plan import DEFAULT_ANGLE_STEP_DEG, MIN_PAD_PIXELS, AnglePlan, angle_plan

__all__ = [
    "DEFAULT_ANGLE_STEP_DEG",
    "DEFAULT_APPROACH_DISTANCE_MM",
    "DEFAULT_RETREAT_DISTANCE_MM",
    "KINDS",
    "MIN_PAD_PIXELS",
    "AnglePlan",
    "BodyElement",
    "Gripper",
    "Kind",
    "Pad",
    "angle_plan",
    "flange_from_tool_length",
    "gripper_from_dict",
    "load_gripper",
    "register_kind",
]
