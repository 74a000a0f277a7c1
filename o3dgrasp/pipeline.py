"""The grasp-generation pipeline: projections -> heatmaps -> grasps -> gripper selection.

A thin orchestration of the pure stage functions; every array stays on its view's image
grid and every length is in mm, in the object frame of the part file.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import heatmaps as hm
from .errors import InvalidInputError
from .grasps import Grasp, bbox_center_mm, cell_maxima, grasp_poses, pad_overlaps_at, spacing_filter
from .gripper import Gripper
from .holding import GRAVITY_M_S2, holding_force_n, part_mass_kg, safety_factor
from .part import Part
from .projection import View, project_part
from .settings import Settings

__all__ = ["GraspResult", "GripperResult", "ViewHeatmaps", "generate_grasps", "select_gripper"]


DEFAULT_ANGLE_STEP_DEG = 15.0
#: A pad must cover at least this many pixels (a 3 x 3 patch): below, its overlap is a
#: pixel count of one or two and its plane fit has no residual to speak of.
MIN_PAD_PIXELS = 9


@dataclass(frozen=True, slots=True)
class ViewHeatmaps:
    """One gripper's heatmaps on one view's grid, all (H, W), at each pixel's best angle.

    The footprint is evaluated at every angle of one symmetry period; each pixel keeps the
    angle with the highest combined score among those without collision
    (``angle_deg``/``angle_index``) and every map holds its value at that angle.

    ``overlap`` is H_o (pixel counts; switched-on pads only for a switchable gripper),
    ``overlap_gripper``/``overlap_workpiece`` the fractions H_og/H_ow, ``cog`` H_cog
    (mm), ``roughness_mm`` the raw smoothness measure, ``smoothness`` H_s in [0, 1];
    ``normalised`` holds H~_og, H~_ow, H~_cog, H~_s (each divided by its maximum over the
    part pixels of all kept views and angles; H~_s = H_s) and ``combined`` H_c.  ``candidates`` are the
    pixels that may become grasps: anchor on the part and, at some angle, no collision.
    """

    view: str
    angle_deg: np.ndarray
    angle_index: np.ndarray
    overlap: np.ndarray
    overlap_gripper: np.ndarray
    overlap_workpiece: np.ndarray
    cog: np.ndarray
    roughness_mm: np.ndarray
    smoothness: np.ndarray
    collision: np.ndarray
    candidates: np.ndarray
    normalised: dict[str, np.ndarray]
    combined: np.ndarray


@dataclass(frozen=True, slots=True)
class CellPicks:
    """The grid step of one view (paper 4.2), kept for recording and debugging.

    ``rows``/``cols`` are the pick of every non-empty grid cell
    (:func:`~o3dgrasp.grasps.cell_maxima`); ``kept`` says which of them survived the
    spacing filter (the others were closer than g_w / 2 to a better one).  ``center_mm``
    is the (x, y) the grid is centred on, in the view's pixel frame: the centre of the
    part's bounding box in the view.
    """

    view: str
    rows: np.ndarray
    cols: np.ndarray
    kept: np.ndarray
    center_mm: tuple[float, float]


@dataclass(frozen=True, slots=True)
class GripperResult:
    """What one gripper gets on the part.

    ``selection_score`` is the paper's 4.1 score: max over candidates (and angles) of
    w_og·H_og + w_ow·H_ow on the un-normalised fractions.  ``footprint`` is b_g at angle
    0; ``angles_deg`` the angles evaluated, ``symmetry_deg`` the footprint's rotational
    symmetry (0: any angle).  ``note`` explains an empty or poor result.
    """

    gripper: Gripper
    footprint: np.ndarray
    selection_score: float
    heatmaps: tuple[ViewHeatmaps, ...]
    grasps: tuple[Grasp, ...]
    cells: tuple[CellPicks, ...]
    angles_deg: tuple[float, ...]
    symmetry_deg: float
    note: str = ""


@dataclass(frozen=True, slots=True)
class GraspResult:
    """Everything a run produced; ``grippers`` is sorted best first."""

    part: Part
    settings: Settings
    views: tuple[View, ...]
    grippers: tuple[GripperResult, ...]
    timings_s: dict[str, float]
    part_mass_kg: float
    part_weight_n: float

    @property
    def selected(self) -> GripperResult:
        return self.grippers[0]


def generate_grasps(
    part: Part,
    grippers: Gripper | Sequence[Gripper],
    settings: Settings | None = None,
    *,
    views: Sequence[View] | None = None,
    recording=None,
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
    recording : rerun.RecordingStream, optional
        Also log every stage into this Rerun recording (see :mod:`o3dgrasp.recording`
        and docs/recording.md); its time goes to ``timings_s["recording"]``.  Without
        it no Rerun call is made.

    Returns
    -------
    GraspResult
        ``grippers`` best first (see :func:`select_gripper`).

    Examples
    --------
    >>> from o3dgrasp import load_part, load_gripper, generate_grasps
    >>> part = load_part("samples/parts/plate_holes.stl")  # doctest: +SKIP
    >>> result = generate_grasps(part, [load_gripper("samples/grippers/pad_small.toml")])  # doctest: +SKIP
    >>> result.selected.grasps[0].object_from_tcp  # doctest: +SKIP
    """
    settings = settings or Settings()
    grippers = [grippers] if isinstance(grippers, Gripper) else list(grippers)
    if not grippers:
        raise ValueError("generate_grasps needs at least one gripper")
    mass = part_mass_kg(part, density_g_cm3=settings.density_g_cm3, mass_kg=settings.mass_kg)
    weight = mass * GRAVITY_M_S2
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    if views is None:
        views = project_part(
            part,
            pixel_size_mm=settings.pixel_size_mm,
            views=settings.views,
            min_view_fraction=settings.min_view_fraction,
        )
    elif any(v.pixel_size_mm != settings.pixel_size_mm for v in views):
        raise ValueError("the given views were projected at another pixel size")
    views = tuple(views)
    t1 = time.perf_counter()
    timings["raycast"] = t1 - t0

    px = settings.pixel_size_mm
    kept = [v for v in views if v.kept]
    # The part's spectra are computed once per view, large enough for every gripper at
    # every angle, and reused: each footprint then costs one kernel transform, one
    # product and one inverse transform per map.
    largest = 2 * max(g.kernel_half_size(px) for g in grippers) + 1
    spectra = [
        hm.part_spectra(v.mask, v.height_mm, max_kernel_shape=(largest, largest)) for v in kept
    ]
    plans = [_AnglePlan.of(g, settings) for g in grippers]
    fused = [
        _fuse(
            part,
            kept,
            [_angle_stack(v, s, g, plan, settings) for v, s in zip(kept, spectra, strict=True)],
            g,
            plan,
            settings,
        )
        for g, plan in zip(grippers, plans, strict=True)
    ]
    t2 = time.perf_counter()
    timings["heatmaps"] = t2 - t1

    results = []
    for gripper, plan, (maps, score) in zip(grippers, plans, fused, strict=True):
        cells = _cell_picks(kept, maps, settings)
        grasps = _grasps(kept, maps, cells, gripper, plan, settings, weight)
        results.append(
            GripperResult(
                gripper=gripper,
                footprint=plan.pad_footprints[0].any(axis=0),
                selection_score=score,
                heatmaps=tuple(maps),
                grasps=grasps,
                cells=cells,
                angles_deg=plan.angles_deg,
                symmetry_deg=plan.symmetry_deg,
                note=_note(gripper, maps, grasps),
            )
        )
    t3 = time.perf_counter()
    timings["grasps"] = t3 - t2
    result = GraspResult(part, settings, views, select_gripper(results), timings, mass, weight)
    if recording is not None:
        from .recording import log_result

        t4 = time.perf_counter()
        log_result(result, recording)
        timings["recording"] = time.perf_counter() - t4
    return result


def select_gripper(results: Sequence[GripperResult]) -> tuple[GripperResult, ...]:
    """Rank grippers by their selection score (paper 4.1), best first; ties keep input order."""
    order = sorted(range(len(results)), key=lambda i: (-results[i].selection_score, i))
    return tuple(results[i] for i in order)


@dataclass(frozen=True, slots=True)
class _AnglePlan:
    """The angles one gripper is evaluated at, and its pads rasterised at each."""

    angles_deg: tuple[float, ...]
    symmetry_deg: float
    pad_footprints: np.ndarray  # (A, P, k, k) bool

    @classmethod
    def of(cls, gripper: Gripper, settings: Settings) -> _AnglePlan:
        step = settings.angle_step_deg or gripper.angle_step_deg or DEFAULT_ANGLE_STEP_DEG
        symmetry = gripper.symmetry_deg()
        angles = gripper.angles_deg(step, symmetry_deg=symmetry)
        px = settings.pixel_size_mm
        pads = np.stack([gripper.pad_footprints(px, a) for a in angles])
        fewest = _fewest_pad_pixels(pads)
        if fewest.min() < MIN_PAD_PIXELS:
            i = int(np.argmin(fewest))
            raise InvalidInputError(
                f"{gripper.path}: at {px:g} mm pixels pad {i + 1} of {gripper.name} covers "
                f"{int(fewest[i])} pixels, too few for its overlap and smoothness (at least "
                f"{MIN_PAD_PIXELS}): use --pixel-size {_coarsest_pixel(gripper, angles):g} or less"
            )
        return cls(angles, symmetry, pads)

    @property
    def footprints(self) -> np.ndarray:
        return self.pad_footprints.any(axis=1)


def _fewest_pad_pixels(pad_footprints: np.ndarray) -> np.ndarray:
    """(P,) pixels of each pad at its worst angle, from (A, P, k, k) footprints."""
    return pad_footprints.sum(axis=(2, 3)).min(axis=0)


def _coarsest_pixel(gripper: Gripper, angles: Sequence[float]) -> float:
    """The coarsest pixel (mm, in 0.1 mm steps) at which every pad covers MIN_PAD_PIXELS.

    Searched down from the smallest pad's area: rasterised at an angle, a pad may lose a
    pixel or two.
    """
    tenths = math.floor(math.sqrt(min(gripper.pad_areas_mm2) / MIN_PAD_PIXELS) * 10)
    for k in range(max(tenths, 1), 1, -1):
        pads = np.stack([gripper.pad_footprints(k / 10, a) for a in angles])
        if _fewest_pad_pixels(pads).min() >= MIN_PAD_PIXELS:
            return k / 10
    return 0.1


def _angle_stack(
    view: View, spectra, gripper: Gripper, plan: _AnglePlan, settings: Settings
) -> dict:
    """Raw per-angle maps of one gripper on one view: each (A, H, W)."""
    px = settings.pixel_size_mm
    heights = view.height_mm[view.mask]
    height_range = float(np.ptp(heights)) if heights.size else 0.0
    overlap, roughness, collision = [], [], []
    for pads, footprint in zip(plan.pad_footprints, plan.footprints, strict=True):
        if gripper.switchable:
            # Per-pad counts; only pads with enough of their area on material are on.
            counts = np.rint(
                hm.correlate_spectrum(spectra.mask_f, pads.astype(np.float64), spectra)
            )
            on = counts >= gripper.pad_min_overlap * pads.sum(axis=(1, 2))[:, None, None] - 1e-9
            overlap.append((counts * on).sum(axis=0))
        else:
            overlap.append(hm.overlap_counts(spectra, footprint))
        if height_range <= 1e-9:  # a flat view: every plane fit is exact
            rough = np.where(overlap[-1] > 0, 0.0, np.nan)
        elif settings.smoothness == "paper":
            rough = hm.paper_roughness(view.mask, view.height_mm, footprint)
        else:
            rough = hm.plane_residual_rms(spectra, footprint, pixel_size_mm=px)
        roughness.append(rough.astype(np.float32))
        if height_range <= gripper.compliance_mm:
            collision.append(np.zeros(view.shape, bool))
        else:
            collision.append(
                hm.collision_mask(
                    view.mask, view.height_mm, footprint, compliance_mm=gripper.compliance_mm
                )
            )
    return {
        "overlap": np.stack(overlap).astype(np.float32),
        "roughness": np.stack(roughness),
        "collision": np.stack(collision),
    }


_NORMALISED = {"og": "overlap_gripper", "ow": "overlap_workpiece", "cog": "cog", "s": "smoothness"}


def _fuse(
    part: Part,
    views: list[View],
    stacks: list[dict],
    gripper: Gripper,
    plan: _AnglePlan,
    settings: Settings,
) -> tuple[list[ViewHeatmaps], float]:
    """Normalise each heatmap by its maximum over the part pixels of all views and angles
    (eq. 4), combine them, and keep each pixel's best angle.

    Returns the per-view maps and the gripper's selection score (paper 4.1).
    """
    px = settings.pixel_size_mm
    w = settings.weights
    gripper_px = plan.footprints.sum(axis=(1, 2)).astype(np.float64)[:, None, None]
    raw = []
    for view, st in zip(views, stacks, strict=True):
        if settings.cog == "projection":
            cog_xy = hm.pixel_centroid_xy_mm(view.mask, pixel_size_mm=px)
        else:
            cog_xy = view.object_to_pixel_xy(part.center_of_gravity_mm)
        overlap = st["overlap"].astype(np.float64)
        raw.append(
            {
                "overlap": overlap,
                "overlap_gripper": overlap / gripper_px,
                "overlap_workpiece": overlap / max(view.valid_pixels, 1),
                "cog": hm.cog_heatmap(view.mask, cog_xy, pixel_size_mm=px)[None],
                "roughness_mm": st["roughness"],
                "smoothness": hm.smoothness_score(
                    st["roughness"], compliance_mm=gripper.compliance_mm
                ),
                "collision": st["collision"],
                # a pad with no material under it (a TCP between cups over a hole) is no grasp
                "candidates": view.mask[None] & ~st["collision"] & (overlap > 0),
            }
        )
    maxima, selection = {}, 0.0
    for key, name in _NORMALISED.items():
        peaks = [
            np.nanmax(np.broadcast_to(r[name], r["candidates"].shape)[:, view.mask])
            for view, r in zip(views, raw, strict=True)
            if view.mask.any()
        ]
        maxima[key] = max(peaks, default=0.0)
    # H_s is already an absolute score (1 = flat within the compliance): dividing it by its
    # maximum would make a part that is rough everywhere look perfectly smooth somewhere.
    maxima["s"] = 1.0
    for r in raw:
        if r["candidates"].any():
            paper = w.og * r["overlap_gripper"] + w.ow * r["overlap_workpiece"]
            selection = max(selection, float(paper[r["candidates"]].max()))
    maps = []
    for view, r in zip(views, raw, strict=True):
        normalised = {
            key: (
                np.nan_to_num(r[name], nan=0.0) / maxima[key]
                if maxima[key] > 0
                else np.zeros_like(r[name], dtype=np.float64)
            )
            for key, name in _NORMALISED.items()
        }
        combined = sum(getattr(w, key) * normalised[key] for key in _NORMALISED)
        combined = np.broadcast_to(combined, r["candidates"].shape)
        best = np.argmax(
            np.where(r["candidates"], combined, -np.inf), axis=0
        )  # first angle on ties
        candidates = r["candidates"].any(axis=0)
        best[~candidates] = 0

        def at_best(a, best=best, shape=r["candidates"].shape):
            # float32 halves what a result keeps (counts stay exact below 2**24)
            return np.take_along_axis(np.broadcast_to(a, shape), best[None], axis=0)[0].astype(
                np.float32
            )

        maps.append(
            ViewHeatmaps(
                view=view.name,
                angle_deg=np.asarray(plan.angles_deg, np.float32)[best],
                angle_index=best.astype(np.int16),
                overlap=at_best(r["overlap"]),
                overlap_gripper=at_best(r["overlap_gripper"]),
                overlap_workpiece=at_best(r["overlap_workpiece"]),
                cog=r["cog"][0].astype(np.float32),
                roughness_mm=at_best(r["roughness_mm"]),
                smoothness=at_best(r["smoothness"]),
                collision=np.take_along_axis(r["collision"], best[None], axis=0)[0],
                candidates=candidates,
                normalised={key: at_best(value) for key, value in normalised.items()},
                combined=at_best(combined),
            )
        )
    return maps, selection


def _cell_picks(
    views: list[View], maps: list[ViewHeatmaps], settings: Settings
) -> tuple[CellPicks, ...]:
    """Best pixel per grid cell, then the spacing filter, per view."""
    px = settings.pixel_size_mm
    picks = []
    for view, m in zip(views, maps, strict=True):
        center = bbox_center_mm(view.mask, px)
        r, c = cell_maxima(
            m.combined,
            m.candidates,
            pixel_size_mm=px,
            grid_mm=settings.grid_mm,
            center_mm=center,
            tolerance=settings.pick_tolerance * settings.weights.total,
        )
        xy = np.stack([(c + 0.5) * px, (r + 0.5) * px], axis=1)
        keep = spacing_filter(xy, m.combined[r, c], min_distance_mm=settings.grid_mm[0] / 2)
        kept = np.zeros(len(r), bool)
        kept[keep] = True
        picks.append(CellPicks(m.view, r, c, kept, center))
    return tuple(picks)


def _grasps(
    views: list[View],
    maps: list[ViewHeatmaps],
    cells: tuple[CellPicks, ...],
    gripper: Gripper,
    plan: _AnglePlan,
    settings: Settings,
    weight_n: float,
) -> tuple[Grasp, ...]:
    """The kept picks of all views as posed grasps with their pads and holding force,
    ranked: the ones that hold first, then by score."""
    px = settings.pixel_size_mm
    view_of = np.concatenate([np.full(np.count_nonzero(p.kept), i) for i, p in enumerate(cells)])
    rows = np.concatenate([p.rows[p.kept] for p in cells])
    cols = np.concatenate([p.cols[p.kept] for p in cells])
    n_pads = plan.pad_footprints.shape[1]
    scores, angle_index = np.zeros(len(rows)), np.zeros(len(rows), np.int64)
    poses = np.zeros((len(rows), 4, 4))
    pad_px = np.zeros((len(rows), n_pads), np.int64)
    pad_area = plan.pad_footprints.sum(axis=(2, 3))  # (A, P) pixels per pad at each angle
    footprint_px = plan.footprints.sum(axis=(1, 2))
    for i, m in enumerate(maps):
        sel = np.flatnonzero(view_of == i)
        r, c = rows[sel], cols[sel]
        scores[sel] = m.combined[r, c]
        angle_index[sel] = m.angle_index[r, c]
        poses[sel] = grasp_poses(views[i], r, c, np.asarray(plan.angles_deg)[angle_index[sel]])
        for a in np.unique(angle_index[sel]):
            at = sel[angle_index[sel] == a]
            pad_px[at] = pad_overlaps_at(
                views[i].mask,
                plan.pad_footprints[a],
                rows[at],
                cols[at],
                height_mm=views[i].height_mm,
                tolerance_mm=gripper.compliance_mm,
            )
    fraction = pad_px / np.maximum(pad_area[angle_index], 1)
    on = fraction >= gripper.pad_min_overlap - 1e-9
    working = on if gripper.switchable else np.ones_like(on)
    force = holding_force_n(gripper, (pad_px * working).sum(axis=1) * px * px)
    safety = safety_factor(force, weight_n, accel_m_s2=settings.accel_m_s2)
    holds = safety >= settings.min_safety
    order = np.lexsort((cols, rows, view_of, -scores, ~holds))[: settings.max_grasps]
    grasps = []
    for rank, k in enumerate(order.tolist(), start=1):
        m, r, c = maps[view_of[k]], int(rows[k]), int(cols[k])
        grasps.append(
            Grasp(
                rank=rank,
                score=float(scores[k]),
                view=m.view,
                pixel=(r, c),
                object_from_tcp=poses[k],
                # from the exact counts, not the float32 maps
                overlap_gripper=float(m.overlap[r, c]) / int(footprint_px[angle_index[k]]),
                overlap_workpiece=float(m.overlap[r, c]) / views[view_of[k]].valid_pixels,
                cog=float(m.normalised["cog"][r, c]),
                smoothness=float(m.normalised["s"][r, c]),
                roughness_mm=float(m.roughness_mm[r, c]),
                angle_deg=float(plan.angles_deg[angle_index[k]]),
                pad_overlaps=tuple(fraction[k].tolist()),
                pads_on=tuple(on[k].tolist()),
                holding_force_n=float(force[k]),
                safety_factor=float(safety[k]),
                holds=bool(holds[k]),
            )
        )
    return tuple(grasps)


def _note(gripper: Gripper, maps: list[ViewHeatmaps], grasps: tuple[Grasp, ...]) -> str:
    if not maps:
        return "no view of the part was kept"
    if not grasps:
        return f"{gripper.name} fits nowhere on this part: every anchor on the part collides"
    notes = []
    best = max(float(m.overlap_gripper[m.candidates].max()) for m in maps if m.candidates.any())
    if best < 1.0:
        notes.append(
            f"{gripper.name} never fits fully: at best {best:.0%} of its contact area is on the part"
        )
    if not any(g.holds for g in grasps):
        notes.append("no grasp reaches the required safety factor")
    return "; ".join(notes)
