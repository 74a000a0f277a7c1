"""Model-free picking (``pick --model-free``): grasps on the bin's scan itself, no CAD.

1. **Regions and parts** (:mod:`.regions`): the scan's smooth regions with their area,
   centroid and mesh; regions joined at creases are one part (a bent sheet); whether a
   part is bounded (its border a seen step down or the bin, resting on something).
2. **Mass**: a bounded part is a sheet of the given thickness and density, ``area x
   thickness x density`` (times :data:`BENT_MASS_FACTOR` for a bent part, whose flanges
   may be partly out of sight), its centre of gravity its regions' area centroid.  An
   unbounded part (or no ``thickness``) has an unknown mass.
3. **Grasps per region**, as ``grasp`` makes them on a part: the region's mesh is
   projected along its normal onto the image grid of ``pixel_size_mm`` (one view, the
   one facing the sensor), H_og, H_ow, H_cog and H_s are computed per gripper footprint
   and angle step and fused (eq. 4), the best per cell kept, and the grasps ranked with
   their holding (:func:`o3dgrasp.pipeline.generate_grasps`).  Each grasp is then aimed
   along the plane fitted under its whole footprint (:func:`on_plane`), and its peel
   safety taken with the load farther from the pads by the centre of gravity's
   uncertainty (:func:`_cog_margin_mm`).
4. **Free** (:func:`o3dgrasp.picking.checks.check_picks`, the regions as its instances):
   tilt, covered (every pad's footprint on the region's seen surface: ``min_seen_fraction``
   1), collision (the gripper's swept column against the scan and the bin), holds.

World frame, mm.  The result (:class:`~o3dgrasp.results.picking.ModelFreeResult`) holds
the pick check, whose instances are the regions, the regions and their masses.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..results.picking import (
    BinGeometry,
    BinScene,
    InstanceGrasps,
    ModelFreeResult,
    PickSettings,
    SurfaceRegion,
)
from .regions import scan_regions

__all__ = ["ModelFreeSettings", "model_free_picks"]

#: Every pad must lie on seen material of its region.
SEEN_FRACTION = 1.0
#: The peel safety a holding grasp needs (the pipeline's default ``min_safety``).
PEEL_SAFETY = 2.0
#: How far the true centre of gravity may lie from the estimate: a flat sheet's, mm, and a
#: bent part's, as a share of its size.
FLAT_COG_MARGIN_MM = 2.0
BENT_COG_SHARE = 0.15
#: A bent part's flanges may be out of sight (one under the part, a wall seen edge-on): its
#: mass is taken as this many times its seen area's.
BENT_MASS_FACTOR = 2.0


@dataclass(frozen=True, slots=True)
class ModelFreeSettings:
    """What ``pick --model-free`` is told (lengths mm, density g/cm³).

    ``thickness_mm`` None: the mass of every region is unknown.  ``pixel_size_mm`` and
    ``grid_mm`` are ``grasp``'s; ``pick`` holds the pick check's settings.
    """

    pick: PickSettings
    thickness_mm: float | None = None
    density_g_cm3: float = 7.85
    pixel_size_mm: float = 1.0
    grid_mm: tuple[float, float] = (10.0, 10.0)
    step_mm: float = 0.8


def model_free_picks(
    scan_mm: np.ndarray,
    grippers: Sequence,
    *,
    bin_geometry: BinGeometry,
    settings: ModelFreeSettings,
    units: str = "mm",
    scan_path: str = "<memory>",
) -> ModelFreeResult:
    """Grasps on the scan's regions and which of them are free (see the module docstring)."""
    from .checks import check_picks

    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    ps = settings.pick
    found = scan_regions(
        scan_mm, bin_geometry=bin_geometry, up=ps.up, sensor_mm=ps.sensor_mm,
        step_mm=settings.step_mm, scan_pixel_mm=ps.scan_pixel_mm,
    )  # fmt: skip
    timings["regions"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    instances, masses, holding = [], [], []
    for region in found.regions:
        mass = _mass_kg(region, settings)
        # A region of unknown mass has no free grasp unless unknown holding is allowed.
        made = None
        if mass is not None or ps.allow_unknown_holds:
            margin = _cog_margin_mm(region, found.regions)
            made = _region_grasps(region, grippers, mass_kg=mass, settings=settings,
                                  cog_margin_mm=margin)  # fmt: skip
        inst, hold = made if made is not None else _no_grasps(region, grippers)
        instances.append(inst)
        holding.append(hold)
        masses.append(mass)
    timings["grasps"] = time.perf_counter() - t0
    scene = BinScene(scan_mm, tuple(instances), units, bin_geometry, scan_path, "<model-free>")
    check_settings = PickSettings(
        max_tilt_deg=ps.max_tilt_deg, up=ps.up, sensor_mm=ps.sensor_mm,
        surface_tolerance_mm=ps.surface_tolerance_mm, min_seen_fraction=SEEN_FRACTION,
        approach_distance_mm=ps.approach_distance_mm, allow_unknown_holds=ps.allow_unknown_holds,
        scan_pixel_mm=ps.scan_pixel_mm, bin_clearance_mm=ps.bin_clearance_mm,
    )  # fmt: skip
    t0 = time.perf_counter()
    pick = check_picks(scene, check_settings)
    timings["checks"] = time.perf_counter() - t0
    return ModelFreeResult(pick, found.regions, tuple(masses), tuple(holding), timings)


def _cog_margin_mm(region: SurfaceRegion, regions) -> float:
    """How far the part's true centre of gravity may lie from the one estimated, mm: a
    flat sheet's outline is seen whole (:data:`FLAT_COG_MARGIN_MM`); a bent part may have
    walls or flanges out of sight (a channel's far wall), :data:`BENT_COG_SHARE` of its
    size."""
    mates = [r for r in regions if r.part == region.part]
    if len(mates) < 2:
        return FLAT_COG_MARGIN_MM
    points = np.concatenate([r.vertices_mm @ r.world_from_region[:3, :3].T + r.world_from_region[:3, 3]
                             for r in mates])  # fmt: skip
    size = float(np.linalg.norm(np.ptp(points, axis=0)))
    return max(FLAT_COG_MARGIN_MM, BENT_COG_SHARE * size)


def _mass_kg(region: SurfaceRegion, settings: ModelFreeSettings) -> float | None:
    """The mass of a bounded region's part as a sheet: its regions' area x thickness x
    density, times :data:`BENT_MASS_FACTOR` for a bent part (None: unknown)."""
    if settings.thickness_mm is None or not region.bounded:
        return None
    volume_cm3 = region.part_area_mm2 * settings.thickness_mm / 1000.0
    if region.part_area_mm2 > region.area_mm2:  # a bent part: flanges may be out of sight
        volume_cm3 *= BENT_MASS_FACTOR
    return volume_cm3 * settings.density_g_cm3 / 1000.0


def _region_grasps(region: SurfaceRegion, grippers, *, mass_kg, settings: ModelFreeSettings,
                   cog_margin_mm: float):  # fmt: skip
    """The region's grasps (``grasp``'s pipeline on its mesh) as a pick-check instance, and
    their holding force, safety factor and peel safety."""
    from ..pipeline import generate_grasps
    from ..settings import Settings

    part = _region_part(region)
    # The centre of gravity is the part's (a bent sheet's regions together), in the
    # region's frame.
    frame = region.world_from_region
    cog = (region.part_cog_mm - frame[:3, 3]) @ frame[:3, :3]
    part = dataclasses.replace(part, center_of_gravity_mm=cog)
    run = Settings(
        pixel_size_mm=settings.pixel_size_mm, grid_mm=settings.grid_mm, view_axes="world",
        mass_kg=mass_kg, min_view_fraction=0.0,
    )  # fmt: skip
    quiet = logging.getLogger("o3dgrasp.holding")
    level = quiet.level
    quiet.setLevel(logging.ERROR)  # an open mesh's unknown mass is the region's, said by `bounded`
    try:
        result = generate_grasps(part, list(grippers), run)
    finally:
        quiet.setLevel(level)
    blocks = [(gi, g) for gi, g in enumerate(result.grippers) if g.grasps]
    if not blocks:
        return None
    used = tuple(g.gripper for _, g in blocks)
    width = max(g.pad_count for g in used)
    grasps = [(k, gr) for k, (_, g) in enumerate(blocks) for gr in g.grasps]
    on = np.zeros((len(grasps), width), bool)
    for row, (k, gr) in enumerate(grasps):
        pads = np.asarray(gr.pads_on, bool) if gr.pads_on else np.ones(used[k].pad_count, bool)
        on[row, : len(pads)] = pads | (not used[k].switchable)
    holds = np.array([-1 if gr.holds is None else int(gr.holds) for _, gr in grasps], np.int8)
    which = np.array([k for k, _ in grasps], np.int64)
    aimed = on_plane(np.stack([gr.object_from_tcp for _, gr in grasps]).astype(np.float64), which,
                     region.vertices_mm, [_reach_mm(g) for g in used])  # fmt: skip
    force = np.array([gr.holding_force_n for _, gr in grasps], np.float64)
    safety = np.array([math.nan if gr.safety_factor is None else gr.safety_factor for _, gr in grasps])
    peel = np.array([math.nan if gr.peel_safety is None else gr.peel_safety for _, gr in grasps])
    # The centre of gravity is known to within cog_margin_mm: the peel safety is taken with
    # the load that much farther from the pads.
    d = np.linalg.norm(aimed[:, :2, 3] - cog[:2], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        peel = np.where(d > 0, peel * d / (d + cog_margin_mm), peel)
    holds = np.where((holds == 1) & ~(peel >= PEEL_SAFETY), 0, holds).astype(np.int8)
    inst = InstanceGrasps(
        region.id,
        part,
        region.world_from_region,
        "",
        used,
        which,
        np.array([gr.rank for _, gr in grasps], np.int64),
        np.array([gr.score for _, gr in grasps], np.float64),
        aimed,
        on,
        holds,
    )
    return inst, (force, safety, peel)


def _region_part(region: SurfaceRegion):
    """The region's mesh as a one-sided scan part (its frame; seen from +z).  It is built
    from distinct pixels' points, two triangles per 2 x 2 block: no duplicate vertex and
    no degenerate triangle for :func:`o3dgrasp.part.make_part` to remove."""
    from ..part import Part, mesh_properties

    closed, volume, area, cog = mesh_properties(region.vertices_mm, region.triangles, closed=False)
    return Part(f"<{region.id}>", "mm", region.vertices_mm, region.triangles, closed, volume, area,
                cog, np.array([0.0, 0.0, 1.0]))  # fmt: skip


def _no_grasps(region: SurfaceRegion, grippers):
    """A region without grasps, as a pick-check instance."""
    part = _region_part(region)
    none = np.zeros(0)
    inst = InstanceGrasps(
        region.id, part, region.world_from_region, "", tuple(grippers),
        np.zeros(0, np.int64), np.zeros(0, np.int64), none, np.zeros((0, 4, 4)),
        np.zeros((0, max(g.pad_count for g in grippers)), bool), np.zeros(0, np.int8),
    )  # fmt: skip
    return inst, (none, none, none)


def _reach_mm(gripper) -> float:
    """The farthest pad point from the TCP, mm."""
    from .volumes import pad_outline_points

    return float(np.linalg.norm(pad_outline_points(gripper), axis=1).max())


def on_plane(object_from_tcp: np.ndarray, which: np.ndarray, vertices_mm: np.ndarray,
             reach_mm: list[float]) -> np.ndarray:  # fmt: skip
    """The grasps (region frame, z the approach) aimed along the plane fitted under their
    whole footprint: least squares ``z = a + b x + c y`` over the region's vertices within
    the gripper's reach (``reach_mm[which[i]]``) of the TCP; the approach is minus that
    plane's normal and the TCP moves onto the plane along the region's z; the gripper's x
    axis keeps its direction in the plane.  (A pad a few degrees off the surface lifts a
    cup array's outer cups, or a magnet's far end, out of compliance.)"""
    from scipy.spatial import cKDTree

    out = object_from_tcp.copy()
    v = vertices_mm
    tcp = out[:, :3, 3]
    radius = np.asarray(reach_mm, np.float64)[which]
    # The vertices under each footprint, flattened: indices and their grasp.
    near = cKDTree(v[:, :2]).query_ball_point(tcp[:, :2], radius, return_sorted=False)
    count = np.array([len(n) for n in near], np.int64)
    index = np.concatenate([np.asarray(n, np.int64) for n in near]) if count.sum() else np.zeros(0, np.int64)
    owner = np.repeat(np.arange(len(out)), count)
    x, y, z = v[index, 0], v[index, 1], v[index, 2]
    terms = np.stack([np.ones_like(x), x, y, x * x, x * y, y * y, z, x * z, y * z], axis=1)
    sums = np.zeros((len(out), 9))
    np.add.at(sums, owner, terms)
    one, sx, sy, sxx, sxy, syy, sz, sxz, syz = sums.T
    ata = np.stack([np.stack([one, sx, sy], 1), np.stack([sx, sxx, sxy], 1), np.stack([sy, sxy, syy], 1)], 1)
    atz = np.stack([sz, sxz, syz], axis=1)
    ok = count >= 3
    coef = np.zeros((len(out), 3))
    if ok.any():
        coef[ok] = np.linalg.solve(ata[ok] + 1e-9 * np.eye(3), atz[ok][:, :, None])[:, :, 0]
    normal = np.stack([-coef[:, 1], -coef[:, 2], np.ones(len(out))], axis=1)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    zz = -normal
    xx = out[:, :3, 0] - np.einsum("ij,ij->i", out[:, :3, 0], zz)[:, None] * zz
    xx /= np.linalg.norm(xx, axis=1, keepdims=True)
    frame = np.stack([xx, np.cross(zz, xx), zz], axis=2)
    height = coef[:, 0] + coef[:, 1] * tcp[:, 0] + coef[:, 2] * tcp[:, 1]
    out[:, :3, :3] = np.where(ok[:, None, None], frame, out[:, :3, :3])
    out[:, :3, 3] = np.where(ok[:, None], np.concatenate([tcp[:, :2], height[:, None]], axis=1), tcp)
    return out
