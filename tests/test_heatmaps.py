"""Tests of o3dgrasp.heatmaps against slow, direct references.

Each reference below loops over pixels and footprint elements and follows the definitions in
the module docstring literally (correlation without kernel flip, zero outside the image, pixel
centres at (c + 0.5, r + 0.5) * pixel size); the plane fit uses np.linalg.lstsq per pixel.
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import numpy as np
import pytest
import scipy.fft

from o3dgrasp import heatmaps as hm
from o3dgrasp import spectra

# --------------------------------------------------------------------------------------------
# Inputs
# --------------------------------------------------------------------------------------------


def random_footprint(rng: np.random.Generator, shape: tuple[int, int], *, centre: bool):
    """A random bool footprint that is not point-symmetric (so a flip would be caught)."""
    kh, kw = shape
    for _ in range(1000):
        fp = rng.random(shape) < 0.6
        fp[kh // 2, kw // 2] = centre
        if fp.any() and not np.array_equal(fp, fp[::-1, ::-1]):
            return fp
    raise AssertionError("no asymmetric footprint found")


def random_view(rng: np.random.Generator, shape, *, density: float, heights: str, pixel: float):
    mask = rng.random(shape) < density
    if heights == "uniform":
        z = rng.uniform(0.0, 5.0, shape)
    elif heights == "tilted":
        y, x = (np.indices(shape) + 0.5) * pixel
        z = 0.3 * x + 0.1 * y + 2.0 + rng.normal(0.0, 0.05, shape)
    else:
        raise ValueError(heights)
    z = z.astype(np.float32)
    z[~mask] = np.nan
    return mask, z


# (seed, image shape, footprint shape, footprint centre set, mask density, heights, pixel mm)
CASES = [
    (0, (9, 11), (3, 5), True, 0.6, "uniform", 1.0),
    (1, (12, 8), (5, 3), False, 0.6, "uniform", 0.5),
    (2, (10, 10), (7, 7), True, 0.6, "tilted", 0.5),
    (3, (11, 13), (7, 7), False, 0.15, "uniform", 1.0),  # sparse: many degenerate windows
    (4, (13, 9), (5, 5), True, 0.25, "tilted", 1.0),
    (5, (4, 3), (7, 7), True, 0.6, "uniform", 0.5),  # image smaller than the kernel
    (6, (2, 6), (5, 7), False, 0.7, "tilted", 1.0),  # image shorter than the kernel
    (7, (8, 9), (1, 3), True, 0.6, "uniform", 1.0),
]


@pytest.fixture(params=CASES, ids=lambda c: f"seed{c[0]}-{c[1][0]}x{c[1][1]}-k{c[2][0]}x{c[2][1]}")
def case(request):
    seed, shape, kshape, centre, density, heights, pixel = request.param
    rng = np.random.default_rng(seed)
    mask, z = random_view(rng, shape, density=density, heights=heights, pixel=pixel)
    fp = random_footprint(rng, kshape, centre=centre)
    return mask, z, fp, pixel


# --------------------------------------------------------------------------------------------
# Direct references
# --------------------------------------------------------------------------------------------


def under_footprint(mask, footprint, r, c):
    """(row, col, i, j) of every mask pixel under the footprint anchored at (r, c)."""
    h, w = mask.shape
    kh, kw = footprint.shape
    out = []
    for i in range(kh):
        for j in range(kw):
            rr, cc = r + i - kh // 2, c + j - kw // 2
            if footprint[i, j] and 0 <= rr < h and 0 <= cc < w and mask[rr, cc]:
                out.append((rr, cc, i, j))
    return out


def ref_correlate(img, kernel):
    h, w = img.shape
    kh, kw = kernel.shape
    out = np.zeros((h, w))
    for r in range(h):
        for c in range(w):
            acc = 0.0
            for i in range(kh):
                for j in range(kw):
                    rr, cc = r + i - kh // 2, c + j - kw // 2
                    if 0 <= rr < h and 0 <= cc < w:
                        acc += img[rr, cc] * kernel[i, j]
            out[r, c] = acc
    return out


def ref_overlap(mask, footprint):
    h, w = mask.shape
    out = np.zeros((h, w))
    for r in range(h):
        for c in range(w):
            out[r, c] = len(under_footprint(mask, footprint, r, c))
    return out


def ref_counts_by_shifts(image, kernel):
    """ref_overlap for large views: the image shifted under each kernel pixel, summed."""
    h, w = image.shape
    kh, kw = kernel.shape
    padded = np.zeros((h + kh - 1, w + kw - 1), np.int64)
    padded[kh // 2 : kh // 2 + h, kw // 2 : kw // 2 + w] = image
    out = np.zeros((h, w), np.int64)
    for i, j in zip(*np.nonzero(kernel), strict=True):
        out += padded[i : i + h, j : j + w]
    return out


def test_ref_counts_by_shifts_is_ref_overlap():
    rng = np.random.default_rng(9)
    image = rng.random((12, 9)) < 0.5
    kernel = random_footprint(rng, (5, 7), centre=False)
    np.testing.assert_array_equal(ref_counts_by_shifts(image, kernel), ref_overlap(image, kernel))


def ref_plane_rms(mask, z, footprint, pixel):
    h, w = mask.shape
    kh, kw = footprint.shape
    out = np.full((h, w), np.nan)
    for r in range(h):
        for c in range(w):
            pts = under_footprint(mask, footprint, r, c)
            if not pts:
                continue
            design = np.array(
                [[1.0, (j - kw // 2) * pixel, (i - kh // 2) * pixel] for _, _, i, j in pts]
            )
            zz = np.array([float(z[rr, cc]) for rr, cc, _, _ in pts])
            beta = np.linalg.lstsq(design, zz, rcond=None)[0]
            rss = float(np.sum((zz - design @ beta) ** 2))
            out[r, c] = math.sqrt(rss / len(pts))
    return out


def ref_roughness(mask, z, footprint):
    h, w = mask.shape
    out = np.full((h, w), np.nan)
    for r in range(h):
        for c in range(w):
            if not mask[r, c]:
                continue
            pts = under_footprint(mask, footprint, r, c)
            if pts:
                za = float(z[r, c])
                out[r, c] = sum(abs(za - float(z[rr, cc])) for rr, cc, _, _ in pts) / len(pts)
    return out


def ref_collision(mask, z, footprint, compliance):
    h, w = mask.shape
    out = np.zeros((h, w), bool)
    for r in range(h):
        for c in range(w):
            if mask[r, c]:
                za = float(z[r, c])
                pts = under_footprint(mask, footprint, r, c)
                out[r, c] = any(float(z[rr, cc]) > za + compliance + 1e-4 for rr, cc, _, _ in pts)
    return out


def ref_cog(mask, cog, pixel):
    h, w = mask.shape
    d = np.zeros((h, w))
    for r in range(h):
        for c in range(w):
            d[r, c] = math.hypot((c + 0.5) * pixel - cog[0], (r + 0.5) * pixel - cog[1])
    d_max = max(d[r, c] for r in range(h) for c in range(w) if mask[r, c])
    return np.maximum(d_max - d, 0.0)


def spectra_for(mask, z, footprint):
    return hm.part_spectra(mask, z, max_kernel_shape=footprint.shape)


# --------------------------------------------------------------------------------------------
# part_spectra and correlate_spectrum
# --------------------------------------------------------------------------------------------


def test_part_spectra_fields(case):
    import scipy.fft

    mask, z, _, _ = case
    sp = hm.part_spectra(mask, z, max_kernel_shape=(7, 9))
    h, w = mask.shape
    assert sp.shape == (h, w)
    assert sp.max_kernel_shape == (7, 9)
    assert sp.fft_shape == (
        scipy.fft.next_fast_len(h + 6, real=True),
        scipy.fft.next_fast_len(w + 8, real=True),
    )
    half = (sp.fft_shape[0], sp.fft_shape[1] // 2 + 1)
    for f in (sp.mask_f, sp.z_f, sp.z2_f):
        assert f.shape == half and f.dtype == np.complex128
    expected_z0 = float(np.mean(z[mask].astype(np.float64))) if mask.any() else 0.0
    assert sp.z0_mm == pytest.approx(expected_z0, abs=1e-12)
    with pytest.raises(dataclasses.FrozenInstanceError):
        sp.z0_mm = 1.0


def test_part_spectra_empty_mask_has_zero_reference():
    mask = np.zeros((5, 6), bool)
    z = np.full((5, 6), np.nan, np.float32)
    sp = hm.part_spectra(mask, z, max_kernel_shape=(3, 3))
    assert sp.z0_mm == 0.0
    assert np.all(hm.overlap_counts(sp, np.ones((3, 3), bool)) == 0)
    assert np.all(np.isnan(hm.plane_residual_rms(sp, np.ones((3, 3), bool), pixel_size_mm=1.0)))


@pytest.mark.parametrize(
    ("mask_shape", "z_shape", "kshape"),
    [
        ((5, 6), (5, 7), (3, 3)),  # shapes differ
        ((2, 5, 6), (2, 5, 6), (3, 3)),  # not 2-D
        ((5, 6), (5, 6), (4, 3)),  # even kernel side
        ((5, 6), (5, 6), (3, 0)),  # not positive
        ((5, 6), (5, 6), (3,)),  # not two numbers
    ],
)
def test_part_spectra_rejects_bad_shapes(mask_shape, z_shape, kshape):
    with pytest.raises(ValueError):
        hm.part_spectra(np.ones(mask_shape, bool), np.ones(z_shape), max_kernel_shape=kshape)


def test_part_spectra_rejects_nan_height_on_mask():
    z = np.ones((4, 4), np.float32)
    z[1, 1] = np.nan
    with pytest.raises(ValueError):
        hm.part_spectra(np.ones((4, 4), bool), z, max_kernel_shape=(3, 3))


def test_correlate_spectrum_matches_direct_correlation(case):
    mask, z, fp, _ = case
    rng = np.random.default_rng(99)
    kmax = (fp.shape[0] + 2, fp.shape[1] + 2)
    sp = hm.part_spectra(mask, z, max_kernel_shape=kmax)
    dz = np.where(mask, z.astype(np.float64) - sp.z0_mm, 0.0)
    kernels = rng.normal(size=(3, *fp.shape))
    for image_f, img in [(sp.mask_f, mask.astype(float)), (sp.z_f, dz), (sp.z2_f, dz**2)]:
        got = hm.correlate_spectrum(image_f, kernels, sp)
        assert got.shape == (3, *mask.shape) and got.dtype == np.float64
        for k in range(3):
            np.testing.assert_allclose(got[k], ref_correlate(img, kernels[k]), atol=1e-10)
        single = hm.correlate_spectrum(image_f, kernels[1], sp)
        assert single.shape == mask.shape
        np.testing.assert_allclose(single, ref_correlate(img, kernels[1]), atol=1e-10)


def test_correlate_spectrum_single_impulse_is_a_shift():
    # Kernel with one 1 at (i, j): out[r, c] = img[r + i - 1, c + j - 2], zero off the image.
    rng = np.random.default_rng(5)
    mask = rng.random((6, 7)) < 0.5
    sp = hm.part_spectra(mask, np.zeros((6, 7)), max_kernel_shape=(3, 5))
    k = np.zeros((3, 5))
    k[0, 4] = 1.0  # dy = -1, dx = +2
    got = hm.correlate_spectrum(sp.mask_f, k, sp)
    expected = np.zeros((6, 7))
    expected[1:, :-2] = mask[:-1, 2:]
    np.testing.assert_allclose(got, expected, atol=1e-12)


@pytest.mark.parametrize("kshape", [(5, 3), (3, 7), (4, 3), (2, 2, 2, 3)])
def test_correlate_spectrum_rejects_bad_kernels(kshape):
    sp = hm.part_spectra(np.ones((5, 5), bool), np.ones((5, 5)), max_kernel_shape=(3, 5))
    with pytest.raises(ValueError):
        hm.correlate_spectrum(sp.mask_f, np.ones(kshape), sp)


def test_correlate_spectrum_rejects_foreign_spectrum():
    sp = hm.part_spectra(np.ones((5, 5), bool), np.ones((5, 5)), max_kernel_shape=(3, 3))
    with pytest.raises(ValueError):
        hm.correlate_spectrum(np.ones((4, 4), complex), np.ones((3, 3)), sp)


# --------------------------------------------------------------------------------------------
# overlap_counts
# --------------------------------------------------------------------------------------------


def test_overlap_counts_exact(case):
    mask, z, fp, _ = case
    got = hm.overlap_counts(spectra_for(mask, z, fp), fp)
    assert got.dtype == np.float32
    np.testing.assert_array_equal(got, ref_overlap(mask, fp))


@pytest.mark.parametrize("seed", range(4))
def test_correlate_counts_matches_a_direct_count_on_large_views(seed):
    """The float32 path, on views and pads large enough for its round-off to show."""
    rng = np.random.default_rng(seed)
    h, w = rng.integers(150, 260, size=2)
    image = rng.random((h, w)) < rng.uniform(0.3, 0.95)
    k = int(rng.integers(8, 20)) * 2 + 1
    kernels = np.stack([random_footprint(rng, (k, k), centre=False) for _ in range(3)])
    sp = hm.part_spectra(rng.random((h, w)) < 0.5, np.zeros((h, w)), max_kernel_shape=(k, k))
    got = hm.correlate_counts(kernels, sp, image=image)
    assert got.dtype == np.float32 and got.shape == (3, h, w)
    for g, kernel in zip(got, kernels, strict=True):
        np.testing.assert_array_equal(g, ref_counts_by_shifts(image, kernel))
    # the view's own mask by default
    own = hm.correlate_counts(kernels[0], sp)
    np.testing.assert_array_equal(own, ref_counts_by_shifts(sp.mask, kernels[0]))


@pytest.mark.parametrize("knob", ["_COUNT_TOLERANCE", "_COUNT_LIMIT"])
def test_correlate_counts_falls_back_to_float64(monkeypatch, knob):
    """Counts whose float32 rounding fails the check (or kernels too large for it) are
    recomputed in float64: the same exact counts."""
    rng = np.random.default_rng(5)
    image = rng.random((90, 70)) < 0.7
    kernels = np.stack([random_footprint(rng, (15, 15), centre=False) for _ in range(2)])
    sp = hm.part_spectra(image, np.zeros(image.shape), max_kernel_shape=(15, 15))
    calls = []
    original = spectra.correlate_spectrum
    monkeypatch.setattr(
        spectra, "correlate_spectrum", lambda f, *a: calls.append(f.dtype) or original(f, *a)
    )
    monkeypatch.setattr(spectra, knob, -1.0 if knob == "_COUNT_TOLERANCE" else 1)
    got = hm.correlate_counts(kernels, sp)
    assert calls[-1] == np.complex128
    for g, kernel in zip(got, kernels, strict=True):
        np.testing.assert_array_equal(g, ref_counts_by_shifts(image, kernel))


def test_kernel_spectra_equal_a_full_rfft2():
    """Transforming only the kernel's rows first is the same transform, bit for bit."""
    rng = np.random.default_rng(2)
    sp = hm.part_spectra(np.ones((40, 50), bool), np.zeros((40, 50)), max_kernel_shape=(9, 11))
    kernels = rng.random((3, 9, 11))
    for dtype in (np.float64, np.float32):
        full = scipy.fft.rfft2(
            np.ascontiguousarray(kernels[:, ::-1, ::-1], dtype=dtype), s=sp.fft_shape
        )
        got = spectra._kernel_spectra(kernels, sp, dtype)
        assert got.dtype == full.dtype
        np.testing.assert_array_equal(got, full)


def test_spectra_without_moments_refuse_a_plane_fit():
    sp = hm.part_spectra(
        np.ones((8, 8), bool), np.zeros((8, 8)), max_kernel_shape=(3, 3), moments=False
    )
    assert sp.mask_f is None and sp.counts_f.dtype == np.complex64
    with pytest.raises(ValueError, match="moments=True"):
        hm.plane_residual_rms(sp, np.ones((3, 3), bool), pixel_size_mm=1.0)


def test_overlap_counts_with_smaller_footprint_than_spectra():
    rng = np.random.default_rng(11)
    mask = rng.random((10, 12)) < 0.6
    fp = random_footprint(rng, (3, 5), centre=True)
    sp = hm.part_spectra(mask, np.zeros((10, 12)), max_kernel_shape=(9, 9))
    np.testing.assert_array_equal(hm.overlap_counts(sp, fp), ref_overlap(mask, fp))


def test_overlap_counts_rejects_bad_footprints():
    sp = hm.part_spectra(np.ones((5, 5), bool), np.ones((5, 5)), max_kernel_shape=(3, 3))
    for fp in (np.ones((2, 3), bool), np.ones((5, 3), bool), np.ones(3, bool)):
        with pytest.raises(ValueError):
            hm.overlap_counts(sp, fp)


# --------------------------------------------------------------------------------------------
# plane_residual_rms
# --------------------------------------------------------------------------------------------


def test_plane_rms_matches_lstsq(case):
    mask, z, fp, pixel = case
    got = hm.plane_residual_rms(spectra_for(mask, z, fp), fp, pixel_size_mm=pixel)
    expected = ref_plane_rms(mask, z, fp, pixel)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(expected))
    np.testing.assert_allclose(got, expected, atol=1e-9, rtol=1e-9, equal_nan=True)


def test_plane_rms_flat_plane_is_zero():
    rng = np.random.default_rng(21)
    mask = rng.random((30, 40)) < 0.6
    z = np.where(mask, 2.1, np.nan).astype(np.float32)
    fp = random_footprint(rng, (9, 7), centre=True)
    rms = hm.plane_residual_rms(spectra_for(mask, z, fp), fp, pixel_size_mm=0.5)
    has = ref_overlap(mask, fp) > 0
    assert np.all(np.isfinite(rms[has])) and np.all(np.isnan(rms[~has]))
    assert np.nanmax(rms) < 1e-6


@pytest.mark.parametrize("pixel", [1.0, 0.5])
def test_plane_rms_tilted_plane_is_zero(pixel):
    rng = np.random.default_rng(22)
    shape = (40, 60)
    mask = rng.random(shape) < 0.6
    y, x = (np.indices(shape) + 0.5) * pixel
    z = np.where(mask, 0.3 * x + 0.1 * y + 2.0, np.nan)  # float64 heights: an exact plane
    r = 7
    yy, xx = np.mgrid[-r : r + 1, -r : r + 1]
    disc = xx**2 + yy**2 <= r * r
    rms = hm.plane_residual_rms(spectra_for(mask, z, disc), disc, pixel_size_mm=pixel)
    has = ref_overlap(mask, disc) > 0
    assert np.all(np.isfinite(rms[has]))
    assert np.nanmax(rms) < 1e-6


def test_plane_rms_tilted_plane_not_flat_under_paper_roughness():
    # The same tilted plane is rough by the paper's measure: the two measures differ.
    shape = (12, 12)
    y, x = (np.indices(shape) + 0.5) * 1.0
    z = 0.3 * x + 0.1 * y
    mask = np.ones(shape, bool)
    fp = np.ones((5, 5), bool)
    assert np.nanmax(hm.plane_residual_rms(spectra_for(mask, z, fp), fp, pixel_size_mm=1.0)) < 1e-6
    assert np.nanmin(hm.paper_roughness(mask, z, fp)) > 0.1


@pytest.mark.parametrize("direction", ["row", "column", "diagonal", "knight"])
def test_plane_rms_on_a_one_pixel_line_is_finite(direction):
    # Collinear pixels make the normal matrix singular; the RSS is still unique.
    rng = np.random.default_rng(31)
    shape = (15, 15)
    mask = np.zeros(shape, bool)
    if direction == "row":
        mask[7, 2:13] = True
    elif direction == "column":
        mask[1:14, 5] = True
    elif direction == "diagonal":
        mask[np.arange(15), np.arange(15)] = True
    else:  # pixels on the line dy = 2 dx
        cols = np.arange(3, 10)
        mask[2 * (cols - 3), cols] = True
    z = np.where(mask, rng.uniform(0, 5, shape), np.nan)
    fp = random_footprint(rng, (7, 9), centre=False)
    fp |= np.ones_like(fp)  # the full rectangle sees whole stretches of the line
    fp[0, 0] = False  # ...but keep it asymmetric
    rms = hm.plane_residual_rms(spectra_for(mask, z, fp), fp, pixel_size_mm=0.5)
    expected = ref_plane_rms(mask, z, fp, 0.5)
    has = ~np.isnan(expected)
    assert np.all(np.isfinite(rms[has]))
    assert np.all(expected[has] >= 0) and np.nanmax(expected) > 0.1  # not a trivial case
    np.testing.assert_allclose(rms, expected, atol=1e-9, rtol=1e-9, equal_nan=True)


def test_plane_rms_single_pixel_and_nearly_collinear():
    # One isolated pixel (RMS 0), and a line plus one pixel just off it (full rank but badly
    # conditioned), under a large footprint.
    rng = np.random.default_rng(41)
    shape = (25, 25)
    mask = np.zeros(shape, bool)
    mask[2, 2] = True
    mask[16, 3:22] = True
    mask[17, 20] = True
    z = np.where(mask, rng.uniform(0, 5, shape), np.nan)
    fp = np.ones((21, 21), bool)
    fp[3, 17] = False
    rms = hm.plane_residual_rms(spectra_for(mask, z, fp), fp, pixel_size_mm=1.0)
    expected = ref_plane_rms(mask, z, fp, 1.0)
    np.testing.assert_allclose(rms, expected, atol=1e-9, rtol=1e-9, equal_nan=True)
    # Anchors that see only the isolated pixel fit it exactly.
    only_single = ref_overlap(mask, fp) == 1
    assert only_single.any() and np.all(rms[only_single] == 0.0)


def test_plane_rms_rejects_bad_pixel_size():
    sp = hm.part_spectra(np.ones((5, 5), bool), np.ones((5, 5)), max_kernel_shape=(3, 3))
    for pixel in (0.0, -1.0, np.nan):
        with pytest.raises(ValueError):
            hm.plane_residual_rms(sp, np.ones((3, 3), bool), pixel_size_mm=pixel)


# --------------------------------------------------------------------------------------------
# paper_roughness
# --------------------------------------------------------------------------------------------


def test_paper_roughness_matches_direct(case):
    mask, z, fp, _ = case
    got = hm.paper_roughness(mask, z, fp)
    expected = ref_roughness(mask, z, fp)
    np.testing.assert_array_equal(np.isnan(got), np.isnan(expected))
    np.testing.assert_allclose(got, expected, atol=1e-9, equal_nan=True)
    assert np.all(np.isnan(got[~mask]))


def test_paper_roughness_known_values():
    # Heights 0 | 3 across a vertical edge, 1x3 footprint: the pixels next to the edge see one
    # neighbour 3 mm away among three pixels.
    mask = np.ones((2, 4), bool)
    z = np.array([[0, 0, 3, 3], [0, 0, 3, 3]], np.float32)
    got = hm.paper_roughness(mask, z, np.ones((1, 3), bool))
    np.testing.assert_allclose(got, [[0, 1, 1, 0], [0, 1, 1, 0]], atol=1e-12)


# --------------------------------------------------------------------------------------------
# collision_mask
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("compliance", [0.0, 0.5, 2.0])
def test_collision_matches_direct(case, compliance):
    mask, z, fp, _ = case
    got = hm.collision_mask(mask, z, fp, compliance_mm=compliance)
    assert got.dtype == bool and got.shape == mask.shape
    np.testing.assert_array_equal(got, ref_collision(mask, z, fp, compliance))


def test_collision_on_a_step():
    shape = (9, 20)
    mask = np.ones(shape, bool)
    z = np.zeros(shape, np.float32)
    z[:, 10:] = 5.0
    got = hm.collision_mask(mask, z, np.ones((5, 5), bool), compliance_mm=1.0)
    expected = np.zeros(shape, bool)
    expected[:, 8:10] = True  # within 2 pixels left of the step
    np.testing.assert_array_equal(got, expected)
    # The same step within the compliance does not collide.
    none = hm.collision_mask(mask, z, np.ones((5, 5), bool), compliance_mm=5.0)
    assert not none.any()


def test_collision_uses_correlation_anchor_for_asymmetric_footprint():
    # One footprint element at dx = +2, dy = -1: the anchor two columns left and one row below
    # a tall pixel collides, and no other.
    mask = np.ones((7, 8), bool)
    z = np.zeros((7, 8), np.float32)
    z[2, 5] = 10.0
    fp = np.zeros((3, 5), bool)
    fp[0, 4] = True
    got = hm.collision_mask(mask, z, fp, compliance_mm=1.0)
    expected = np.zeros((7, 8), bool)
    expected[3, 3] = True
    np.testing.assert_array_equal(got, expected)


def test_collision_equal_heights_never_collide():
    rng = np.random.default_rng(51)
    mask = rng.random((12, 12)) < 0.7
    z = np.where(mask, 1000.3, np.nan).astype(np.float32)
    assert not hm.collision_mask(mask, z, np.ones((5, 7), bool), compliance_mm=0.0).any()


def test_collision_ignores_off_mask_and_border():
    # Off-mask pixels hold NaN (or junk) heights: they never collide and are never hit.
    mask = np.zeros((5, 5), bool)
    mask[2, 2] = True
    z = np.full((5, 5), 100.0, np.float32)
    z[2, 2] = 0.0
    assert not hm.collision_mask(mask, z, np.ones((5, 5), bool), compliance_mm=0.0).any()


def test_collision_rejects_negative_compliance():
    with pytest.raises(ValueError):
        hm.collision_mask(
            np.ones((3, 3), bool), np.ones((3, 3)), np.ones((3, 3), bool), compliance_mm=-1.0
        )


# --------------------------------------------------------------------------------------------
# smoothness_score and the eq. 4 normalisation
# --------------------------------------------------------------------------------------------


def test_smoothness_score_values():
    rough = np.array([[0.0, 0.5, 1.0], [2.0, np.nan, -0.1]])
    got = hm.smoothness_score(rough, compliance_mm=1.0)
    np.testing.assert_allclose(got, [[1.0, 0.5, 0.0], [0.0, 0.0, 1.0]], atol=1e-15)
    assert got.dtype == np.float64
    np.testing.assert_allclose(hm.smoothness_score(rough[:1], compliance_mm=2.0), [[1, 0.75, 0.5]])


@pytest.mark.parametrize("compliance", [0.0, -1.0, np.nan])
def test_smoothness_score_rejects_bad_compliance(compliance):
    with pytest.raises(ValueError):
        hm.smoothness_score(np.zeros((2, 2)), compliance_mm=compliance)


def test_normalise_values():
    from o3dgrasp.fusion import normalise

    heat = np.array([[1.0, 4.0, np.nan], [2.0, 8.0, -1.0]])
    got = normalise(heat, 4.0)
    # NaN (no roughness under an empty footprint) counts as 0; values above the peak stay > 1.
    np.testing.assert_allclose(got, [[0.25, 1.0, 0.0], [0.5, 2.0, -0.25]], atol=1e-15)
    assert got.dtype == np.float64


@pytest.mark.parametrize("peak", [0.0, -1.0, np.nan])
def test_normalise_without_a_positive_peak_gives_zeros(peak):
    from o3dgrasp.fusion import normalise

    got = normalise(np.array([[1.0, 2.0]]), peak)
    assert got.shape == (1, 2) and np.all(got == 0.0)


# --------------------------------------------------------------------------------------------
# Centre of gravity
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("pixel", [1.0, 0.5])
def test_pixel_centroid_matches_direct(seed, pixel):
    rng = np.random.default_rng(seed)
    mask = rng.random((9, 14)) < 0.3
    xs, ys = [], []
    for r in range(mask.shape[0]):
        for c in range(mask.shape[1]):
            if mask[r, c]:
                xs.append((c + 0.5) * pixel)
                ys.append((r + 0.5) * pixel)
    x, y = hm.pixel_centroid_xy_mm(mask, pixel_size_mm=pixel)
    assert isinstance(x, float) and isinstance(y, float)
    assert x == pytest.approx(sum(xs) / len(xs), abs=1e-12)
    assert y == pytest.approx(sum(ys) / len(ys), abs=1e-12)


def test_pixel_centroid_rejects_empty_mask():
    with pytest.raises(ValueError):
        hm.pixel_centroid_xy_mm(np.zeros((3, 3), bool), pixel_size_mm=1.0)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("pixel", [1.0, 0.5])
@pytest.mark.parametrize("off_part", [False, True])
def test_cog_heatmap_matches_direct(seed, pixel, off_part):
    rng = np.random.default_rng(seed)
    mask = rng.random((10, 13)) < 0.6
    if off_part:
        cog = (float(rng.uniform(-20, 0)), float(rng.uniform(10, 30)))  # beyond the image
    else:
        cog = hm.pixel_centroid_xy_mm(mask, pixel_size_mm=pixel)
    got = hm.cog_heatmap(mask, cog, pixel_size_mm=pixel)
    np.testing.assert_allclose(got, ref_cog(mask, cog, pixel), atol=1e-12, rtol=0)
    assert np.all(got >= 0)
    assert np.min(got[mask]) == pytest.approx(0.0, abs=1e-12)


def test_cog_heatmap_known_values():
    # 1x3 strip, COG at its centre pixel: distances 1, 0, 1 mm, D_max = 1.
    mask = np.ones((1, 3), bool)
    got = hm.cog_heatmap(mask, (1.5, 0.5), pixel_size_mm=1.0)
    np.testing.assert_allclose(got, [[0.0, 1.0, 0.0]], atol=1e-15)
    # A pixel off the mask farther than D_max is clamped at 0.
    mask = np.array([[True, True, False, False]])
    got = hm.cog_heatmap(mask, (1.0, 0.5), pixel_size_mm=1.0)
    np.testing.assert_allclose(got, [[0.0, 0.0, 0.0, 0.0]], atol=1e-15)
    got = hm.cog_heatmap(mask, (0.5, 0.5), pixel_size_mm=1.0)
    np.testing.assert_allclose(got, [[1.0, 0.0, 0.0, 0.0]], atol=1e-15)


def test_cog_heatmap_empty_mask_is_zero():
    got = hm.cog_heatmap(np.zeros((4, 5), bool), (1.0, 1.0), pixel_size_mm=0.5)
    assert got.shape == (4, 5) and np.all(got == 0.0)


# --------------------------------------------------------------------------------------------
# Module
# --------------------------------------------------------------------------------------------


def test_all_names_exist():
    for name in hm.__all__:
        assert hasattr(hm, name), name


def test_module_does_not_import_scipy_signal():
    code = "import sys, o3dgrasp.heatmaps; print('scipy.signal' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        check=True,
        cwd=str(__import__("pathlib").Path(__file__).resolve().parents[1]),
    )
    assert out.stdout.strip() == "False"
