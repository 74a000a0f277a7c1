"""The grasp-generation pipeline: projections -> heatmaps -> grasps -> gripper selection.

A thin orchestration of the pure stage functions; every array stays on its view's image
grid and every length is in mm, in the object frame of the part file.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from .grasps import Grasp, cell_maxima, grasp_poses, spacing_filter
from .gripper import Gripper
from .part import Part
from .projection import View, project_part
from .settings import Settings

__all__ = ["GraspResult", "GripperResult", "ViewHeatmaps", "generate_grasps", "select_gripper"]


@dataclass(frozen=True, slots=True)
class ViewHeatmaps:
    """One gripper's heatmaps on one view's grid, all (H, W).

    ``overlap`` is H_o (pixel counts), ``overlap_gripper``/``overlap_workpiece`` the
    fractions H_og/H_ow, ``cog`` H_cog (mm), ``roughness_mm`` the raw smoothness measure,
    ``smoothness`` H_s in [0, 1]; ``normalised`` holds H~_og, H~_ow, H~_cog, H~_s (each
    divided by its maximum over the candidates of all kept views) and ``combined`` H_c.
    ``candidates`` are the pixels that may become grasps: anchor on the part, no collision.
    """

    view: str
    overlap: np.ndarray
    overlap_gripper: np.ndarray
    overlap_workpiece: np.ndarray
    cog: np.ndarray
    roughness_mm: np.ndarray
    smoothness: np.ndarray
    collision: np.ndarray
    candidates: np.ndarray
    normalised: dict[str, np.ndarray] = field(default_factory=dict)
    combined: np.ndarray | None = None


@dataclass(frozen=True, slots=True)
class CellPicks:
    """The grid step of one view (paper 4.2), kept for recording and debugging.

    ``rows``/``cols`` are the best candidate pixel of every non-empty grid cell; ``kept``
    says which of them survived the spacing filter (the others were closer than g_w / 2
    to a better one).
    """

    view: str
    rows: np.ndarray
    cols: np.ndarray
    kept: np.ndarray


@dataclass(frozen=True, slots=True)
class GripperResult:
    """What one gripper gets on the part.

    ``selection_score`` is the paper's 4.1 score: max over candidates of
    w_og·H_og + w_ow·H_ow on the un-normalised fractions.  ``note`` explains an empty
    or poor result (e.g. the gripper fits nowhere).
    """

    gripper: Gripper
    footprint: np.ndarray
    selection_score: float
    heatmaps: tuple[ViewHeatmaps, ...]
    grasps: tuple[Grasp, ...]
    cells: tuple[CellPicks, ...] = ()
    note: str = ""


@dataclass(frozen=True, slots=True)
class GraspResult:
    """Everything a run produced; ``grippers`` is sorted best first."""

    part: Part
    settings: Settings
    views: tuple[View, ...]
    grippers: tuple[GripperResult, ...]
    timings_s: dict[str, float]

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
    from . import heatmaps as hm

    settings = settings or Settings()
    grippers = [grippers] if isinstance(grippers, Gripper) else list(grippers)
    if not grippers:
        raise ValueError("generate_grasps needs at least one gripper")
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
    footprints = [g.footprint(px) for g in grippers]
    largest = max(f.shape[0] for f in footprints)
    spectra = [
        hm.part_spectra(v.mask, v.height_mm, max_kernel_shape=(largest, largest)) for v in kept
    ]
    raw = [
        [_raw_heatmaps(hm, part, v, s, g, fp, settings) for v, s in zip(kept, spectra, strict=True)]
        for g, fp in zip(grippers, footprints, strict=True)
    ]
    fused = [_fuse(maps, settings) for maps in raw]
    t2 = time.perf_counter()
    timings["heatmaps"] = t2 - t1

    results = []
    for gripper, footprint, maps in zip(grippers, footprints, fused, strict=True):
        cells = _cell_picks(maps, settings)
        grasps = _grasps(kept, maps, cells, settings)
        score = _selection_score(maps, settings)
        note = _note(gripper, maps, grasps)
        results.append(GripperResult(gripper, footprint, score, tuple(maps), grasps, cells, note))
    t3 = time.perf_counter()
    timings["grasps"] = t3 - t2
    ranked = select_gripper(results)
    result = GraspResult(part, settings, views, ranked, timings)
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


def _raw_heatmaps(hm, part, view, spectra, gripper, footprint, settings) -> ViewHeatmaps:
    px = settings.pixel_size_mm
    overlap = hm.overlap_counts(spectra, footprint)
    if settings.smoothness == "paper":
        roughness = hm.paper_roughness(view.mask, view.height_mm, footprint)
    else:
        roughness = hm.plane_residual_rms(spectra, footprint, pixel_size_mm=px)
    if settings.cog == "projection":
        cog_xy = hm.pixel_centroid_xy_mm(view.mask, pixel_size_mm=px)
    else:
        cog_xy = view.object_to_pixel_xy(part.center_of_gravity_mm)
    collision = hm.collision_mask(
        view.mask, view.height_mm, footprint, compliance_mm=gripper.compliance_mm
    )
    return ViewHeatmaps(
        view=view.name,
        overlap=overlap,
        overlap_gripper=overlap / np.count_nonzero(footprint),
        overlap_workpiece=overlap / max(view.valid_pixels, 1),
        cog=hm.cog_heatmap(view.mask, cog_xy, pixel_size_mm=px),
        roughness_mm=roughness,
        smoothness=hm.smoothness_score(roughness, compliance_mm=gripper.compliance_mm),
        collision=collision,
        candidates=view.mask & ~collision,
    )


_NORMALISED = {"og": "overlap_gripper", "ow": "overlap_workpiece", "cog": "cog", "s": "smoothness"}


def _fuse(maps: list[ViewHeatmaps], settings: Settings) -> list[ViewHeatmaps]:
    """Normalise each heatmap by its maximum over all candidates (eq. 4) and combine."""
    weights = settings.weights.as_dict()
    maxima = {}
    for key, attr in _NORMALISED.items():
        values = [getattr(m, attr)[m.candidates] for m in maps if m.candidates.any()]
        peak = max((float(np.nanmax(v)) for v in values), default=0.0)
        maxima[key] = peak if peak > 0 else 0.0
    out = []
    for m in maps:
        normalised = {}
        for key, attr in _NORMALISED.items():
            arr = np.nan_to_num(getattr(m, attr), nan=0.0)
            normalised[key] = arr / maxima[key] if maxima[key] > 0 else np.zeros_like(arr)
        combined = sum(weights[k] * normalised[k] for k in _NORMALISED)
        out.append(replace(m, normalised=normalised, combined=combined))
    return out


def _cell_picks(maps: list[ViewHeatmaps], settings: Settings) -> tuple[CellPicks, ...]:
    """Best pixel per grid cell, then the spacing filter, per view."""
    px = settings.pixel_size_mm
    picks = []
    for m in maps:
        r, c = cell_maxima(m.combined, m.candidates, pixel_size_mm=px, grid_mm=settings.grid_mm)
        xy = np.stack([(c + 0.5) * px, (r + 0.5) * px], axis=1)
        keep = spacing_filter(xy, m.combined[r, c], min_distance_mm=settings.grid_mm[0] / 2)
        kept = np.zeros(len(r), bool)
        kept[keep] = True
        picks.append(CellPicks(m.view, r, c, kept))
    return tuple(picks)


def _grasps(
    views: list[View], maps: list[ViewHeatmaps], cells: tuple[CellPicks, ...], settings: Settings
) -> tuple[Grasp, ...]:
    """The kept picks of all views, ranked together by score, as posed grasps."""
    view_of = np.concatenate([np.full(np.count_nonzero(p.kept), i) for i, p in enumerate(cells)])
    rows = np.concatenate([p.rows[p.kept] for p in cells])
    cols = np.concatenate([p.cols[p.kept] for p in cells])
    scores = np.zeros(len(rows))
    poses = np.zeros((len(rows), 4, 4))
    for i, m in enumerate(maps):
        sel = view_of == i
        scores[sel] = m.combined[rows[sel], cols[sel]]
        poses[sel] = grasp_poses(views[i], rows[sel], cols[sel])
    order = np.lexsort((cols, rows, view_of, -scores))[: settings.max_grasps]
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
                overlap_gripper=float(m.overlap_gripper[r, c]),
                overlap_workpiece=float(m.overlap_workpiece[r, c]),
                cog=float(m.normalised["cog"][r, c]),
                smoothness=float(m.normalised["s"][r, c]),
                roughness_mm=float(m.roughness_mm[r, c]),
            )
        )
    return tuple(grasps)


def _selection_score(maps: list[ViewHeatmaps], settings: Settings) -> float:
    w = settings.weights
    best = 0.0
    for m in maps:
        if m.candidates.any():
            s = w.og * m.overlap_gripper[m.candidates] + w.ow * m.overlap_workpiece[m.candidates]
            best = max(best, float(s.max()))
    return best


def _note(gripper: Gripper, maps: list[ViewHeatmaps], grasps: tuple[Grasp, ...]) -> str:
    if not maps:
        return "no view of the part was kept"
    if not grasps:
        return f"{gripper.name} fits nowhere on this part: every anchor on the part collides"
    best = max(float(m.overlap_gripper[m.candidates].max()) for m in maps if m.candidates.any())
    if best < 1.0:
        return f"{gripper.name} never fits fully: at best {best:.0%} of its contact area is on the part"
    return ""
