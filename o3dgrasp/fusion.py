"""One gripper's heatmaps at every angle, normalised and fused (paper 3.2-3.5, eq. 4).

:func:`angle_maps` evaluates the pure heatmaps of :mod:`~o3dgrasp.heatmaps` for every
orientation of the gripper's :class:`~o3dgrasp.gripper.AnglePlan` on one view;
:func:`fuse` normalises each eq. 4 term by its maximum over the part pixels of all kept
views and angles, combines them into H_c and keeps each pixel's best angle.  Everything
stays on the view's image grid (row, col), lengths in mm.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from . import clearance
from . import heatmaps as hm
from ._memory import MEMORY_SHARE, available_memory_bytes
from .contact import pad_overlaps_at
from .errors import InvalidInputError
from .gripper import AnglePlan, Gripper
from .part import Part
from .projection import View
from .results import TERMS, GoodAnchors, ViewHeatmaps
from .settings import Settings, Weights

__all__ = [
    "AngleMaps",
    "angle_maps",
    "available_memory_bytes",
    "check_plane_fit",
    "fuse",
    "normalise",
    "term_maxima",
    "view_pixels_that_fit",
    "view_spectra",
]

# The memory model of a run, in bytes per pixel of its largest view, measured on panels
# of 0.1-6 M pixels (tools/bench.py, size sweep): the projections, the part's spectra and
# the result's maps, plus for each gripper its fused maps and, per angle, the lean
# AngleMaps of every kept view (at most two views of a sheet are kept).
_BYTES_PER_PIXEL = 300.0
_BYTES_PER_GRIPPER_PIXEL = 160.0
_BYTES_PER_ANGLE_PIXEL = 2 * 12.0


def view_pixels_that_fit(plans: Sequence[AnglePlan], *, memory_bytes: int | None = None) -> int:
    """The largest view (pixels) a run of grippers with these *plans* fits in memory.

    *memory_bytes* defaults to :data:`MEMORY_SHARE` of :func:`available_memory_bytes`.
    """
    if memory_bytes is None:
        memory_bytes = int(MEMORY_SHARE * available_memory_bytes())
    per_pixel = _BYTES_PER_PIXEL + sum(
        _BYTES_PER_GRIPPER_PIXEL + _BYTES_PER_ANGLE_PIXEL * len(p.angles_deg) for p in plans
    )
    return max(1, int(memory_bytes / per_pixel))


@dataclass(frozen=True, slots=True)
class AngleMaps:
    """One gripper's raw heatmaps on one view at every angle of its plan.

    Kept lean, so that many angles of a large view fit in memory: per angle only the
    overlap counts ``H_o`` (A, H, W) float32 (exact below 2**24), the roughness
    ``roughness_mm`` (A, H, W) float32 and ``collision`` (A, H, W) bool; the other maps
    of an angle are derived when asked for (:meth:`raw`, :meth:`candidates`).  ``H_cog``
    (H, W) does not depend on the angle.  ``good`` packs, per angle, where the overlap
    threshold holds without collision (one bit per angle and pad, for the pose tolerance).
    """

    H_o: np.ndarray
    roughness_mm: np.ndarray
    collision: np.ndarray
    H_cog: np.ndarray
    mask: np.ndarray
    valid_pixels: int
    footprint_pixels: np.ndarray
    compliance_mm: float
    good: GoodAnchors | None = None

    @property
    def angles(self) -> int:
        return len(self.H_o)

    def raw(self, term: str, angle: int) -> np.ndarray:
        """The un-normalised map of an eq. 4 term at one angle, (H, W) float64."""
        if term == "og":
            return self.H_o[angle].astype(np.float64) / float(self.footprint_pixels[angle])
        if term == "ow":
            return self.H_o[angle].astype(np.float64) / max(self.valid_pixels, 1)
        if term == "cog":
            return self.H_cog
        return hm.smoothness_score(self.roughness_mm[angle], compliance_mm=self.compliance_mm)

    def candidates(self, angle: int) -> np.ndarray:
        """Pixels that may become grasps at one angle: anchor on the part, no collision,
        material under the footprint (a TCP between cups over a hole is no grasp)."""
        return self.mask & ~self.collision[angle] & (self.H_o[angle] > 0)


#: A view whose heights span less than this (mm) is flat: what is left is the ray
#: caster's float32 rounding, and every plane fit is exact.
_FLAT_MM = 1e-5


def _height_range_mm(view: View) -> float:
    heights = view.height_mm[view.mask]
    return float(np.ptp(heights)) if heights.size else 0.0


def view_spectra(
    view: View, grippers: Sequence[Gripper], settings: Settings
) -> hm.PartSpectra:
    """The view's spectra, large enough for every gripper at every angle; the plane
    moments' only where a plane fit is needed (a view that is not flat)."""
    largest = 2 * max(g.kernel_half_size(settings.pixel_size_mm) for g in grippers) + 1
    return hm.part_spectra(
        view.mask,
        view.height_mm,
        max_kernel_shape=(largest, largest),
        moments=settings.smoothness_mode == "plane" and _height_range_mm(view) > _FLAT_MM,
    )


def _too_large_for_plane_fit(gripper: Gripper, px: float, coarser: float) -> InvalidInputError:
    return InvalidInputError(
        f"{gripper.path}: {gripper.name} is {2 * gripper.radius_mm:g} mm across, too "
        f"large at {px:g} mm pixels for the exact plane fit of the smoothness map: use "
        f"--pixel-size {coarser:g} or more (or --smoothness paper)"
    )


#: Cells across the coarse footprint :func:`check_plane_fit` estimates from.
_ESTIMATE_CELLS = 400


def check_plane_fit(gripper: Gripper, settings: Settings) -> None:
    """Refuse, before its footprints are rasterised at the run's pixel, a gripper that is
    surely too large for the exact plane fit (:func:`angle_maps` checks it exactly).

    The pixel its moments need does not depend on the pixel they are counted at (they grow
    with the sixth power of the footprint's size in pixels), so a coarse raster tells it;
    5 % spare for the coarse raster's edges.
    """
    px = settings.pixel_size_mm
    if settings.smoothness_mode != "plane":
        return
    coarse = max(px, 2 * gripper.radius_mm / _ESTIMATE_CELLS)
    if coarse == px:
        return  # small enough to be checked exactly, cheaply, later
    needed = hm.moment_pixel_mm(gripper.footprint(coarse), pixel_size_mm=coarse)
    if needed > 1.05 * px:
        raise _too_large_for_plane_fit(gripper, px, needed)


def angle_maps(
    part: Part,
    view: View,
    spectra: hm.PartSpectra,
    *,
    gripper: Gripper,
    plan: AnglePlan,
    settings: Settings,
) -> AngleMaps:
    """H_o, H_og, H_ow, H_cog, the roughness, H_s and the collisions at every angle."""
    px = settings.pixel_size_mm
    if settings.smoothness_mode == "plane":
        coarser = hm.plane_moment_pixel_mm(plan.footprints.any(axis=0), pixel_size_mm=px)
        if coarser is not None:
            raise _too_large_for_plane_fit(gripper, px, coarser)
    height_range = _height_range_mm(view)
    # Where all material under the footprint lies within the compliance of the anchor (all
    # of a view whose heights span less), the FFT counts are the contact counts already.
    stepped_view = settings.overlap_mode == "contact" and height_range > gripper.compliance_mm
    overlap, roughness, collision = [], [], []
    body_hits = None
    if plan.body_footprints is not None:
        body_hits = clearance.body_collisions(
            view.mask, view.height_mm, plan.body_footprints, lower_mm=plan.body_lower_mm
        )
    good = _good_bits(view, plan, switchable=gripper.switchable)
    bands = (
        _height_bands(view, spectra, compliance_mm=gripper.compliance_mm) if stepped_view else None
    )
    for a, (pads, footprint) in enumerate(zip(plan.pad_footprints, plan.footprints, strict=True)):
        if gripper.switchable:
            # Per-pad counts; only pads with enough of their area on material are on.
            counts = hm.correlate_counts(pads, spectra)
            if stepped_view:
                _contact_counts(
                    counts, view, pads, compliance_mm=gripper.compliance_mm, bands=bands,
                    spectra=spectra,
                )
            on = counts >= gripper.pad_min_overlap * pads.sum(axis=(1, 2))[:, None, None] - 1e-9
            overlap.append((counts * on).sum(axis=0))
        else:
            counts = hm.overlap_counts(spectra, footprint)
            if stepped_view:
                _contact_counts(
                    counts[None], view, footprint[None], compliance_mm=gripper.compliance_mm,
                    bands=bands, spectra=spectra,
                )
            overlap.append(counts)
        if height_range <= _FLAT_MM:  # a flat view: every plane fit is exact
            rough = np.where(overlap[-1] > 0, 0.0, np.nan)
        elif settings.smoothness_mode == "paper":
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
        if body_hits is not None:
            collision[-1] |= body_hits[a]
        if gripper.switchable:
            ok = on
        else:  # the whole footprint, covered but for its max_open_fraction
            needed = (1.0 - gripper.max_open_fraction) * float(plan.footprint_pixels[a])
            ok = (overlap[-1] >= needed - 1e-9)[None]
        _set_bits(good, a, ok & (view.mask & ~collision[-1]))
    if settings.cog_mode == "projection":
        cog_xy = hm.pixel_centroid_xy_mm(view.mask, pixel_size_mm=px)
    else:
        cog_xy = view.object_to_pixel_xy(part.center_of_gravity_mm)
    return AngleMaps(
        H_o=np.stack(overlap).astype(np.float32),  # counts: exact in float32 below 2**24
        roughness_mm=np.stack(roughness),
        collision=np.stack(collision),
        H_cog=hm.cog_heatmap(view.mask, cog_xy, pixel_size_mm=px),
        mask=view.mask,
        valid_pixels=view.valid_pixels,
        footprint_pixels=plan.footprint_pixels.astype(np.float64),
        compliance_mm=gripper.compliance_mm,
        good=good,
    )


def _good_bits(view: View, plan: AnglePlan, *, switchable: bool) -> GoodAnchors:
    """An empty :class:`GoodAnchors` for *plan* on *view*: a bit per pad (switchable) or
    per footprint, per angle."""
    pads = plan.pad_footprints.shape[1] if switchable else 1
    count = len(plan.angles_deg) * pads
    bits = np.zeros(((count + 7) // 8, *view.shape), np.uint8)
    return GoodAnchors(bits, len(plan.angles_deg), pads)


def _set_bits(good: GoodAnchors, angle: int, ok: np.ndarray) -> None:
    """Write the (P, H, W) bool *ok* of one angle into *good*'s bits, in place."""
    for p, layer in enumerate(ok):
        i = angle * good.pads + p
        good.bits[i // 8] |= layer.astype(np.uint8) << np.uint8(i % 8)


#: At most this many height bands are correlated by FFT (:func:`_contact_counts`); a view
#: with more (a curved or sloped part) takes the direct gather near its steps instead.
_MAX_BANDS = 8


@dataclass(frozen=True, slots=True)
class _Bands:
    """A view's material split into height bands a little narrower than the compliance.

    ``index`` (H, W) int64 is each part pixel's band (floor of height / width); ``spectra``
    holds each band's mask spectrum, padded like the view's :class:`~o3dgrasp.heatmaps.
    PartSpectra`, or is None when the view has more than :data:`_MAX_BANDS` bands.
    """

    index: np.ndarray
    levels: np.ndarray
    spectra: list[np.ndarray] | None

    def mask(self, view: View, band: int) -> np.ndarray:
        return view.mask & (self.index == band)


def _height_bands(view: View, spectra: hm.PartSpectra, *, compliance_mm: float) -> _Bands:
    # Narrower than the compliance by a hair, so that two heights of one band are always
    # closer than the compliance, float rounding included.
    width = compliance_mm * (1.0 - 1e-6)
    index = np.where(view.mask, np.floor(view.height_mm.astype(np.float64) / width), 0)
    index = index.astype(np.int64)
    levels = np.unique(index[view.mask])
    if len(levels) > _MAX_BANDS:
        return _Bands(index, levels, None)
    masks = (view.mask & (index == b) for b in levels)
    return _Bands(index, levels, [hm.count_spectrum(m, spectra) for m in masks])


def _contact_counts(
    counts: np.ndarray,
    view: View,
    pads: np.ndarray,
    *,
    compliance_mm: float,
    bands: _Bands,
    spectra: hm.PartSpectra,
) -> None:
    """Turn (P, H, W) per-pad overlap counts into contact counts, in place (exact).

    A pixel touches the pad when its height is within *compliance_mm* of the anchor's.
    With the heights split into bands a little narrower than the compliance, material of
    the anchor's own band always touches and material two or more bands away never
    does, so the contact count is the FFT correlation of the anchor's band alone, except
    where the pad also covers material one band away: only there (the anchors beside a
    step) is the contact gathered directly (:func:`~o3dgrasp.contact.pad_overlaps_at`).
    """
    mask = view.mask
    if bands.spectra is None:  # many bands: gather wherever the pad's box spans a step
        import cv2

        k = pads.shape[-1]
        box = np.ones((k, k), np.uint8)
        h = view.height_mm.astype(np.float32)
        high = cv2.dilate(np.where(mask, h, -np.inf).astype(np.float32), box,
                          borderType=cv2.BORDER_CONSTANT, borderValue=-np.inf)
        low = cv2.erode(np.where(mask, h, np.inf).astype(np.float32), box,
                        borderType=cv2.BORDER_CONSTANT, borderValue=np.inf)
        direct = mask & (high - low > compliance_mm) & (counts.sum(axis=0) > 0)
    else:
        direct = np.zeros(mask.shape, bool)
        for b, band_f in zip(bands.levels, bands.spectra, strict=True):
            here = bands.mask(view, b)
            in_band = hm.correlate_counts(pads, spectra, image=here, image_f=band_f)
            counts[:, here] = in_band[:, here]
            # anchors one band away also see this band's material: decided directly
            beside = mask & (np.abs(bands.index - b) == 1)
            direct |= beside & (in_band > 0).any(axis=0)
    rows, cols = np.nonzero(direct)
    if len(rows):
        exact = pad_overlaps_at(
            mask,
            pads,
            rows=rows,
            cols=cols,
            height_mm=view.height_mm,
            tolerance_mm=compliance_mm,
        )
        counts[:, rows, cols] = exact.T


def term_maxima(maps: Sequence[AngleMaps]) -> dict[str, float]:
    """Each eq. 4 term's maximum over the part pixels of all views and angles.

    H_s is already an absolute score (1 = flat within the compliance), so its "maximum"
    is 1: dividing it by its maximum would make a part that is rough everywhere look
    perfectly smooth somewhere.
    """
    maxima = {}
    for term in ("og", "ow", "cog"):
        angles = (0,) if term == "cog" else None
        peaks = [
            float(np.nanmax(m.raw(term, a)[m.mask]))
            for m in maps
            if m.mask.any()
            for a in (angles or range(m.angles))
        ]
        maxima[term] = max(peaks, default=0.0)
    maxima["s"] = 1.0
    return maxima


def normalise(heatmap: np.ndarray, peak: float) -> np.ndarray:
    """H~ = H / peak (paper eq. 4), NaN as 0; all zeros when the peak is not > 0."""
    if not peak > 0:
        return np.zeros(np.shape(heatmap))
    return np.nan_to_num(np.asarray(heatmap, dtype=np.float64), nan=0.0) / peak


def fuse(
    views: Sequence[View],
    maps: Sequence[AngleMaps],
    *,
    plan: AnglePlan,
    weights: Weights,
) -> tuple[ViewHeatmaps, ...]:
    """Normalise (eq. 4 over all *views* and angles), combine into H_c, keep the best angle.

    Each pixel keeps the angle with the highest H_c among its candidate angles (the first
    on ties; a pixel with none keeps the first angle); the stored maps are gathered at
    that angle, as float32.  The angles are visited one at a time, keeping the running
    best: memory grows with the view, not with the number of angles.
    """
    maxima = term_maxima(maps)
    w = weights.as_dict()
    out = []
    for view, m in zip(views, maps, strict=True):
        shape = view.shape
        best = np.zeros(shape, np.int64)
        best_value = np.full(shape, -np.inf)
        candidates = np.zeros(shape, bool)
        cog = normalise(m.H_cog, maxima["cog"])
        for a in range(m.angles):
            combined = _combined(m, a, cog, maxima=maxima, weights=w)
            if a == 0:
                first = combined
            can = m.candidates(a)
            value = np.where(can, combined, -np.inf)
            better = value > best_value
            best[better] = a
            np.copyto(best_value, value, where=better)
            candidates |= can
        best[~candidates] = 0
        at_best = best[None]
        out.append(
            ViewHeatmaps(
                view=view.name,
                angle_index=best.astype(np.int16),
                H_o=np.take_along_axis(m.H_o, at_best, axis=0)[0],
                H_cog=m.H_cog.astype(np.float32),
                roughness_mm=np.take_along_axis(m.roughness_mm, at_best, axis=0)[0],
                collision=np.take_along_axis(m.collision, at_best, axis=0)[0],
                candidates=candidates,
                cog_normalised=cog.astype(np.float32),
                H_c=np.where(candidates, best_value, first).astype(np.float32),
                angles_deg=np.asarray(plan.angles_deg, np.float64),
                footprint_pixels=m.footprint_pixels,
                valid_pixels=m.valid_pixels,
                compliance_mm=m.compliance_mm,
                maxima=maxima,
                good_anchors=m.good,
            )
        )
    return tuple(out)


def _combined(
    m: AngleMaps, angle: int, cog: np.ndarray, *, maxima: dict, weights: dict
) -> np.ndarray:
    """H_c (eq. 4) at one angle, float64: the weighted sum of the normalised terms."""
    normalised = {t: normalise(m.raw(t, angle), maxima[t]) for t in ("og", "ow", "s")}
    normalised["cog"] = cog
    return sum(weights[t] * normalised[t] for t in TERMS)
