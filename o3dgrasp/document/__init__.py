"""o3dgrasp's JSON documents, one module per kind, each with its writer and its reader.

- :mod:`.grasps`: the grasps document of a run (``o3dgrasp grasp --out``):
  :func:`document_bytes` / :func:`result_to_dict` write it, :func:`read_grasps_document`
  reads it back for ``export`` and ``pick``.
- :mod:`.picks`: the picks document of a bin check (``o3dgrasp pick --out``).
- :mod:`.poses`: ``POSES.json``, the poses of the parts found in a bin.
- :mod:`.writing` and :mod:`.reading`: what the writers and the readers share (the text
  layout, rounding; the file and JSON checks, units, rigid transforms).

Every document written and read back gives the same bytes again (``to_bytes``).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_names

if TYPE_CHECKING:
    from .grasps import (
        GraspsDocument,
        GripperGrasps,
        document_bytes,
        read_grasps_document,
        result_to_dict,
    )
    from .picks import PickedInstance, PicksDocument, picks_bytes, picks_to_dict, read_picks
    from .poses import PoseEntry, PosesDocument, poses_bytes, read_poses
    from .writing import clean, dumps

__all__ = [
    "GraspsDocument",
    "GripperGrasps",
    "PickedInstance",
    "PicksDocument",
    "PoseEntry",
    "PosesDocument",
    "clean",
    "document_bytes",
    "dumps",
    "picks_bytes",
    "picks_to_dict",
    "poses_bytes",
    "read_grasps_document",
    "read_picks",
    "read_poses",
    "result_to_dict",
]

_WHERE = {
    **dict.fromkeys(
        ("GraspsDocument", "GripperGrasps", "document_bytes", "read_grasps_document",
         "result_to_dict"),
        "grasps",
    ),
    **dict.fromkeys(
        ("PickedInstance", "PicksDocument", "picks_bytes", "picks_to_dict", "read_picks"), "picks"
    ),
    **dict.fromkeys(("PoseEntry", "PosesDocument", "poses_bytes", "read_poses"), "poses"),
    **dict.fromkeys(("clean", "dumps"), "writing"),
}  # fmt: skip

__getattr__, __dir__ = lazy_names(globals(), _WHERE, __all__)
