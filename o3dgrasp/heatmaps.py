"""Per-pixel grasp heatmaps of one depth projection of a part (Khalid et al. 2021).

Every function here works on one *view*: an orthographic projection of the part onto a view
plane, sampled on a regular pixel grid.  A view is

``mask : (H, W) bool``
    True where the part is.
``height_mm : (H, W) float32``
    Height of the part's surface towards the viewer, in mm, NaN where ``mask`` is False.

Images are indexed ``(row, col)``; pixel ``(r, c)`` has its centre at
``x = (c + 0.5) * pixel_size_mm``, ``y = (r + 0.5) * pixel_size_mm`` in the view plane.

A gripper contact surface is a ``footprint : (kh, kw) bool`` with odd ``kh`` and ``kw``; its
centre element ``(kh // 2, kw // 2)`` is the anchor (the tool centre point), and element
``(i, j)`` lies at offset ``dx_mm = (j - kw // 2) * pixel_size_mm``,
``dy_mm = (i - kh // 2) * pixel_size_mm`` from it.  Each heatmap value belongs to the anchor
pixel: it describes the gripper placed with its tool centre point on that pixel.

"Correlation" always means ``out[r, c] = sum_ij img[r + i - kh//2, c + j - kw//2] * k[i, j]``
with ``img = 0`` outside the image and ``out`` the same shape as ``img``: the convention of
``cv2.filter2D`` and ``cv2.dilate`` (no kernel flip).

Sums over the footprint are computed by FFT correlation (:mod:`~o3dgrasp.spectra`, whose
names this module also offers): the part's spectra (:func:`part_spectra`) are computed once
per view and reused for every footprint.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from . import _checks
from .errors import InvalidInputError
from .spectra import (
    PartSpectra,
    _check_view,
    _inverse_crop,
    _kernel_spectra,
    correlate_counts,
    correlate_spectrum,
    count_spectrum,
    part_spectra,
)

__all__ = [
    "PartSpectra",
    "cog_heatmap",
    "collision_mask",
    "correlate_counts",
    "correlate_spectrum",
    "count_spectrum",
    "moment_pixel_mm",
    "overlap_counts",
    "paper_roughness",
    "part_spectra",
    "pixel_centroid_xy_mm",
    "plane_residual_rms",
    "smoothness_score",
]

# Heights closer than this count as equal in collision_mask: float32 rounding of heights of a
# few hundred mm is ~1e-5 mm, so a flat surface must never collide with itself.
_COLLISION_TOL_MM = 1e-4


# --------------------------------------------------------------------------------------------
# Validation helpers
# --------------------------------------------------------------------------------------------


def _check_footprint(footprint: np.ndarray) -> np.ndarray:
    """Return ``footprint`` as a 2-D bool array with odd sides, or raise."""
    footprint = np.asarray(footprint)
    if footprint.ndim != 2:
        raise InvalidInputError(f"footprint must be a 2-D array, got shape {footprint.shape}")
    kh, kw = footprint.shape
    if kh % 2 == 0 or kw % 2 == 0:
        raise InvalidInputError(f"footprint sides must be odd, got shape {footprint.shape}")
    return footprint.astype(bool, copy=False)


def _check_pixel_size(pixel_size_mm: float) -> float:
    return _checks.positive("pixel_size_mm", pixel_size_mm)


# --------------------------------------------------------------------------------------------
# Overlap and flatness (FFT moments)
# --------------------------------------------------------------------------------------------


def _check_footprint_for(spectra: PartSpectra, footprint: np.ndarray) -> np.ndarray:
    footprint = _check_footprint(footprint)
    kh_max, kw_max = spectra.max_kernel_shape
    if footprint.shape[0] > kh_max or footprint.shape[1] > kw_max:
        raise InvalidInputError(
            f"footprint shape {footprint.shape} exceeds max_kernel_shape {spectra.max_kernel_shape}"
        )
    return footprint


def overlap_counts(spectra: PartSpectra, footprint: np.ndarray) -> np.ndarray:
    """Number of mask pixels under the footprint for every anchor pixel (H_o, paper eq. 2).

    Parameters
    ----------
    spectra : PartSpectra
        The view's spectra.
    footprint : (kh, kw) bool
        Contact surface, odd sides, no larger than ``spectra.max_kernel_shape``.

    Returns
    -------
    (H, W) float32
        Exact non-negative integers (:func:`correlate_counts`).
    """
    footprint = _check_footprint_for(spectra, footprint)
    return correlate_counts(footprint.astype(np.float32), spectra)


def _check_moment_range(kernels: np.ndarray) -> None:
    """Raise if n * Sxx could reach 2**53, beyond which the integer moments are not exact."""
    n_max = kernels[0].sum()
    if n_max * max(kernels[3].sum(), kernels[5].sum()) >= _MOMENT_LIMIT:
        raise InvalidInputError(
            f"footprint of shape {kernels.shape[1:]} is too large for exact plane moments"
        )


_MOMENT_LIMIT = 2.0**53


def plane_moment_pixel_mm(footprint: np.ndarray, *, pixel_size_mm: float) -> float | None:
    """The pixel size (mm, rounded up to 0.1) at which *footprint*'s plane moments are exact,
    or None if they are at *pixel_size_mm* already (:func:`plane_residual_rms`).

    The moment n * Sxx grows with the sixth power of the footprint's size in pixels, so a
    pad too large for exact moments fits at a coarser pixel.
    """
    moment = _plane_moment(footprint)
    if moment < _MOMENT_LIMIT:
        return None
    return _moment_pixel_mm(moment, pixel_size_mm)


def moment_pixel_mm(footprint: np.ndarray, *, pixel_size_mm: float) -> float:
    """The finest pixel (mm, rounded up to 0.1) at which the plane moments of the shape
    *footprint* (rasterised at *pixel_size_mm*) are exact, whether or not they are here."""
    return _moment_pixel_mm(_plane_moment(footprint), pixel_size_mm)


def _plane_moment(footprint: np.ndarray) -> float:
    """n * max(Sxx, Syy) of a footprint, in its pixels (what must stay below 2**53)."""
    footprint = _check_footprint(footprint)
    kh, kw = footprint.shape
    di, dj = np.mgrid[-(kh // 2) : kh // 2 + 1, -(kw // 2) : kw // 2 + 1].astype(np.float64)
    n = float(footprint.sum())
    return n * max(float((footprint * dj * dj).sum()), float((footprint * di * di).sum()))


def _moment_pixel_mm(moment: float, pixel_size_mm: float) -> float:
    needed = pixel_size_mm * (moment / _MOMENT_LIMIT) ** (1 / 6) * 1.02
    return math.ceil(needed * 10.0) / 10.0


def _two_product(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Exact product ``a * b = hi + lo`` of float64 arrays (Dekker's algorithm)."""
    hi = a * b
    split = 134217729.0  # 2**27 + 1
    t = split * a
    a_hi = t - (t - a)
    a_lo = a - a_hi
    t = split * b
    b_hi = t - (t - b)
    b_lo = b - b_hi
    lo = ((a_hi * b_hi - hi) + a_hi * b_lo + a_lo * b_hi) + a_lo * b_lo
    return hi, lo


def _exact_det2(mxx: np.ndarray, mxy: np.ndarray, myy: np.ndarray) -> np.ndarray:
    """``mxx * myy - mxy**2`` for integer-valued float64 arrays below 2**53 in magnitude.

    The products are formed exactly (as hi + lo pairs), so the result is 0 exactly when the
    determinant is 0 and is otherwise correctly signed and accurate to rounding.
    """
    p_hi, p_lo = _two_product(mxx, myy)
    q_hi, q_lo = _two_product(mxy, mxy)
    # p_hi - q_hi is exact when the two are close (Sterbenz) and p_lo - q_lo is a difference
    # of integers below 2**53, hence exact: only the final sum rounds.
    return (p_hi - q_hi) + (p_lo - q_lo)


def plane_residual_rms(
    spectra: PartSpectra, footprint: np.ndarray, *, pixel_size_mm: float
) -> np.ndarray:
    """RMS residual of a least-squares plane through the heights under the footprint.

    For every anchor pixel the plane ``z = a + b*dx + c*dy`` is fitted to the heights of the
    mask pixels under the footprint and ``sqrt(RSS / n)`` is returned, ``n`` the number of those
    pixels.  The fit's residual is unique even when the points do not fix a plane (one pixel,
    pixels on a line): those anchors get the minimum-norm (pseudo-inverse) fit's residual.

    Parameters
    ----------
    spectra : PartSpectra
        The view's spectra.
    footprint : (kh, kw) bool
        Contact surface, odd sides, no larger than ``spectra.max_kernel_shape``.
    pixel_size_mm : float
        Pixel size (mm), > 0.  The residual does not depend on it (scaling ``dx`` and ``dy``
        only rescales ``b`` and ``c``); it is checked and kept for symmetry with the callers.

    Returns
    -------
    (H, W) float64
        RMS residual (mm), NaN where no mask pixel lies under the footprint.  FFT round-off
        leaves a noise floor on perfect planes of a few 1e-8 times the largest
        ``|height - z0_mm|`` in the view (2e-6 mm for a plane spanning 110 mm of height).

    Notes
    -----
    Every sum is an FFT correlation: ``g, g*dx, g*dy, g*dx^2, g*dx*dy, g*dy^2`` against the
    mask, ``g, g*dx, g*dy`` against ``z`` and ``g`` against ``z^2`` (``g`` the footprint).  The
    offsets are taken in pixels, so the mask-only moments are integers and are rounded to be
    exact; the plane is then solved in centred form, where the 2x2 slope system
    ``M = n * scatter(dx, dy)`` is an exact integer matrix whose determinant (computed
    exactly) is zero exactly when the pixels are collinear; there the pseudo-inverse of M is
    used, which gives the (unique) least-squares residual.
    """
    _check_pixel_size(pixel_size_mm)
    footprint = _check_footprint_for(spectra, footprint)
    if spectra.mask_f is None:
        raise InvalidInputError("plane_residual_rms needs spectra built with moments=True")
    kh, kw = footprint.shape
    g = footprint.astype(np.float64)
    # Integer offsets in pixels (see pixel_size_mm above): the mask moments become integers.
    di, dj = np.mgrid[-(kh // 2) : kh // 2 + 1, -(kw // 2) : kw // 2 + 1].astype(np.float64)
    kernels = np.stack([g, g * dj, g * di, g * dj * dj, g * dj * di, g * di * di])
    _check_moment_range(kernels)
    kf = _kernel_spectra(kernels, spectra)
    products = np.concatenate(
        [
            spectra.mask_f * kf,  # n, Sx, Sy, Sxx, Sxy, Syy
            spectra.z_f * kf[:3],  # Sz, Sxz, Syz
            spectra.z2_f * kf[:1],  # Szz
        ]
    )
    sums = _inverse_crop(products, spectra, (kh, kw))

    # The mask moments are integers (offsets in pixels) up to ~1e-9 round-off: rounding makes
    # them exact, so singular systems (one pixel, collinear pixels) are recognised exactly.
    n, sx, sy, sxx, sxy, syy = np.rint(sums[:6]).astype(np.int64)
    sz, sxz, syz, szz = sums[6:]

    # Centred form, every sum scaled by n to stay integer: M = [[mxx, mxy], [mxy, myy]] is n
    # times the scatter matrix of the offsets, (cx, cy) n times their scatter with z, czz n
    # times the scatter of z.  Then n * RSS = czz - c^T M^+ c (M^+ the pseudo-inverse).
    # int64 keeps mxx, mxy, myy exact; _check_moment_range keeps them below 2**53, i.e. exact
    # in float64 as well.
    mxx = (n * sxx - sx * sx).astype(np.float64)
    mxy = (n * sxy - sx * sy).astype(np.float64)
    myy = (n * syy - sy * sy).astype(np.float64)
    nf = n.astype(np.float64)
    cx = nf * sxz - sx * sz
    cy = nf * syz - sy * sz
    czz = nf * szz - sz * sz

    # c^T M^+ c: with the adjugate where M is regular; M = trace * u u^T where it has rank 1,
    # so M^+ = M / trace**2; 0 where M = 0 (n <= 1).
    det = _exact_det2(mxx, mxy, myy)  # exactly 0 iff the pixels are collinear (or n <= 1)
    trace = mxx + myy
    with np.errstate(divide="ignore", invalid="ignore"):
        regular = (myy * cx * cx - 2.0 * mxy * cx * cy + mxx * cy * cy) / det
        rank1 = (mxx * cx * cx + 2.0 * mxy * cx * cy + myy * cy * cy) / (trace * trace)
        explained = np.where(det > 0, regular, np.where(trace > 0, rank1, 0.0))
        rss_n = np.maximum(czz - explained, 0.0)  # round-off can push it slightly below 0
    # With as many pixels as the fit has free parameters (1 or 2 pixels, 3 not collinear) the
    # plane passes through every pixel: set RSS to exactly 0, as sqrt would blow the round-off
    # of czz - explained (~1e-13) up to ~1e-7 mm.
    rss_n[(n <= 2) | ((n == 3) & (det > 0))] = 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        rms = np.sqrt(rss_n) / nf  # sqrt(RSS / n) = sqrt(n * RSS) / n
    rms[n <= 0] = np.nan
    return rms


# --------------------------------------------------------------------------------------------
# Direct (shift-and-accumulate) filters
# --------------------------------------------------------------------------------------------


def paper_roughness(mask: np.ndarray, height_mm: np.ndarray, footprint: np.ndarray) -> np.ndarray:
    """The paper's smoothness measure (sec. 3.4): mean ``|z_anchor - z|`` under the footprint.

    Parameters
    ----------
    mask : (H, W) bool
        True where the part is.
    height_mm : (H, W) float32
        Surface height (mm), read only under ``mask``.
    footprint : (kh, kw) bool
        Contact surface, odd sides.

    Returns
    -------
    (H, W) float64
        Mean absolute height difference (mm) between the anchor pixel and the mask pixels
        under the footprint; NaN where the anchor is off the mask, or where no mask pixel lies
        under the footprint (possible when the footprint's centre element is False).
    """
    mask = _check_view(mask, height_mm)
    footprint = _check_footprint(footprint)
    h, w = mask.shape
    kh, kw = footprint.shape
    a, b = kh // 2, kw // 2
    z = np.where(mask, np.asarray(height_mm, dtype=np.float64), 0.0)
    # Pad by the kernel half-sizes so each offset is a plain slice; padded pixels are off-mask.
    zp = np.pad(z, ((a, a), (b, b)))
    mp = np.pad(mask, ((a, a), (b, b)))
    off_p = ~mp

    total = np.zeros((h, w))
    count = np.zeros((h, w))
    diff = np.empty((h, w))
    for i, j in zip(*np.nonzero(footprint), strict=True):
        # Image pixel (r + i - a, c + j - b) sits at padded (r + i, c + j); slices are views,
        # so each step allocates nothing.
        np.subtract(zp[i : i + h, j : j + w], z, out=diff)
        np.abs(diff, out=diff)
        np.copyto(diff, 0.0, where=off_p[i : i + h, j : j + w])
        total += diff
        count += mp[i : i + h, j : j + w]
    with np.errstate(divide="ignore", invalid="ignore"):
        rough = total / count
    rough[~mask | (count == 0)] = np.nan
    return rough


def collision_mask(
    mask: np.ndarray, height_mm: np.ndarray, footprint: np.ndarray, *, compliance_mm: float
) -> np.ndarray:
    """Anchors where the pad would hit material standing above the anchor.

    Parameters
    ----------
    mask : (H, W) bool
        True where the part is.
    height_mm : (H, W) float32
        Surface height (mm), read only under ``mask``.
    footprint : (kh, kw) bool
        Contact surface, odd sides.
    compliance_mm : float
        How far (mm, >= 0) the pad may be pushed in; material up to this much above the anchor
        height does not collide.

    Returns
    -------
    (H, W) bool
        True where the anchor is on the mask and some mask pixel under the footprint is higher
        than ``height[anchor] + compliance_mm`` (by more than 1e-4 mm, so that equal heights
        never collide); False where the anchor is off the mask.
    """
    mask = _check_view(mask, height_mm)
    footprint = _check_footprint(footprint)
    compliance_mm = float(compliance_mm)
    if not (np.isfinite(compliance_mm) and compliance_mm >= 0):
        raise InvalidInputError(f"compliance_mm must be finite and >= 0, got {compliance_mm}")
    if not footprint.any() or not mask.any():
        return np.zeros(mask.shape, dtype=bool)
    z = np.where(mask, np.asarray(height_mm, dtype=np.float32), np.float32(-np.inf))
    # cv2.dilate's default anchor is the kernel centre and it does not flip the kernel:
    # highest[r, c] = max over footprint[i, j] of z[r + i - kh//2, c + j - kw//2] (tested);
    # -inf outside the image so the border never raises the maximum.
    highest = cv2.dilate(
        z,
        footprint.astype(np.uint8),
        borderType=cv2.BORDER_CONSTANT,
        borderValue=-np.inf,
    )
    with np.errstate(invalid="ignore"):
        hit = highest.astype(np.float64) > z.astype(np.float64) + (
            compliance_mm + _COLLISION_TOL_MM
        )
    return hit & mask


# --------------------------------------------------------------------------------------------
# Scores and centre-of-gravity heatmap
# --------------------------------------------------------------------------------------------


def smoothness_score(roughness_mm: np.ndarray, *, compliance_mm: float) -> np.ndarray:
    """Turn a roughness (mm) into a smoothness score in [0, 1], higher = smoother.

    Parameters
    ----------
    roughness_mm : (H, W) float
        Roughness, e.g. from :func:`paper_roughness` or :func:`plane_residual_rms`.
    compliance_mm : float
        Roughness at which the score reaches 0; must be > 0.

    Returns
    -------
    (H, W) float64
        ``clip(1 - roughness_mm / compliance_mm, 0, 1)``, 0 where the roughness is NaN.
    """
    compliance_mm = _checks.positive("compliance_mm", compliance_mm)
    score = np.clip(1.0 - np.asarray(roughness_mm, dtype=np.float64) / compliance_mm, 0.0, 1.0)
    return np.where(np.isnan(score), 0.0, score)


def pixel_centroid_xy_mm(mask: np.ndarray, *, pixel_size_mm: float) -> tuple[float, float]:
    """The paper's centre of gravity: the mean ``(x, y)`` of the mask pixel centres (mm).

    Parameters
    ----------
    mask : (H, W) bool
        True where the part is.
    pixel_size_mm : float
        Pixel size (mm), > 0.

    Returns
    -------
    tuple[float, float]
        ``(x_mm, y_mm)`` in the view plane.

    Raises
    ------
    ValueError
        If the mask is empty.
    """
    mask = _check_view(mask)
    pixel_size_mm = _check_pixel_size(pixel_size_mm)
    rows, cols = np.nonzero(mask)
    if rows.size == 0:
        raise InvalidInputError("cannot take the centroid of an empty mask")
    return (
        float((cols.mean() + 0.5) * pixel_size_mm),
        float((rows.mean() + 0.5) * pixel_size_mm),
    )


def cog_heatmap(
    mask: np.ndarray, cog_xy_mm: tuple[float, float], *, pixel_size_mm: float
) -> np.ndarray:
    """Closeness to the centre of gravity (paper eq. 3): ``H_cog = D_max - d``.

    Parameters
    ----------
    mask : (H, W) bool
        True where the part is.
    cog_xy_mm : tuple[float, float]
        ``(x, y)`` of the centre of gravity projected onto the view plane (mm); it may lie off
        the part.
    pixel_size_mm : float
        Pixel size (mm), > 0.

    Returns
    -------
    (H, W) float64
        ``max(D_max - d, 0)`` for every pixel, ``d`` the distance (mm) from the pixel centre to
        the centre of gravity and ``D_max`` the largest ``d`` over the mask; all zeros if the
        mask is empty.
    """
    mask = _check_view(mask)
    pixel_size_mm = _check_pixel_size(pixel_size_mm)
    cx, cy = (float(v) for v in cog_xy_mm)
    if not (np.isfinite(cx) and np.isfinite(cy)):
        raise InvalidInputError(f"cog_xy_mm must be finite, got {cog_xy_mm!r}")
    h, w = mask.shape
    if not mask.any():
        return np.zeros((h, w))
    x = (np.arange(w) + 0.5) * pixel_size_mm - cx
    y = (np.arange(h) + 0.5) * pixel_size_mm - cy
    d = np.hypot(x[None, :], y[:, None])
    return np.maximum(d[mask].max() - d, 0.0)

