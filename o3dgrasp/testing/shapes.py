"""Test geometry in one namespace: the mesh builders and the sample parts.

``from o3dgrasp.testing import shapes`` gives every builder of
:mod:`~o3dgrasp.testing.meshes` (outlines, extrusion, revolution, boxes, rigid transforms)
and of :mod:`~o3dgrasp.testing.parts` (the sample parts and their default dimensions), so
a test reads ``shapes.box(...)`` and ``shapes.plate_with_holes(...)`` alike.  Closedness
and volume of a mesh come from the core: :func:`o3dgrasp.part.is_closed` and
:func:`o3dgrasp.part.mesh_properties`.
"""

from __future__ import annotations

from .meshes import (
    Mesh,
    box,
    circle,
    extrude_polygon,
    extrude_profile,
    random_rigid_transform,
    rectangle,
    revolve_profile,
    stadium,
    transform_vertices,
)
from .parts import (
    DEFAULT_HEXAGON_HOLES,
    DEFAULT_PLATE_HOLES,
    DEFAULT_SLOTS,
    card_guide,
    hexagon_plate,
    l_bracket,
    narrow_strip,
    notched_plate,
    plate_with_holes,
    rect_plate_with_slots,
    ribbed_plate,
    u_channel,
    washer,
    z_bracket,
)

__all__ = [
    "DEFAULT_HEXAGON_HOLES",
    "DEFAULT_PLATE_HOLES",
    "DEFAULT_SLOTS",
    "Mesh",
    "box",
    "card_guide",
    "circle",
    "extrude_polygon",
    "extrude_profile",
    "hexagon_plate",
    "l_bracket",
    "narrow_strip",
    "notched_plate",
    "plate_with_holes",
    "random_rigid_transform",
    "rect_plate_with_slots",
    "rectangle",
    "revolve_profile",
    "ribbed_plate",
    "stadium",
    "transform_vertices",
    "u_channel",
    "washer",
    "z_bracket",
]
