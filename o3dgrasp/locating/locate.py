"""Find every instance of the given parts in a bin's scan (see docs/locating.md).

The regions of the scan (:mod:`.scene`) are taken largest first.  For each, every face of
every part that could be that region (no smaller than it, wide enough) gives its best
distinct poses (:mod:`.search`); each pose is checked against the scan (:mod:`.verify`)
and the best one is accepted when

- its fitness is at least ``--min-fitness`` and it hides almost nothing the sensor sees
  behind it;
- it is unique: no other pose of a part, that is not the same placement (a symmetric
  pose puts the same surface in the same place), scores nearly as well.  A part mostly
  covered, whose visible patch fits in many places, is not reported.

The pixels an accepted instance explains are taken out; what is left of a region larger
than the smallest region is looked at again (two parts side by side in one plane).
Regions that no instance explains are reported as such.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time

import numpy as np

from ..results.locating import (
    LocatedInstance,
    LocatePart,
    LocateResult,
    LocateSettings,
    ScanRegion,
)
from ..results.picking import BinGeometry
from .model import PartModel, build_model, hull_extents
from .scene import (
    MAX_PLANE_RMS_MM,
    MIN_REGION_MM2,
    Region,
    ScanScene,
    fit_plane,
    plane_area,
    read_scene,
)
from .search import (
    COARSE_MM,
    align_edges,
    face_hypotheses,
    plane_axes,
    refine,
    refine_surface,
    region_frame,
)
from .symmetry import polished
from .verify import (
    MAX_CONTINUED,
    MAX_THROUGH,
    MIN_FIXED_MM,
    check_outline,
    check_pose,
    explained_pixels,
)

__all__ = ["locate_parts"]

_log = logging.getLogger(__name__)

#: A second pose of a region that scores this share of the best makes it ambiguous.
AMBIGUOUS_SHARE = 0.9
#: ... unless it would hide more than this much more of what the sensor sees behind it
#: (a bracket's standing flange on the wrong side shows only its edge, over the floor), mm².
RIVAL_THROUGH_MM2 = 60.0
#: Two poses whose posed surfaces are within this of each other are the same placement, mm.
SAME_PLACEMENT_MM = 2.0
#: Poses of one region within this of each other are one placement, told apart by the fine
#: alignment's fit (the pixels cannot), mm; and poses scoring at least this share of the best.
NEAR_PLACEMENT_MM = 6.0
CLOSE_SCORE = 0.97
#: The 3-D refinement is kept when it confirms this much more of the part than before.
SURFACE_GAIN = 1.02
#: Below this visible fraction a part counts as mostly covered, and its outline fit must
#: be within this (one standard deviation at the face's rim, mm).
MOSTLY_COVERED = 0.5
COVERED_SIGMA_MM = 0.3
#: A region already explained to this share is not looked at again.
EXPLAINED_SHARE = 0.5
#: Candidates of a part whose best coarse correlation is below this share of the region's
#: best are dropped, and any candidate below the second share.
COARSE_SHARE = 0.6
CANDIDATE_SHARE = 0.3
#: Samples used to rank poses (every k-th, so that about this many remain).
RANKING_SAMPLES = 2500
#: How many distinct placements of a region are aligned finely and checked in full.
REFINED = 3
#: ... among those ranked at least this share of the best (a pose ranked far below the best
#: one neither wins nor rivals it once both are aligned).
REFINED_SHARE = 0.6
#: A region smaller than this share of a face is not matched to it (too little shows to
#: fix a pose; such a part is found from a larger region or not at all).
MIN_FACE_SHOWN = 0.15
#: ... and at most this many more, the best of each other face of the bent part ranked first.
BENT_EXTRA = 3
#: A region's extents are measured after opening it with a square of this many pixels.
OPENING_PX = 7
#: The accepted pose must confirm at least this share of the region's pixels.
MIN_REGION_EXPLAINED = 0.7


def locate_parts(
    scan_mm: np.ndarray,
    parts: list[LocatePart],
    *,
    settings: LocateSettings | None = None,
    bin_geometry: BinGeometry | None = None,
    scan_path: str = "",
    units: str = "mm",
) -> LocateResult:
    """Locate every instance of *parts* in the scan (world frame, mm)."""
    settings = settings or LocateSettings()
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    models = [build_model(p.name, p.part) for p in parts]
    groups = [_symmetries(m) for m in models]
    timings["model"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    scene = read_scene(scan_mm, settings, bin_geometry)
    timings["scene"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    up = np.asarray(settings.up, np.float64)
    up = up / np.linalg.norm(up)
    turns = [[_turn_order(g, f.normal) for f in m.faces] for m, g in zip(models, groups, strict=True)]
    found, explained = _search(scene, models, settings=settings, up=up, turns=turns)
    timings["search"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    instances = []
    counts: dict[int, int] = {}
    point_pixel = scene.point_pixel
    labels = np.full(len(scan_mm), -1, np.int64)
    labels[(point_pixel >= 0) & scene.bin_mask[np.maximum(point_pixel, 0)]] = -2
    owner = np.full(scene.valid.size, -1, np.int64)
    for k, (_, _, _, pixels, _) in enumerate(found):
        owner[pixels] = k
    for k, (mi, pose, check, pixels, sigma) in enumerate(found):
        counts[mi] = counts.get(mi, 0) + 1
        member, others = _class_member(pose, groups[mi], up)
        mine = (point_pixel >= 0) & (owner[np.maximum(point_pixel, 0)] == k)
        labels[mine] = k
        rmse = _rmse(models[mi], pose, scan_mm[mine & np.isin(point_pixel, check.seen_pixels)],
                     within_mm=3.0 * settings.tolerance_mm)  # fmt: skip
        instances.append(
            LocatedInstance(
                id=f"{parts[mi].name}_{counts[mi]}",
                part_index=mi,
                world_from_object=member,
                symmetric_to=others,
                fitness=check.fitness,
                rmse_mm=rmse,
                visible_fraction=check.visible_fraction,
                pixels=pixels,
                sigma_mm=float(sigma),
            )
        )
    unexplained = _unexplained(scene, explained)
    timings["report"] = time.perf_counter() - t0
    return LocateResult(
        scan_path, scan_mm, units, tuple(parts), tuple(instances), unexplained, labels,
        scene.image.pixel_mm, settings, timings,
    )  # fmt: skip


def _search(scene: ScanScene, models: list[PartModel], *, settings: LocateSettings, up, turns):
    explained = np.zeros(scene.valid.size, bool)
    queue: list[Region] = list(scene.regions)
    found = []
    k = 0
    while k < len(queue):
        region = queue[k]
        k += 1
        left = region.pixels[~explained[region.pixels]]
        if len(left) < (1.0 - EXPLAINED_SHARE) * len(region.pixels):
            continue
        if len(left) < len(region.pixels):
            centre, normal, rms = fit_plane(scene.points[left])
            area = plane_area(scene.image, scene.points[left], normal)
            if area < MIN_REGION_MM2:
                continue
            region = Region(left, centre, normal, rms, area)
        if region.rms_mm > MAX_PLANE_RMS_MM:
            continue
        best = _best_pose(scene, region, models, settings=settings, up=up, explained=explained,
                          turns=turns)  # fmt: skip
        if best is None:
            continue
        mi, pose, check, sigma = best
        pixels = explained_pixels(scene, models[mi], pose, tolerance_mm=settings.tolerance_mm)
        pixels = pixels[~explained[pixels]]
        explained[pixels] = True
        found.append((mi, pose, check, pixels, sigma))
        rest = region.pixels[~explained[region.pixels]]
        if len(rest) and len(rest) < len(region.pixels):
            area = plane_area(scene.image, scene.points[rest], region.normal)
            if area >= MIN_REGION_MM2:
                queue.append(Region(rest, region.centre_mm, region.normal, region.rms_mm, area))
    return found, explained


def _best_pose(scene, region: Region, models, *, settings: LocateSettings, up, explained, turns):
    _, b1, b2 = plane_axes(scene, region)
    extent, width = _extents(scene, region, (scene.points[region.pixels] - region.centre_mm)
                             @ np.stack([b1, b2], axis=1))  # fmt: skip
    slack = 2 * COARSE_MM + 3 * scene.image.pixel_mm  # pixel centres stray past the edge
    def fits(face, *, inside: bool, least_shown: float = MIN_FACE_SHOWN) -> bool:
        if region.area_mm2 > 1.1 * face.area_mm2 + 4 * COARSE_MM**2:
            return False
        if region.area_mm2 < least_shown * face.area_mm2:
            return False
        # A region inside the face is no longer and no wider than it.
        return not inside or (extent <= 2.0 * face.radius_mm + slack and width <= face.width_mm + slack)

    pairs = [(mi, fi) for mi, m in enumerate(models) for fi, f in enumerate(m.faces)
             if fits(f, inside=True)]  # fmt: skip
    if not pairs:  # a region holding a part and a coplanar neighbour is wider than either
        pairs = [(mi, fi) for mi, m in enumerate(models) for fi, f in enumerate(m.faces)
                 if fits(f, inside=False)]  # fmt: skip
    # Faces the region fits inside but shows too little of to fix their pose.
    hidden = [(mi, fi) for mi, m in enumerate(models) for fi, f in enumerate(m.faces)
              if fits(f, inside=True, least_shown=0.0) and not fits(f, inside=True)]  # fmt: skip

    margin = max(f.radius_mm for m in models for f in m.faces) + COARSE_MM
    frame = region_frame(scene, region, region.pixels, step_mm=settings.step_mm,
                         margin_mm=margin) if pairs else None  # fmt: skip

    def hypotheses(which):
        return [h for mi, fi in which for h in face_hypotheses(
            frame, models[mi].faces[fi], model_index=mi, face_index=fi, turns=turns[mi][fi])]  # fmt: skip

    def aligned(hs):
        return [align_edges(frame, models[h.model_index].faces[h.face_index], h) for h in hs]

    candidates = hypotheses(pairs)  # (none without a frame)
    if not candidates:
        _log.debug("region %.0f mm² at %s: no face fits (extent %.0f mm, width %.0f mm)",
                   region.area_mm2, np.round(region.centre_mm, 1).tolist(), extent, width)  # fmt: skip
        return None
    # A part none of whose faces correlates nearly as well as the best one is not this
    # region (checking it in full would cost the most, to no end).
    best_coarse = max(h.coarse_mm2 for h in candidates)
    part_best = {}
    for h in candidates:
        part_best[h.model_index] = max(part_best.get(h.model_index, -math.inf), h.coarse_mm2)
    candidates = aligned([h for h in candidates if part_best[h.model_index] >= COARSE_SHARE * best_coarse
                          and h.coarse_mm2 >= CANDIDATE_SHARE * best_coarse])  # fmt: skip
    tol = settings.tolerance_mm

    def rank(hs, *, stride_samples):
        out = []
        for h in hs:
            model = models[h.model_index]
            stride = max(1, len(model.samples_mm) // stride_samples) if stride_samples else 1
            c = check_pose(scene, model, h.world_from_object, tolerance_mm=tol, up=up,
                           stride=stride)  # fmt: skip
            out.append((c.score, h, c))
        out.sort(key=lambda r: -r[0])
        return out

    ranked = rank(candidates, stride_samples=RANKING_SAMPLES)
    # The best few distinct placements, aligned on the scan's points and checked in full.
    kept = []
    # (When every pose ranks below 0, the best few still go on: a coarse pose a few cells
    # along a strip whose ends are covered hides what is seen past it until aligned.)
    floor = REFINED_SHARE * ranked[0][0] if ranked[0][0] > 0 else -math.inf
    for score, h, _ in ranked:
        if score <= floor or len(kept) >= REFINED:
            break
        if any(_same_placement(models, h, k) for k in kept):
            continue
        kept.append(h)
    # A bent part's face may be bounded by its own walls (a channel's floor): its outline
    # leaves the pose loose until the 3-D fit puts the walls on theirs, so when a bent part
    # ranks first, the best pose of each of its other faces goes on, however it ranks (a
    # channel upside down ranks first).
    faces = {(k.model_index, k.face_index) for k in kept}
    leader = ranked[0][1].model_index
    for _, h, _ in ranked:
        key = (h.model_index, h.face_index)
        if (h.model_index == leader and models[leader].bent and key not in faces
                and len(kept) < REFINED + BENT_EXTRA):  # fmt: skip
            faces.add(key)
            kept.append(h)
    if not kept:
        return None
    refined = [refine(frame, models[h.model_index].faces[h.face_index], h) for h in kept]
    refined = [_surface_fit(scene, models[h.model_index], h, settings=settings, up=up) for h in refined]
    refined = [h for h in refined if np.isfinite(h.world_from_object).all()]
    if not refined:
        return None
    final = rank(refined, stride_samples=0)
    # Within one placement the pixels cannot tell poses a pixel apart; the fine alignment's
    # fit to the scan's points can.
    best_score = final[0][0]
    close = [f for f in final if f[0] >= CLOSE_SCORE * best_score and _same_placement(
        models, f[1], final[0][1], mm=NEAR_PLACEMENT_MM)]  # fmt: skip
    top_score, top, check = min(close or final[:1], key=lambda f: (f[1].fit_loss, -f[0]))
    final = [top_entry for top_entry in final if top_entry[1] is not top]
    final.insert(0, (top_score, top, check))
    on_part = explained_pixels(scene, models[top.model_index], top.world_from_object,
                               tolerance_mm=settings.tolerance_mm)  # fmt: skip
    region_seen = np.isin(region.pixels, on_part).mean()
    _log.debug(
        "region %.0f mm² at %s: %d candidates, best %s face %d score %.0f fitness %.3f "
        "through %.3f region seen %.2f; runner-up %s",
        region.area_mm2, np.round(region.centre_mm, 1).tolist(), len(candidates),
        models[top.model_index].name, top.face_index, top_score, check.fitness, check.through,
        region_seen, [(models[h.model_index].name, round(sc)) for sc, h, _ in final[1:3]],
    )  # fmt: skip
    if (
        top_score <= 0
        or check.fitness < settings.min_fitness
        or check.through > MAX_THROUGH
        or region_seen < MIN_REGION_EXPLAINED
    ):
        return None
    model = models[top.model_index]
    continued, fixed = check_outline(scene, model, top.world_from_object,
                                     face=model.faces[top.face_index], step_mm=settings.step_mm)  # fmt: skip
    _log.debug("outline: continues on the plane at %.2f of its points; fixed by %.0f mm; "
               "sigma %.2f mm", continued, fixed, top.sigma_mm)  # fmt: skip
    if continued > MAX_CONTINUED or (fixed < MIN_FIXED_MM and not model.bent):
        return None
    # A part mostly covered is reported only when what shows fixes its pose well: its seen
    # edges fix the shift both ways (a bent part too) and the outline fit is tight.
    if check.visible_fraction < MOSTLY_COVERED and (
        fixed < MIN_FIXED_MM or top.sigma_mm > COVERED_SIGMA_MM
    ):
        return None
    # Most of what it confirms must be new: not a part already found.
    if len(check.seen_pixels) and explained[check.seen_pixels].mean() > EXPLAINED_SHARE:
        return None
    if check.visible_fraction < MOSTLY_COVERED and hidden:
        # A mostly covered part's patch may as well be a larger part showing too little of
        # itself to be posed: that part's best poses rival the one found.
        extra = [h for _, h, _ in rank(aligned(hypotheses(hidden)), stride_samples=RANKING_SAMPLES)[:REFINED]]
        extra = [refine(frame, models[h.model_index].faces[h.face_index], h) for h in extra]
        final = final + rank([h for h in extra if np.isfinite(h.world_from_object).all()],
                             stride_samples=0)  # fmt: skip
    for score, h, c in final[1:]:
        if not _rival(check, c, best_score=top_score, score=score) or _same_placement(
            models, top, h, mm=NEAR_PLACEMENT_MM
        ):
            continue
        # What each pose puts a surface under, the other not (walls seen edge-on too).
        theirs = explained_pixels(scene, models[h.model_index], h.world_from_object,
                                  tolerance_mm=settings.tolerance_mm)  # fmt: skip
        only_top = len(np.setdiff1d(on_part, theirs))
        only_theirs = len(np.setdiff1d(theirs, on_part))
        if only_theirs >= 0.5 * only_top:
            _log.debug("ambiguous: %s face %d scores %.0f (%.0f), explains %d pixels the best "
                       "does not, the best %d it does not", models[h.model_index].name,
                       h.face_index, score, top_score, only_theirs, only_top)  # fmt: skip
            return None
    return top.model_index, top.world_from_object, check, top.sigma_mm


def _extents(scene: ScanScene, region: Region, points_2d: np.ndarray) -> tuple[float, float]:
    """The region's diameter and least width (:func:`hull_extents`) without its threads: a
    line of pixels or two along a wall or a neighbour's edge would widen its hull, so the
    region is first opened with a square of :data:`OPENING_PX` pixels."""
    import cv2

    h, w = scene.shape
    mask = np.zeros(h * w, np.uint8)
    mask[region.pixels] = 1
    kernel = np.ones((OPENING_PX, OPENING_PX), np.uint8)
    opened = cv2.morphologyEx(mask.reshape(h, w), cv2.MORPH_OPEN, kernel).ravel()
    keep = opened[region.pixels] > 0
    return hull_extents(points_2d[keep] if keep.sum() >= 3 else points_2d)


def _rival(best, other, *, best_score: float, score: float) -> bool:
    """Whether another pose may explain the scan about as well as the best one: it scores
    nearly as well and hides little more of what the sensor sees behind it.  (It is a
    rival when it also puts its surface under about as many pixels the best one does not
    as the other way round: a channel upside down shows its floor as well as the right
    one, but not the tops of its walls.)"""
    if score < AMBIGUOUS_SHARE * best_score:
        return False
    return other.through_mm2 <= best.through_mm2 + RIVAL_THROUGH_MM2


def _surface_fit(scene, model: PartModel, h, *, settings: LocateSettings, up):
    """*h* refined in 3-D on the samples the scan sees (bent parts only: a flat part's
    outline fit is the better one)."""
    if not model.bent:
        return h
    pose = h.world_from_object
    before = None
    for _ in range(2):  # the samples the scan could see, again at the pose found
        check = check_pose(scene, model, pose, tolerance_mm=settings.tolerance_mm, up=up,
                           mask=True)  # fmt: skip
        before = check.score if before is None else before
        samples = model.samples_mm[check.uncovered_mask]
        if len(samples) < 50:
            break
        pose = refine_surface(scene, samples[:: max(1, len(samples) // 3000)], pose)
    after = check_pose(scene, model, pose, tolerance_mm=settings.tolerance_mm, up=up).score
    # The pixels' points are coarser than the outline fit: kept only when it found more.
    if not after > SURFACE_GAIN * before + 1.0:
        return h
    return dataclasses.replace(h, world_from_object=pose)


def _same_placement(models, a, b, *, mm: float = SAME_PLACEMENT_MM) -> bool:
    if a.model_index != b.model_index:
        return False
    model = models[a.model_index]
    s = model.samples_mm[:: max(1, len(model.samples_mm) // 400)]
    moved = s @ b.world_from_object[:3, :3].T + b.world_from_object[:3, 3]
    inv = np.linalg.inv(a.world_from_object)
    local = moved @ inv[:3, :3].T + inv[:3, 3]
    return float(model.distance_mm(local).max()) <= mm


def _symmetries(model: PartModel) -> np.ndarray:
    from .symmetry import symmetry_group

    return symmetry_group(model.part.vertices_mm, model.part.triangles).motions


def _turn_order(motions: np.ndarray, normal: np.ndarray) -> int:
    """The largest n such that the part turned by 360°/n about *normal* is itself."""
    best = 1
    for m in motions[1:]:
        r = m[:3, :3]
        angle = math.acos(max(-1.0, min(1.0, (float(np.trace(r)) - 1.0) / 2.0)))
        if angle < 1e-6:
            continue
        axis = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
        if angle > math.pi - 1e-6:  # a half turn: the axis from r + I
            axis = (r + np.eye(3))[:, int(np.argmax(np.diag(r + np.eye(3))))]
        axis = axis / np.linalg.norm(axis)
        if abs(float(axis @ normal)) < 1.0 - 1e-6:
            continue
        n = round(2.0 * math.pi / angle)
        if n > best and abs(2.0 * math.pi / n - angle) < 1e-4:
            best = n
    return best


def _class_member(pose: np.ndarray, motions: np.ndarray, up: np.ndarray):
    """The deterministic member of the pose's symmetry class, and the others in order."""
    poses = pose[None] @ motions
    height = poses[:, :3, 2] @ up
    trace = np.trace(poses[:, :3, :3], axis1=1, axis2=2)
    angle = np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0))
    order = np.lexsort((np.arange(len(poses)), np.round(angle, 9), -np.round(height, 9)))
    clean = poses[order]
    clean[:, :3, :3] = polished(clean[:, :3, :3])  # orthonormal; last row stays 0 0 0 1
    clean[:, 3] = (0.0, 0.0, 0.0, 1.0)
    return clean[0], clean[1:]


def _rmse(model: PartModel, pose: np.ndarray, points: np.ndarray, *, within_mm: float) -> float:
    """RMS distance to the posed part of the scan points that confirm it (within reach of
    its surface, in the pixels where it is seen)."""
    inv = np.linalg.inv(pose)
    d = model.distance_mm(points @ inv[:3, :3].T + inv[:3, 3])
    d = d[d <= within_mm]
    return float(math.sqrt(np.mean(d * d))) if len(d) else 0.0


def _unexplained(scene: ScanScene, explained: np.ndarray) -> tuple[ScanRegion, ...]:
    out = []
    for r in scene.regions:
        left = r.pixels[~explained[r.pixels]]
        area = float(scene.pixel_area[left].sum())
        if area < MIN_REGION_MM2 or len(left) < 0.5 * len(r.pixels):
            continue
        centre, normal, _ = fit_plane(scene.points[left])
        out.append(ScanRegion(centre, area, normal, left))
    return tuple(out)
