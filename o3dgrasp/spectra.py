"""FFT correlation of one view's image channels with gripper footprints.

The part's spectra (:func:`part_spectra`) are computed once per view and reused for every
footprint: each then costs one kernel transform, one product and one inverse transform.
:func:`correlate_counts` gives exact pixel counts from single-precision transforms (checked,
with a double-precision fallback); :func:`correlate_spectrum` is the general correlation the
plane moments of :mod:`~o3dgrasp.heatmaps` are built from.  Conventions (views, footprints,
"correlation") are those of :mod:`~o3dgrasp.heatmaps`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.fft

from . import _checks
from .errors import InvalidInputError

__all__ = [
    "PartSpectra",
    "correlate_counts",
    "correlate_spectrum",
    "count_spectrum",
    "part_spectra",
]

# Worker threads for scipy.fft; -1 means all cores (the FFTs are the bulk of the work here).
_FFT_WORKERS = -1


@dataclass(frozen=True, slots=True)
class PartSpectra:
    """rfft2 of one view's image channels, computed once and reused for every footprint.

    Build with :func:`part_spectra`; the spectra are zero-padded to ``fft_shape`` so that a
    correlation with any kernel up to ``max_kernel_shape`` has no wrap-around.

    Attributes
    ----------
    shape : tuple[int, int]
        ``(H, W)`` of the view.
    fft_shape : tuple[int, int]
        Padded FFT size ``(P, Q)``, ``P >= H + kh_max - 1``, ``Q >= W + kw_max - 1``.
    max_kernel_shape : tuple[int, int]
        ``(kh_max, kw_max)``, the largest kernel these spectra can be correlated with.
    z0_mm : float
        Reference height subtracted from the heights before the transforms (mean height over
        the mask, 0 if the mask is empty); it keeps the moment sums well conditioned.
    mask: (H, W) bool
        The view's mask.
    counts_f : (P, Q // 2 + 1) complex64
        rfft2 of the mask as float32, for pixel counts (:func:`correlate_counts`).
    mask_f : (P, Q // 2 + 1) complex128 or None
        rfft2 of the mask as float64; with ``z_f`` and ``z2_f``, the plane moments'
        spectra (None when built with ``moments=False``).
    z_f : (P, Q // 2 + 1) complex128 or None
        rfft2 of ``(height - z0_mm) * mask`` (0 outside the mask).
    z2_f : (P, Q // 2 + 1) complex128 or None
        rfft2 of ``(height - z0_mm)**2 * mask``.
    """

    shape: tuple[int, int]
    fft_shape: tuple[int, int]
    max_kernel_shape: tuple[int, int]
    z0_mm: float
    mask: np.ndarray
    counts_f: np.ndarray
    mask_f: np.ndarray | None
    z_f: np.ndarray | None
    z2_f: np.ndarray | None


# --------------------------------------------------------------------------------------------
# Validation
# --------------------------------------------------------------------------------------------


def _check_view(mask: np.ndarray, height_mm: np.ndarray | None = None) -> np.ndarray:
    """Return ``mask`` as a 2-D bool array; check ``height_mm`` has its shape."""
    mask = _checks.array_2d("mask", mask)
    if height_mm is not None:
        _checks.array_2d("height_mm", height_mm, shape=mask.shape)
    return mask.astype(bool, copy=False)


# --------------------------------------------------------------------------------------------
# FFT correlation
# --------------------------------------------------------------------------------------------


def part_spectra(
    mask: np.ndarray,
    height_mm: np.ndarray,
    *,
    max_kernel_shape: tuple[int, int],
    moments: bool = True,
) -> PartSpectra:
    """Transform one view's mask and heights for fast correlation with footprints.

    Parameters
    ----------
    mask : (H, W) bool
        True where the part is.
    height_mm : (H, W) float32
        Surface height towards the viewer (mm); only values under ``mask`` are read, and
        those must be finite.
    max_kernel_shape : tuple[int, int]
        ``(kh_max, kw_max)``, odd and positive: the largest footprint that will be used.
    moments : bool
        Also the float64 spectra of the plane moments (:func:`plane_residual_rms`).

    Returns
    -------
    PartSpectra
        The spectra, padded to ``next_fast_len(H + kh_max - 1) x next_fast_len(W + kw_max - 1)``.

    Raises
    ------
    ValueError
        (:class:`~o3dgrasp.errors.InvalidInputError`) on mismatched or non-2-D shapes, a
        ``max_kernel_shape`` that is not two odd positive integers, or non-finite heights
        under the mask.
    """
    mask = _check_view(mask, height_mm)
    try:
        kh_max, kw_max = (int(v) for v in max_kernel_shape)
    except (TypeError, ValueError):
        raise InvalidInputError(
            f"max_kernel_shape must be two integers, got {max_kernel_shape!r}"
        ) from None
    if kh_max < 1 or kw_max < 1 or kh_max % 2 == 0 or kw_max % 2 == 0:
        raise InvalidInputError(
            f"max_kernel_shape must be two odd positive integers, got {max_kernel_shape!r}"
        )
    h, w = mask.shape
    fft_shape = (
        scipy.fft.next_fast_len(h + kh_max - 1, real=True),
        scipy.fft.next_fast_len(w + kw_max - 1, real=True),
    )

    z = np.asarray(height_mm, dtype=np.float64)[mask]
    if not np.all(np.isfinite(z)):
        raise InvalidInputError("height_mm must be finite wherever mask is True")
    z0_mm = float(z.mean()) if z.size else 0.0

    spectra = (None, None, None)
    if moments:
        dz = np.zeros((h, w), dtype=np.float64)
        dz[mask] = z - z0_mm
        channels = np.stack([mask.astype(np.float64), dz, dz * dz])
        spectra = scipy.fft.rfft2(channels, s=fft_shape, axes=(-2, -1), workers=_FFT_WORKERS)
    counts_f = scipy.fft.rfft2(mask.astype(np.float32), s=fft_shape, workers=_FFT_WORKERS)
    return PartSpectra(
        shape=(h, w),
        fft_shape=fft_shape,
        max_kernel_shape=(kh_max, kw_max),
        z0_mm=z0_mm,
        mask=mask,
        counts_f=counts_f,
        mask_f=spectra[0],
        z_f=spectra[1],
        z2_f=spectra[2],
    )


def _kernel_spectra(
    kernels: np.ndarray, spectra: PartSpectra, dtype: type = np.float64
) -> np.ndarray:
    """rfft2 of the flipped kernels ``(n, kh, kw)`` at ``spectra.fft_shape``: ``(n, P, Q//2+1)``,
    complex of *dtype*'s precision."""
    # Correlation is convolution with the flipped kernel; the full linear convolution is then
    # cropped by (kh//2, kw//2) to put the anchor in place (see _inverse_crop).
    flipped = np.ascontiguousarray(kernels[:, ::-1, ::-1], dtype=dtype)
    p, q = spectra.fft_shape
    # rfft2 is a real transform of the rows, then a complex one of the columns; only the
    # kernel's kh rows are not zero, so only they take the first pass (bit for bit the same).
    rows = scipy.fft.rfft(flipped, n=q, axis=-1, workers=_FFT_WORKERS)
    padded = np.zeros((len(flipped), p, rows.shape[-1]), rows.dtype)
    padded[:, : rows.shape[1]] = rows
    return scipy.fft.fft(padded, axis=-2, overwrite_x=True, workers=_FFT_WORKERS)


def _inverse_crop(
    products: np.ndarray, spectra: PartSpectra, kernel_shape: tuple[int, int]
) -> np.ndarray:
    """irfft2 of ``(n, P, Q//2+1)`` products, cropped to the ``(n, H, W)`` correlations."""
    full = scipy.fft.irfft2(products, s=spectra.fft_shape, axes=(-2, -1), workers=_FFT_WORKERS)
    h, w = spectra.shape
    a, b = kernel_shape[0] // 2, kernel_shape[1] // 2
    return full[..., a : a + h, b : b + w]


def _check_kernels(kernels: np.ndarray, spectra: PartSpectra) -> np.ndarray:
    kernels = np.asarray(kernels, dtype=np.float64)
    if kernels.ndim not in (2, 3):
        raise InvalidInputError(
            f"kernels must have shape (kh, kw) or (n, kh, kw), got {kernels.shape}"
        )
    kh, kw = kernels.shape[-2:]
    kh_max, kw_max = spectra.max_kernel_shape
    if kh % 2 == 0 or kw % 2 == 0 or kh > kh_max or kw > kw_max:
        raise InvalidInputError(
            f"kernel shape {(kh, kw)} must be odd and at most max_kernel_shape "
            f"{spectra.max_kernel_shape}"
        )
    return kernels


def correlate_spectrum(
    image_f: np.ndarray, kernels: np.ndarray, spectra: PartSpectra
) -> np.ndarray:
    """Correlate one transformed image channel with one kernel or a batch of kernels.

    Parameters
    ----------
    image_f : (P, Q // 2 + 1) complex128 or complex64
        One of ``spectra.mask_f``, ``spectra.z_f``, ``spectra.z2_f`` (or a complex64
        spectrum such as ``spectra.counts_f``, correlated in float32).
    kernels : (kh, kw) or (n, kh, kw) float
        Kernels with odd sides no larger than ``spectra.max_kernel_shape``.
    spectra : PartSpectra
        The spectra ``image_f`` came from (for the shapes).

    Returns
    -------
    (H, W) or (n, H, W) float64 (float32 for a complex64 *image_f*)
        ``out[..., r, c] = sum_ij img[r + i - kh//2, c + j - kw//2] * k[..., i, j]`` with the
        image zero outside its bounds; FFT round-off is ~1e-12 relative to the largest terms
        (~1e-7 in float32).
    """
    image_f = np.asarray(image_f)
    expected = (spectra.fft_shape[0], spectra.fft_shape[1] // 2 + 1)
    if image_f.shape != expected:
        raise InvalidInputError(f"image_f has shape {image_f.shape}, expected {expected}")
    kernels = _check_kernels(kernels, spectra)
    single = kernels.ndim == 2
    stack = kernels[None] if single else kernels
    single_precision = image_f.dtype == np.complex64
    products = _kernel_spectra(stack, spectra, np.float32 if single_precision else np.float64)
    products *= image_f
    out = _inverse_crop(products, spectra, stack.shape[-2:])
    # Copy out of the padded buffer so the caller does not keep the whole (n, P, Q) alive.
    return np.ascontiguousarray(out[0] if single else out)


#: Counts from a float32 correlation are accepted when every one is this close to an
#: integer (the error measured on a 2000 x 3000 view and 1,200-pixel pads: 4e-4).
_COUNT_TOLERANCE = 0.05
#: ... and the kernels have fewer pixels than this (float32 counts stay far from its ulp).
_COUNT_LIMIT = 2**20


def count_spectrum(image: np.ndarray, spectra: PartSpectra) -> np.ndarray:
    """The complex64 spectrum of a 0/1 *image* (H, W) for :func:`correlate_counts`."""
    return scipy.fft.rfft2(
        np.asarray(image, np.float32), s=spectra.fft_shape, workers=_FFT_WORKERS
    )


def correlate_counts(
    kernels: np.ndarray,
    spectra: PartSpectra,
    *,
    image: np.ndarray | None = None,
    image_f: np.ndarray | None = None,
) -> np.ndarray:
    """Exact counts: the correlation of a 0/1 image with 0/1 kernels, as integers.

    The image is the view's mask (``spectra.counts_f``) unless *image* (H, W) is given,
    with its :func:`count_spectrum` *image_f*.  The correlation runs in float32 (a third of
    float64's time, half its memory) and is rounded; the rounding is checked, and where a
    count lies farther than :data:`_COUNT_TOLERANCE` from an integer, or the kernels are
    too large for float32, it is done again in float64.

    Returns
    -------
    (H, W) or (n, H, W) float32
        Exact non-negative integers.
    """
    kernels = _check_kernels(kernels, spectra)
    if image is None:
        image, image_f = spectra.mask, spectra.counts_f
    elif image_f is None:
        image_f = count_spectrum(image, spectra)
    counts = None
    if kernels.reshape(-1, *kernels.shape[-2:]).sum(axis=(1, 2)).max(initial=0) < _COUNT_LIMIT:
        counts = correlate_spectrum(image_f, kernels, spectra)
        rounded = np.rint(counts)
        if np.abs(counts - rounded).max(initial=0.0) > _COUNT_TOLERANCE:
            counts = None
        else:
            counts = rounded
    if counts is None:
        exact_f = scipy.fft.rfft2(
            np.asarray(image, np.float64), s=spectra.fft_shape, workers=_FFT_WORKERS
        )
        counts = np.rint(correlate_spectrum(exact_f, kernels, spectra)).astype(np.float32)
    return np.maximum(counts, 0.0, out=counts)

