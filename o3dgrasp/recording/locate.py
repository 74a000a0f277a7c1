"""Logging a locate run: the scan coloured by instance, the posed parts, the bin.

:func:`log_located` logs a :class:`~o3dgrasp.results.locating.LocateResult` as static
data, in the world frame and the run's units: ``world/scan`` (each point in its
instance's colour; grey: explained by none; dark: the bin), ``world/instances/<id>``
(the posed mesh, labelled with its fitness) and ``world/unexplained/<k>`` (the centre of
each region no located part explains), and ``world/bin``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from ._names import entity_path
from .pick import MAX_SCAN_POINTS, _mesh

if TYPE_CHECKING:
    import rerun as rr

    from ..results.locating import LocateResult

__all__ = ["log_located"]

_UNEXPLAINED = (150, 150, 150)
_BIN = (70, 70, 80)


def instance_colours(count: int) -> np.ndarray:
    """*count* distinct, saturated colours (golden-angle hues), RGB uint8."""
    import colorsys

    hues = (np.arange(count) * 0.618033988749895) % 1.0
    return np.array(
        [[round(255 * c) for c in colorsys.hsv_to_rgb(h, 0.75, 0.95)] for h in hues], np.uint8
    ).reshape(-1, 3)


def log_located(
    result: LocateResult, recording: rr.RecordingStream, *, root: str = "/", bin_geometry=None
) -> None:
    """Log a locate run into a Rerun recording stream (static data)."""
    import rerun as rr

    from ..settings import UNITS_TO_MM

    scale = 1.0 / UNITS_TO_MM[result.units]

    def p(*parts: str) -> str:
        return entity_path(root, *parts)

    def log(path: str, *archetypes) -> None:
        recording.log(path, *archetypes, static=True)

    log(p("world"), rr.ViewCoordinates.RIGHT_HAND_Z_UP)
    colours = instance_colours(len(result.instances))
    step = max(1, -(-len(result.scan_mm) // MAX_SCAN_POINTS))
    labels = result.labels[::step]
    scan_colours = np.tile(np.array(_UNEXPLAINED, np.uint8), (len(labels), 1))
    scan_colours[labels == -2] = _BIN
    mine = labels >= 0
    scan_colours[mine] = colours[labels[mine]]
    log(p("world", "scan"), rr.Points3D(result.scan_mm[::step] * scale, colors=scan_colours,
                                        radii=rr.Radius.ui_points(1.5)))  # fmt: skip
    if bin_geometry is not None:
        if bin_geometry.box_mm is not None:
            lo, hi = (np.asarray(b) * scale for b in bin_geometry.box_mm)
            log(p("world", "bin"), rr.Boxes3D(centers=[(lo + hi) / 2], half_sizes=[(hi - lo) / 2],
                                              colors=[(200, 200, 200)]))  # fmt: skip
        else:
            log(p("world", "bin"), _mesh(rr, bin_geometry.vertices_mm * scale,
                                         bin_geometry.triangles, colour=(90, 90, 90)))  # fmt: skip
    for k, inst in enumerate(result.instances):
        part = result.parts[inst.part_index].part
        m = inst.world_from_object
        vertices = (part.vertices_mm @ m[:3, :3].T + m[:3, 3]) * scale
        key = rr.escape_entity_path_part(inst.id)
        log(p("world", "instances", key), _mesh(rr, vertices, part.triangles,
                                                colour=tuple(int(c) for c in colours[k])))  # fmt: skip
        log(p("world", "instances", key, "label"), rr.Points3D(
            [m[:3, 3] * scale], labels=[f"{inst.id}: fitness {inst.fitness:.2f}"],
            radii=rr.Radius.ui_points(4.0), colors=[colours[k]]))  # fmt: skip
    for k, region in enumerate(result.unexplained):
        log(p("world", "unexplained", str(k)), rr.Points3D(
            [region.centre_mm * scale], labels=[f"unexplained {region.area_mm2:.0f} mm²"],
            radii=rr.Radius.ui_points(6.0), colors=[_UNEXPLAINED]))  # fmt: skip
