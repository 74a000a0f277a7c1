"""generate_grasps: the method's steps in order, and nothing else.

part -> :mod:`~o3dgrasp.projection` (3.1) -> :mod:`~o3dgrasp.fusion` (3.2-3.5, using
:mod:`~o3dgrasp.heatmaps`) -> :mod:`~o3dgrasp.grasps` (4.2, with
:mod:`~o3dgrasp.holding`) -> :mod:`~o3dgrasp.selection` (4.1) -> a
:class:`~o3dgrasp.results.GraspResult`.  Every array stays on its view's image grid and
every length is in mm, in the object frame of the part file.  Outputs (JSON, PNG, Rerun)
read the result; the pipeline knows none of them.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence

from .fusion import angle_maps, check_plane_fit, fuse, view_pixels_that_fit, view_spectra
from .grasps import cell_picks, ranked_grasps
from .gripper import AnglePlan, Gripper, angle_plan
from .holding import Load, part_load
from .part import Part
from .projection import View, project_part
from .results import GraspResult, GripperResult, ViewHeatmaps
from .selection import rank_grippers, selection_score
from .settings import Settings

__all__ = ["generate_grasps"]


def generate_grasps(
    part: Part,
    grippers: Gripper | Sequence[Gripper],
    settings: Settings | None = None,
    *,
    views: Sequence[View] | None = None,
) -> GraspResult:
    """Generate and rank grasps of one or more grippers on *part*.

    Parameters
    ----------
    part : Part
        From :func:`o3dgrasp.load_part`.
    grippers : Gripper or sequence of Gripper
        From :func:`o3dgrasp.load_gripper`.
    settings : Settings, optional
    views : sequence of View, optional
        Projections from :func:`o3dgrasp.projection.project_part` with the same pixel
        size, to reuse them across calls.

    Returns
    -------
    GraspResult
        ``grippers`` best first (:func:`o3dgrasp.selection.rank_grippers`);
        ``timings_s`` holds the seconds of each step.

    Examples
    --------
    >>> from o3dgrasp import load_part, load_gripper, generate_grasps
    >>> part = load_part("samples/parts/plate_holes.stl")  # doctest: +SKIP
    >>> result = generate_grasps(part, [load_gripper("samples/grippers/pad_small.toml")])  # doctest: +SKIP
    >>> result.selected.grasps[0].object_from_tcp  # doctest: +SKIP

    To record every step for the Rerun viewer, log the result:
    ``o3dgrasp.recording.log_result(result, recording_stream)``.
    """
    settings = settings or Settings()
    grippers = [grippers] if isinstance(grippers, Gripper) else list(grippers)
    if not grippers:
        raise ValueError("generate_grasps needs at least one gripper")
    load = part_load(part, settings)
    for g in grippers:  # a gripper too large for the run fails before its rasters are made
        check_plane_fit(g, settings)
    plans = [
        angle_plan(g, pixel_size_mm=settings.pixel_size_mm, angle_step_deg=settings.angle_step_deg)
        for g in grippers
    ]
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if views is None:
        views = project_part(
            part,
            pixel_size_mm=settings.pixel_size_mm,
            view_axes=settings.view_axes,
            min_view_fraction=settings.min_view_fraction,
            max_view_pixels=view_pixels_that_fit(plans),
        )
    elif any(v.pixel_size_mm != settings.pixel_size_mm for v in views):
        raise ValueError("the given views were projected at another pixel size")
    views = tuple(views)
    t1 = time.perf_counter()
    timings["raycast"] = t1 - t0

    kept = [v for v in views if v.kept]
    # The part's spectra are computed once per view and reused: each footprint then costs
    # one kernel transform, one product and one inverse transform per map.
    spectra = [view_spectra(v, grippers, settings) for v in kept]
    heat = []
    for i, (gripper, plan) in enumerate(zip(grippers, plans, strict=True)):
        maps = [
            angle_maps(part, v, s, gripper=gripper, plan=plan, settings=settings)
            for v, s in zip(kept, spectra, strict=True)
        ]
        if i == len(grippers) - 1:
            spectra.clear()  # not needed for the last fusion: its memory is free for it
        score = selection_score(maps, settings.weights)
        heat.append((fuse(kept, maps, plan=plan, weights=settings.weights), score))
    t2 = time.perf_counter()
    timings["heatmaps"] = t2 - t1

    results = [
        _gripper_result(kept, fused, gripper=g, plan=plan, score=score, load=load,
                        settings=settings)
        for g, plan, (fused, score) in zip(grippers, plans, heat, strict=True)
    ]
    timings["grasps"] = time.perf_counter() - t2
    return GraspResult(
        part, settings, views, rank_grippers(results), timings, load.mass_kg, load.weight_n
    )


def _gripper_result(
    views: list[View],
    maps: tuple[ViewHeatmaps, ...],
    *,
    gripper: Gripper,
    plan: AnglePlan,
    score: float,
    load: Load,
    settings: Settings,
) -> GripperResult:
    cells = cell_picks(views, maps, settings)
    grasps = ranked_grasps(
        views, maps, cells, gripper=gripper, plan=plan, load=load, settings=settings
    )
    return GripperResult(
        gripper=gripper,
        footprint=plan.footprints[0],
        selection_score=score,
        heatmaps=maps,
        grasps=grasps,
        cells=cells,
        angles_deg=plan.angles_deg,
        symmetry_deg=plan.symmetry_deg,
        note=_note(gripper, maps, grasps),
    )


def _note(gripper: Gripper, maps: tuple[ViewHeatmaps, ...], grasps: tuple) -> str:
    """Why a gripper's result is empty or poor, in words (empty when it is fine)."""
    if not maps:
        return "no view of the part was kept"
    if not grasps:
        return f"{gripper.name} fits nowhere on this part: every anchor on the part collides"
    notes = []
    best = max(float(m.H_og[m.candidates].max()) for m in maps if m.candidates.any())
    if best < 1.0:
        # rounded down, so that a shortfall never reads as 100 %
        percent = f"{math.floor(best * 1000) / 10:g}%"
        notes.append(
            f"{gripper.name} never fits fully: at best {percent} of its contact area is on the part"
        )
    if all(g.holds is False for g in grasps):  # None: unknown (no mass), nothing to say
        notes.append("no grasp reaches the required safety factor")
    return "; ".join(notes)
