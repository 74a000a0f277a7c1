"""The result types of a run, which every output (JSON, PNG, recording) reads.

Everything here is plain data: frozen dataclasses of numpy arrays on a view's image grid
(row, col), lengths in mm in the part file's object frame.  The steps that fill them are
:mod:`~o3dgrasp.fusion` (:class:`ViewHeatmaps`), :mod:`~o3dgrasp.grasps` (:class:`CellPicks`,
:class:`Grasp`) and :mod:`~o3dgrasp.pipeline` (:class:`GripperResult`, :class:`GraspResult`).

Names: each heatmap has one name, the paper's, everywhere (attributes, recording entities,
lab keys): ``H_o`` (overlap, pixels), ``H_og``/``H_ow`` (overlap over the gripper's and the
workpiece's pixels), ``H_cog`` (eq. 3, mm), ``H_s`` (smoothness score) and ``H_c`` (eq. 4).
The eq. 4 terms are keyed as :class:`~o3dgrasp.settings.Weights` keys them (:data:`TERMS`):
the weight ``og`` multiplies H~_og, and so on.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from ..gripper import Gripper
    from ..part import Part
    from ..projection import View
    from ..settings import Settings

__all__ = [
    "TERMS",
    "CellPicks",
    "GoodAnchors",
    "Grasp",
    "GraspResult",
    "GripperResult",
    "Normalised",
    "ViewHeatmaps",
    "heatmap_name",
]

#: The terms of eq. 4, in its order, keyed like :class:`~o3dgrasp.settings.Weights`.
TERMS = ("og", "ow", "cog", "s")


def heatmap_name(term: str) -> str:
    """The heatmap of an eq. 4 term: ``"og"`` -> ``"H_og"``."""
    return f"H_{term}"


class Normalised:
    """The normalised heatmaps H~ of eq. 4, each (H, W) float32 in [0, 1], keyed by term.

    A view of one :class:`ViewHeatmaps`: H~_og, H~_ow and H~_s are derived from it when
    asked for (one pass over the view each), H~_cog is stored there.
    """

    __slots__ = ("_maps",)

    def __init__(self, maps: ViewHeatmaps) -> None:
        self._maps = maps

    @property
    def og(self) -> np.ndarray:
        return self._maps._scaled(self._maps._over_footprint(), "og")

    @property
    def ow(self) -> np.ndarray:
        return self._maps._scaled(self._maps._over_view(), "ow")

    @property
    def cog(self) -> np.ndarray:
        return self._maps.cog_normalised

    @property
    def s(self) -> np.ndarray:
        return self._maps._scaled(self._maps._smoothness(), "s")

    def __getitem__(self, term: str) -> np.ndarray:
        if term not in TERMS:
            raise KeyError(term)
        return getattr(self, term)


@dataclass(frozen=True, slots=True)
class GoodAnchors:
    """Where a grasp keeps its overlap threshold and is collision-free, per angle and pad.

    ``bits`` (B, H, W) uint8 holds one bit per (angle a, pad p), bit ``i = a * pads + p``
    in byte ``i // 8`` at bit ``i % 8``: set at pixel (r, c) when, with the TCP there at
    angle index a, the anchor is on the part, nothing collides (pads and body) and pad p
    meets its threshold.  A switchable gripper has one bit per pad (its
    ``pad_min_overlap``); any other gripper one bit for its whole footprint (covered to
    at least ``1 - max_open_fraction``: fully, by default).  Filled by
    :func:`~o3dgrasp.fusion.angle_maps`, read by :mod:`~o3dgrasp.tolerance`.
    """

    bits: np.ndarray
    angles: int
    pads: int

    def at(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """(n, A, P) bool: every bit at the pixels (rows, cols)."""
        count = self.angles * self.pads
        flat = np.unpackbits(self.bits[:, rows, cols], axis=0, count=count, bitorder="little")
        return flat.T.reshape(len(rows), self.angles, self.pads).astype(bool)

    def layer(self, angle: int, pad: int) -> np.ndarray:
        """(H, W) bool: where pad *pad* meets its threshold at angle index *angle* (and
        nothing collides)."""
        i = angle * self.pads + pad
        return np.bitwise_and(self.bits[i // 8], np.uint8(1 << (i % 8))) != 0


@dataclass(frozen=True, slots=True)
class ViewHeatmaps:
    """One gripper's heatmaps on one view's grid, all (H, W), at each pixel's best angle.

    The footprint is evaluated at every angle of one symmetry period; each pixel keeps the
    angle with the highest H_c among those without collision (``angle_deg``/``angle_index``)
    and every map holds its value at that angle.  The maps that follow from others by a
    division (H_og, H_ow, H_s and the normalised H~) are derived when asked for, exactly
    as the fusion computed them; the others are stored.

    Attributes
    ----------
    angle_index : (H, W) int16
        Each pixel's angle, an index into ``angles_deg``; ``angle_deg`` (H, W) float32 is
        the angle itself.
    H_o : (H, W) float32
        Overlap in pixels (switched-on pads only, for a switchable gripper): exact counts.
    H_og, H_ow : (H, W) float32
        H_o over the footprint's pixels (at the pixel's angle) and over the view's valid
        pixels.
    H_cog : (H, W) float32
        Eq. 3 in mm: the largest distance to the centre of gravity minus the distance.
    roughness_mm : (H, W) float32
        The raw smoothness measure under the footprint.
    H_s : (H, W) float32
        Smoothness score in [0, 1] (1: flat within the gripper's compliance).
    collision, candidates : (H, W) bool
        Collision at the kept angle; pixels that may become grasps (anchor on the part
        and, at some angle, no collision and material under the footprint).
    normalised : Normalised
        H~_og, H~_ow, H~_cog, H~_s: each divided by its maximum over the part pixels of
        all kept views and angles (``maxima``; H~_s = H_s).
    H_c : (H, W) float32
        The combined heatmap, eq. 4.
    good_anchors : GoodAnchors or None
        Per angle, where a grasp keeps its overlap threshold (for the pose tolerance).
    angles_deg, footprint_pixels : (A,) float
        The plan's angles and the footprint's pixels at each.
    valid_pixels : int
        The view's part pixels.
    compliance_mm : float
        The gripper's compliance (H_s is 0 at this roughness).
    maxima : dict
        Each eq. 4 term's maximum (``og``, ``ow``, ``cog``, ``s``).
    """

    view: str
    angle_index: np.ndarray
    H_o: np.ndarray
    H_cog: np.ndarray
    roughness_mm: np.ndarray
    collision: np.ndarray
    candidates: np.ndarray
    cog_normalised: np.ndarray
    H_c: np.ndarray
    angles_deg: np.ndarray
    footprint_pixels: np.ndarray
    valid_pixels: int
    compliance_mm: float
    maxima: dict
    good_anchors: GoodAnchors | None = None

    @property
    def angle_deg(self) -> np.ndarray:
        return np.asarray(self.angles_deg, np.float32)[self.angle_index]

    @property
    def H_og(self) -> np.ndarray:
        return self._over_footprint().astype(np.float32)

    @property
    def H_ow(self) -> np.ndarray:
        return self._over_view().astype(np.float32)

    @property
    def H_s(self) -> np.ndarray:
        return self._smoothness().astype(np.float32)

    @property
    def normalised(self) -> Normalised:
        return Normalised(self)

    def raw(self, term: str) -> np.ndarray:
        """The un-normalised heatmap of an eq. 4 term (``"og"`` -> :attr:`H_og`)."""
        if term not in TERMS:
            raise KeyError(term)
        return getattr(self, heatmap_name(term))

    # float64, as the fusion computed them
    def _over_footprint(self) -> np.ndarray:
        counts = np.asarray(self.footprint_pixels, np.float64)[self.angle_index]
        return self.H_o.astype(np.float64) / counts

    def _over_view(self) -> np.ndarray:
        return self.H_o.astype(np.float64) / max(self.valid_pixels, 1)

    def _smoothness(self) -> np.ndarray:
        from ..heatmaps import smoothness_score

        return smoothness_score(self.roughness_mm, compliance_mm=self.compliance_mm)

    def _scaled(self, raw: np.ndarray, term: str) -> np.ndarray:
        peak = self.maxima[term]
        if not peak > 0:
            return np.zeros(raw.shape, np.float32)
        return (raw / peak).astype(np.float32)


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
class Grasp:
    """One grasp: where the TCP goes and how it is oriented, in the object frame (mm).

    The attribute names are the JSON document's (docs/formats.md).

    Attributes
    ----------
    rank : int
        1 = best, among the grasps of the same gripper.
    score : float
        The combined heatmap H_c at the grasp pixel.
    view : str
        The view the grasp was found in.
    pixel : (int, int)
        (row, col) of the grasp pixel in that view.
    object_from_tcp : (4, 4) float64
        T_o^g: TCP frame in the object frame; z = approach (into the part), x = the
        view's image x axis made orthogonal to z; translation = contact point, mm.
    overlap_gripper, overlap_workpiece : float
        H_og, H_ow at the grasp (exact pixel counts over the footprint's and the view's).
    cog, smoothness : float
        H~_cog, H~_s at the grasp.
    roughness_mm : float
        The raw smoothness measure (RMS plane residual, or the paper's mean difference).
    angle_deg : float
        Rotation of the TCP x axis about the approach axis from the view's image x axis,
        the gripper's best orientation at this pixel.
    pad_overlaps : tuple of float
        Per pad, the fraction of its area in contact: over material within the gripper's
        compliance of the contact point's height.
    pads_on : tuple of bool
        Per pad, whether it should be switched on (``pad_overlaps >= pad_min_overlap``).
    sealed : tuple of bool or None
        Per pad, whether it seals (vacuum pads); None for a magnet.
    holding_force_n : float
        The force of the working, sealed pads (see :mod:`o3dgrasp.holding`).
    safety_factor, peel_safety : float or None
        Force over the load, and the peel moment's safety; None when the part's mass is
        unknown.
    holds : bool or None
        Some working pad seals and both safety factors reach ``min_safety``; None when the
        mass is unknown and some pad seals (whether it holds cannot be judged).
    tolerance_mm : float or None
        The largest in-plane TCP offset, any direction, that keeps the overlap threshold
        and no collision (:mod:`~o3dgrasp.tolerance`); None when it was not computed.
    tolerance_deg : float or None
        The same for a rotation about the approach axis, either way; None for a footprint
        that is a circle about the TCP (``symmetry_deg`` 0: any rotation is the same).
    """

    rank: int
    score: float
    view: str
    pixel: tuple[int, int]
    object_from_tcp: np.ndarray
    overlap_gripper: float
    overlap_workpiece: float
    cog: float
    smoothness: float
    roughness_mm: float
    angle_deg: float = 0.0
    pad_overlaps: tuple[float, ...] = ()
    pads_on: tuple[bool, ...] = ()
    sealed: tuple[bool | None, ...] = ()
    holding_force_n: float = float("nan")
    safety_factor: float | None = None
    peel_safety: float | None = None
    holds: bool | None = None
    tolerance_mm: float | None = None
    tolerance_deg: float | None = None

    @property
    def position_mm(self) -> np.ndarray:
        return self.object_from_tcp[:3, 3]

    @property
    def approach(self) -> np.ndarray:
        return self.object_from_tcp[:3, 2]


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

    def heatmaps_of(self, view: str) -> ViewHeatmaps:
        """The heatmaps in the view named *view*; KeyError if the view was not kept."""
        for m in self.heatmaps:
            if m.view == view:
                return m
        raise KeyError(view)


@dataclass(frozen=True, slots=True)
class GraspResult:
    """Everything a run produced; ``grippers`` is sorted best first."""

    part: Part
    settings: Settings
    views: tuple[View, ...]
    grippers: tuple[GripperResult, ...]
    timings_s: dict[str, float]
    part_mass_kg: float | None
    part_weight_n: float | None

    @property
    def selected(self) -> GripperResult:
        return self.grippers[0]

    def view(self, name: str) -> View:
        """The projection named *name* (``"+z"`` …); KeyError if there is none."""
        for v in self.views:
            if v.name == name:
                return v
        raise KeyError(name)
