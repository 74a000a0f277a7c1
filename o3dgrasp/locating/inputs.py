"""What ``locate`` reads besides the scan: the parts to look for, checked against the scan.

A ``--part`` that ends in ``.json`` is a grasps JSON of ``o3dgrasp grasp``, read as ``pick``
reads it (:func:`o3dgrasp.picking.inputs.read_grasps`: its part file, which must still be
the one the grasps were made for); any other is a part file, read as ``grasp`` reads it.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import InvalidInputError

__all__ = ["check_scale", "load_parts"]


def load_parts(paths: list[str], units: str | None, *, grippers=None):
    """The parts to look for, the run's units, and each grasps JSON read back (by path).

    A ``.json`` is a grasps JSON, read as ``pick`` reads it (its part file, checked); any
    other file is a part file, read as ``grasp`` reads it.  The units are *units*, else
    the first part's (a grasps JSON's, a STEP file's declared unit, mm for a mesh).
    """
    from ..part import PartRequest, load_part
    from ..picking.inputs import read_grasps
    from ..results.locating import LocatePart

    out, grasps = [], {}
    for path in paths:
        if path.lower().endswith(".json"):
            g = read_grasps(path, grippers=grippers)
            grasps[path] = g
            out.append(LocatePart(Path(g.part.path).stem, g.part, g.part.path, path))
        else:
            part = load_part(PartRequest(path, units=units))
            out.append(LocatePart(Path(path).stem, part, path))
    return tuple(out), units or out[0].part.units, grasps


def check_scale(scan_path: str, scan_mm, parts) -> None:
    """A scan smaller than the largest part is in the wrong unit: one line that says so."""
    span = np.ptp(scan_mm, axis=0)
    largest = max(parts, key=lambda p: float(np.ptp(p.part.vertices_mm, axis=0).max()))
    size = float(np.ptp(largest.part.vertices_mm, axis=0).max())
    if float(span.max()) < size:
        spans = " × ".join(f"{x:.3g}" for x in span)
        raise InvalidInputError(
            f"{scan_path}: the scan spans {spans} mm, smaller than the part "
            f"{Path(largest.path).name} ({size:.3g} mm); give its units with --scan-units"
        )
