"""A gripper's angle plan: the orientations it is evaluated at (one symmetry period) and
its pads, rims and body rasterised at each, on a view's pixel grid (paper 3.1)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import InvalidInputError
from .body import body_plan
from .pads import Gripper

__all__ = ["DEFAULT_ANGLE_STEP_DEG", "MIN_PAD_PIXELS", "AnglePlan", "angle_plan"]

#: The step between orientations when neither the settings nor the gripper file give one.
DEFAULT_ANGLE_STEP_DEG = 15.0
#: A pad must cover at least this many pixels (a 3 x 3 patch): below, its overlap is a
#: pixel count of one or two and its plane fit has no residual to speak of.
MIN_PAD_PIXELS = 9


@dataclass(frozen=True, slots=True)
class AnglePlan:
    """The angles one gripper is evaluated at, and its pads rasterised at each.

    ``pad_footprints`` is (A, P, k, k) bool: pad p at angle a; ``rim_footprints`` the
    same for each pad's rim (its pixels within the rim width of its outline, at least its
    outermost ring); ``symmetry_deg`` the footprint's rotational symmetry (0: any angle).
    With a body (:func:`~o3dgrasp.gripper.body.body_plan`), ``body_footprints`` (A, E, kb,
    kb) bool and ``body_lower_mm`` (E,) its elements' footprints and lower faces.
    """

    angles_deg: tuple[float, ...]
    symmetry_deg: float
    pad_footprints: np.ndarray
    rim_footprints: np.ndarray
    body_footprints: np.ndarray | None = None
    body_lower_mm: np.ndarray | None = None

    @property
    def footprints(self) -> np.ndarray:
        """(A, k, k) bool: the whole footprint b_g at each angle."""
        return self.pad_footprints.any(axis=1)

    @property
    def footprint_pixels(self) -> np.ndarray:
        """(A,) int64: pixels of b_g at each angle."""
        return self.footprints.sum(axis=(1, 2))

    @property
    def pad_pixels(self) -> np.ndarray:
        """(A, P) int64: pixels of each pad at each angle."""
        return self.pad_footprints.sum(axis=(2, 3))

    @property
    def rim_pixels(self) -> np.ndarray:
        """(A, P) int64: pixels of each pad's rim at each angle."""
        return self.rim_footprints.sum(axis=(2, 3))


def angle_plan(
    gripper: Gripper, *, pixel_size_mm: float, angle_step_deg: float | None = None
) -> AnglePlan:
    """The orientations to try (one symmetry period) and the pads rasterised at each.

    The step is *angle_step_deg*, else the gripper file's ``angle_step``, else
    :data:`DEFAULT_ANGLE_STEP_DEG`.

    Raises
    ------
    InvalidInputError
        A pad covers fewer than :data:`MIN_PAD_PIXELS` pixels at some angle; the message
        names the coarsest pixel size that works.
    """
    step = angle_step_deg or gripper.angle_step_deg or DEFAULT_ANGLE_STEP_DEG
    symmetry = gripper.symmetry_deg()
    angles = gripper.angles_deg(step, symmetry_deg=symmetry)
    px = pixel_size_mm
    _check_plan_fits(gripper, len(angles), pixel_size_mm=px)
    pads = np.stack([gripper.pad_footprints(px, a) for a in angles])
    fewest = _fewest_pad_pixels(pads)
    if fewest.min() < MIN_PAD_PIXELS:
        i = int(np.argmin(fewest))
        raise InvalidInputError(
            f"{gripper.path}: at {px:g} mm pixels pad {i + 1} of {gripper.name} covers "
            f"{int(fewest[i])} pixels, too few for its overlap and smoothness (at least "
            f"{MIN_PAD_PIXELS}): use --pixel-size {_coarsest_pixel(gripper, angles):g} or less"
        )
    body = body_plan(gripper.body, angles, pixel_size_mm=px, floor_mm=gripper.compliance_mm)
    return AnglePlan(angles, symmetry, pads, _rims(pads, gripper.rim_width_mm / px), **body)


#: Bytes per footprint cell of an angle plan: each pad's and its rim's raster, the erosion's
#: two temporaries, the stacking copy.
_PLAN_BYTES_PER_CELL = 5


def _check_plan_fits(gripper: Gripper, angles: int, *, pixel_size_mm: float) -> None:
    """Refuse a plan whose rasters would not fit in memory (a huge gripper at a fine pixel),
    before any is made: one line with the estimate, the memory available and the pixel
    size that fits."""
    from .._memory import MEMORY_SHARE, available_memory_bytes, check_fits

    need = _plan_bytes(gripper, angles, pixel_size_mm)
    have = MEMORY_SHARE * available_memory_bytes()
    fits = math.ceil(pixel_size_mm * math.sqrt(need / have) * 10) / 10
    while need > have and _plan_bytes(gripper, angles, fits) > have:
        fits = round(fits + 0.1, 1)  # the estimate is about 1 / pixel², a step or two off
    check_fits(
        need,
        what=(
            f"{gripper.path}: the footprints of {gripper.name} ({2 * gripper.radius_mm:g} mm "
            f"across) at {angles} angle{'s' if angles != 1 else ''} and {pixel_size_mm:g} mm pixels"
        ),
        hint=f"use --pixel-size {fits:g} or more",
    )


def _plan_bytes(gripper: Gripper, angles: int, pixel_size_mm: float) -> int:
    """The bytes the rasters of an angle plan take at *pixel_size_mm*."""
    side = 2 * gripper.kernel_half_size(pixel_size_mm) + 1
    cells = angles * gripper.pad_count * side * side
    if gripper.body:  # every element's footprint at every angle, on the largest's grid
        reach = max(e.radius_mm for e in gripper.body)
        kb = 2 * (math.ceil(reach / pixel_size_mm) + 1) + 1
        cells += angles * len(gripper.body) * kb * kb
    return _PLAN_BYTES_PER_CELL * cells


def _rims(pad_footprints: np.ndarray, width_px: float) -> np.ndarray:
    """The rim of every pad footprint (..., k, k): its pixels within *width_px* of outside."""
    import cv2

    r = max(1, round(width_px))
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    flat = pad_footprints.reshape(-1, *pad_footprints.shape[-2:])
    inner = np.stack(
        [cv2.erode(f.astype(np.uint8), disc, borderType=cv2.BORDER_CONSTANT, borderValue=0)
         for f in flat]
    ).astype(bool)
    return (flat & ~inner).reshape(pad_footprints.shape)


def _fewest_pad_pixels(pad_footprints: np.ndarray) -> np.ndarray:
    """(P,) pixels of each pad at its worst angle, from (A, P, k, k) footprints."""
    return pad_footprints.sum(axis=(2, 3)).min(axis=0)


def _coarsest_pixel(gripper: Gripper, angles: tuple[float, ...]) -> float:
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
