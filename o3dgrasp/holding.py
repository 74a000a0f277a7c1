"""Seal, holding force, peel and safety of grasps against the part's weight (beyond the paper).

A grasp holds when its working pads seal, their force carries the part's weight (with the
robot's acceleration) with the safety factor, and the weight's moment about the contact's
edge does not peel it off (docs/method.md, "Holding").

- **Contact** (:mod:`~o3dgrasp.contact`): material within the gripper's compliance of the
  contact point's height.
- **Seal and force**: the gripper's kind (:mod:`~o3dgrasp.gripper.kinds`) decides: a
  vacuum pad seals when its open (uncovered) fraction is at most the gripper's
  ``max_open_fraction`` and, for a rigid cup (``seal = "rim"``), its whole rim is in
  contact, and then pulls vacuum x contact area x (1 - open_derating x open fraction); a
  magnet pulls its rated holding pressure x contact area.  A pad that does not seal holds
  nothing.  Each pad is taken to have its own vacuum (an ejector or a check valve per
  cup): a leaking pad does not drain the others.
- **Peel**: the load W at the centre of gravity, a horizontal distance d from the
  contact's centroid, turns the part about the contact's edge on its side, r from the
  centroid; the pads resist with F r, so ``peel_safety = F r / (W d)``.
- **Mass**: unknown for an open mesh or a scan without a given mass; then no safety is
  judged (NaN), and only a grasp none of whose working pads seals is known not to hold.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np

from .contact import Contact
from .errors import InvalidInputError
from .gripper import Gripper
from .part import Part
from .settings import Settings

__all__ = [
    "GRAVITY_M_S2",
    "HOLDS",
    "HOLDS_NOT",
    "HOLDS_UNKNOWN",
    "Holding",
    "Load",
    "check_mass_for_safety",
    "holding",
    "part_load",
    "part_mass_kg",
    "safety_factor",
]

logger = logging.getLogger(__name__)

GRAVITY_M_S2 = 9.80665
#: The values of :attr:`Holding.holds`.
HOLDS, HOLDS_NOT, HOLDS_UNKNOWN = 1, 0, -1


@dataclass(frozen=True, slots=True)
class Load:
    """What a grasp must hold: the part's mass (None: unknown) at its centre of gravity
    (object frame, mm), and the run's requirements."""

    mass_kg: float | None
    center_of_gravity_mm: np.ndarray
    accel_m_s2: float
    min_safety: float

    @property
    def weight_n(self) -> float | None:
        return None if self.mass_kg is None else self.mass_kg * GRAVITY_M_S2

    @property
    def load_n(self) -> float | None:
        """The weight with the robot's acceleration on top."""
        w = self.weight_n
        return None if w is None else w * (1.0 + self.accel_m_s2 / GRAVITY_M_S2)


@dataclass(frozen=True, slots=True)
class Holding:
    """The holding of n grasps of one gripper with P pads.

    ``pad_fractions`` (n, P): each pad's area in contact; ``pads_on`` (n, P): pads with
    at least ``pad_min_overlap`` in contact (the ones a switchable gripper switches on);
    ``sealed`` (n, P) bool, None for a magnet; ``force_n`` (n,); ``safety`` and
    ``peel_safety`` (n,), NaN when the mass is unknown; ``holds`` (n,) int8:
    :data:`HOLDS`, :data:`HOLDS_NOT` or :data:`HOLDS_UNKNOWN`.
    """

    pad_fractions: np.ndarray
    pads_on: np.ndarray
    sealed: np.ndarray | None
    force_n: np.ndarray
    safety: np.ndarray
    peel_safety: np.ndarray
    holds: np.ndarray


def part_load(part: Part, settings: Settings) -> Load:
    """The part's :class:`Load` under *settings* (mass from the settings or the volume).

    An unknown mass is logged as a warning: grasps are then ranked by score alone.
    """
    mass = part_mass_kg(part, density_g_cm3=settings.density_g_cm3, mass_kg=settings.mass_kg)
    if mass is None:
        logger.warning(
            "%s: the mesh is not closed, so the part's mass is unknown: grasps are ranked by "
            "score and whether they hold is not judged; give --mass KG (or --density with a "
            "closed mesh) for the safety factors",
            part.path,
        )
    return Load(
        mass_kg=mass,
        center_of_gravity_mm=part.center_of_gravity_mm,
        accel_m_s2=settings.accel_m_s2,
        min_safety=settings.min_safety,
    )


def holding(
    gripper: Gripper,
    contact: Contact,
    plan_pixels: tuple[np.ndarray, np.ndarray],
    *,
    cog_offset_px: np.ndarray,
    pixel_size_mm: float,
    load: Load,
) -> Holding:
    """Seal, force, peel and safety of n grasps whose pads touch *contact*.

    Parameters
    ----------
    contact : Contact
        From :func:`~o3dgrasp.contact.contact_at` with the pads' rims and ``towards`` the
        unit direction of *cog_offset_px*.
    plan_pixels : ((n, P), (n, P)) int
        Each grasp's pad and rim sizes in pixels at its angle.
    cog_offset_px : (n, 2) float
        The centre of gravity's (row, col) offset from each anchor, in pixels of the view
        (the horizontal plane when the approach is vertical).
    """
    pad_px, rim_px = plan_pixels
    px = pixel_size_mm
    fraction = contact.pixels / np.maximum(pad_px, 1)
    on = fraction >= gripper.pad_min_overlap - 1e-9
    working = on if gripper.switchable else np.ones_like(on)
    area_mm2 = contact.pixels * px * px
    sealed, pad_force = gripper.kind.pad_holding(
        gripper,
        area_mm2=area_mm2,
        open_fraction=1.0 - fraction,
        rim_whole=contact.rim_pixels >= rim_px,
    )
    active = working & (contact.pixels > 0 if sealed is None else sealed)
    force = (pad_force * active).sum(axis=1)
    peel_lever = _peel_levers(contact, active, cog_offset_px=cog_offset_px, pixel_size_mm=px)
    any_active = active.any(axis=1)
    load_n = load.load_n
    if load_n is None:
        nan = np.full(len(force), np.nan)
        holds = np.where(any_active, HOLDS_UNKNOWN, HOLDS_NOT).astype(np.int8)
        return Holding(fraction, on, sealed, force, nan, nan.copy(), holds)
    safety = safety_factor(force, load.weight_n, accel_m_s2=load.accel_m_s2)
    peel = force * peel_lever / load_n if load_n > 0 else np.full(len(force), np.inf)
    ok = any_active & (safety >= load.min_safety) & (peel >= load.min_safety)
    holds = np.where(ok, HOLDS, HOLDS_NOT).astype(np.int8)
    return Holding(fraction, on, sealed, force, safety, peel, holds)


def _peel_levers(
    contact: Contact, active: np.ndarray, *, cog_offset_px: np.ndarray, pixel_size_mm: float
) -> np.ndarray:
    """r / d per grasp (n,): the contact's reach towards the centre of gravity over the
    centre of gravity's horizontal distance from the contact's centroid.

    r is measured from the centroid of the active pads' contact to its edge (half a pixel
    beyond the outermost contact pixel's centre) along the direction to the centre of
    gravity; d, known to about a pixel, is at least half a pixel.  0 without contact.
    """
    px = pixel_size_mm
    count = (contact.pixels * active).sum(axis=1)
    centroid = (contact.offset_sum * active[..., None]).sum(axis=1) / np.maximum(count, 1)[:, None]
    to_cog = cog_offset_px - centroid
    d_mm = np.maximum(np.hypot(to_cog[:, 0], to_cog[:, 1]) * px, 0.5 * px)
    norm = np.hypot(cog_offset_px[:, 0], cog_offset_px[:, 1])
    towards = cog_offset_px / np.where(norm > 0, norm, 1.0)[:, None]
    reach = np.where(active, contact.reach, -np.inf).max(axis=1, initial=-np.inf)
    r_mm = (reach - (centroid * towards).sum(axis=1)) * px + 0.5 * px
    return np.where(count > 0, np.maximum(r_mm, 0.0), 0.0) / d_mm


def check_mass_for_safety(part: Part, settings: Settings, *, min_safety: float | None) -> None:
    """Refuse a required safety factor (*min_safety*, as the user gave it) that cannot be
    checked because the part's mass is unknown."""
    if min_safety is None:
        return
    if part_mass_kg(part, density_g_cm3=settings.density_g_cm3, mass_kg=settings.mass_kg) is None:
        raise InvalidInputError(
            f"{part.path}: --min-safety {min_safety:g} cannot be checked: the mesh is not "
            "closed, so the part's mass is unknown; give --mass KG"
        )


def part_mass_kg(part: Part, *, density_g_cm3: float, mass_kg: float | None = None) -> float | None:
    """The part's mass: *mass_kg* if given, else its closed volume times *density_g_cm3*;
    None for an open mesh (a surface or a scan has no volume)."""
    if mass_kg is not None:
        return float(mass_kg)
    if part.volume_mm3 is None:
        return None
    return part.volume_mm3 * 1e-3 * density_g_cm3 * 1e-3  # mm3 -> cm3, g -> kg


def safety_factor(force_n: np.ndarray, weight_n: float, *, accel_m_s2: float) -> np.ndarray:
    """force / (weight x (1 + accel / g)); infinite for a weightless part."""
    load = weight_n * (1.0 + accel_m_s2 / GRAVITY_M_S2)
    with np.errstate(divide="ignore"):
        return (
            np.asarray(force_n, dtype=np.float64) / load
            if load > 0
            else np.full_like(force_n, np.inf)
        )
