"""``suctionnet``: the free grasps of a picks document as SuctionNet-1Billion's rows.

One row per free grasp, in pick order (the instances of ``order``, each one's ``free`` in
its order), an ``N x 7`` float32 array ``[score, nx, ny, nz, x, y, z]``: suctionnetAPI's
``Suction`` layout (score, direction, translation), as suctionnet-baseline writes it.

- ``direction`` is the unit normal out of the part: minus the approach (the TCP's z);
- ``x, y, z`` the TCP, world frame, metres (or millimetres);
- ``score`` is ``(N - i) / N`` for the i-th row: in (0, 1] and strictly decreasing along
  the pick order, since SuctionNet's evaluation sorts by it.

SuctionNet's own translations are in the camera's frame: a user with the camera's
``world_from_camera`` maps them by its inverse (docs/formats.md).  ``.npy`` is
``numpy.save``; ``.npz`` is ``numpy.savez`` positional (``arr_0``), as SuctionNet's
evaluation loads ``{split}/scene_XXXX/{camera}/suction/XXXX.npz``.
"""

from __future__ import annotations

import io

import numpy as np

from ..errors import InvalidInputError
from ..settings import UNITS_TO_MM

__all__ = ["suction_rows", "suctionnet_bytes"]


def suction_rows(document, *, gripper: str | None = None, units: str = "m") -> np.ndarray:
    """The ``N x 7`` float32 rows of *document*'s free grasps (a picks document read back),
    every gripper's or *gripper*'s only."""
    by_id = {inst.id: inst for inst in document.instances}
    if gripper is not None and not any(gripper in inst.grippers for inst in document.instances):
        names = sorted({n for inst in document.instances for n in inst.grippers})
        raise InvalidInputError(
            f"{document.path}: no free grasp of gripper {gripper!r}"
            + (f" (its free grasps are of {', '.join(names)})" if names else " (it has no free grasp)")
        )
    blocks = []
    for ident in document.order:
        inst = by_id[ident]
        keep = np.array([gripper is None or g == gripper for g in inst.grippers], bool)
        if len(keep) and keep.any():
            blocks.append(inst.world_from_tcp[keep])
    poses = np.concatenate(blocks) if blocks else np.zeros((0, 4, 4))
    scale = UNITS_TO_MM[document.units] / UNITS_TO_MM[units]
    n = len(poses)
    rows = np.empty((n, 7), np.float64)
    rows[:, 0] = (n - np.arange(n)) / max(n, 1)
    rows[:, 1:4] = -poses[:, :3, 2]
    rows[:, 4:7] = poses[:, :3, 3] * scale
    return rows.astype(np.float32)


def suctionnet_bytes(rows: np.ndarray, *, npz: bool) -> bytes:
    """The file: ``numpy.save`` of *rows*, or ``numpy.savez`` with *rows* as ``arr_0``."""
    buffer = io.BytesIO()
    if npz:
        np.savez(buffer, rows)
    else:
        np.save(buffer, rows, allow_pickle=False)
    return buffer.getvalue()
