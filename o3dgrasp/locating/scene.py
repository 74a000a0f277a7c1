"""The scan as ``locate`` reads it: a range image, its points and normals, the bin taken
out, and the rest split into smooth regions.

1. **Range image** (:class:`~o3dgrasp.picking.sensor.RangeImage`, as ``pick`` bins the
   scan): per pixel the median distance from the sensor, outliers dropped, gaps filled.
2. **Normals** from a plane fitted to each pixel's 5 x 5 neighbourhood (box filters of
   the points' moments, then the smallest eigenvector), turned towards the sensor.
3. **The bin** is not a region: the points within :data:`FLOOR_MM` of ``--bin``'s floor
   or outside its walls; without ``--bin``, the floor is the largest region facing up at
   the lowest height.
4. **Regions**: two neighbouring pixels belong together when each lies within half a
   step of the other's tangent plane and their normals are within
   :data:`CREASE_DEG`; a sheet on another (a step of at least its thickness) and a bend
   separate them.  Connected components of at least :data:`MIN_REGION_MM2` are regions,
   each with a least-squares plane.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..picking.sensor import RangeImage, SensorView
from ..results.locating import LocateSettings
from ..results.picking import BinGeometry

__all__ = ["Region", "ScanScene", "read_scene"]

#: Points this near the bin's floor (or outside its walls) are the bin's, mm.
FLOOR_MM = 1.5
#: Neighbouring normals further apart than this are a crease (a bend), degrees.
CREASE_DEG = 20.0
#: Smaller regions are not looked at, mm².
MIN_REGION_MM2 = 120.0
#: A region whose points lie further than this from its plane (RMS) is not flat, mm.
MAX_PLANE_RMS_MM = 0.6


@dataclass(frozen=True, slots=True)
class Region:
    """A smooth region of the range image, with its plane (world, mm)."""

    pixels: np.ndarray
    centre_mm: np.ndarray
    normal: np.ndarray
    rms_mm: float
    area_mm2: float


@dataclass(frozen=True, slots=True)
class ScanScene:
    """The range image with its per-pixel points, normals and labels.

    ``points`` and ``normals`` are ``(H * W, 3)`` (NaN where the image has nothing);
    ``bin_mask`` marks the bin's pixels; ``labels`` each pixel's region (-1: none).
    ``pixel_area`` is the area of each pixel on its surface, mm².  ``scan_mm`` are the
    scan's points and ``point_pixel`` each one's pixel (-1: outside the image).
    """

    image: RangeImage
    points: np.ndarray
    normals: np.ndarray
    valid: np.ndarray
    bin_mask: np.ndarray
    labels: np.ndarray
    pixel_area: np.ndarray
    regions: tuple[Region, ...]
    scan_mm: np.ndarray
    point_pixel: np.ndarray
    floor: tuple[np.ndarray, np.ndarray] | None = None
    box: tuple[np.ndarray, np.ndarray] | None = None
    surface: tuple[np.ndarray, np.ndarray] | None = None
    """The seen pixels that are not the bin's and have a normal: points and normals."""
    point_order: np.ndarray | None = None
    """The scan's points (indices) ordered by pixel; those of pixel ``p`` are
    ``point_order[pixel_start[p]:pixel_start[p + 1]]``."""
    pixel_start: np.ndarray | None = None
    cache: dict = field(default_factory=dict, repr=False, compare=False)

    def surface_tree(self):
        """A k-d tree of :attr:`surface`'s points (built on first use)."""
        tree = self.cache.get("surface_tree")
        if tree is None:
            from scipy.spatial import cKDTree

            tree = self.cache["surface_tree"] = cKDTree(self.surface[0])
        return tree

    def window_points(self, bounds: tuple[int, int, int, int]) -> np.ndarray:
        """The scan's points (indices, ascending) whose pixel lies in the image rectangle
        ``rows r0:r1, columns c0:c1``."""
        r0, r1, c0, c1 = bounds
        w = self.shape[1]
        rows = np.arange(r0, r1)
        return _gathered(self.point_order, self.pixel_start[rows * w + c0], self.pixel_start[rows * w + c1])

    def outside(self, points_mm: np.ndarray, margin_mm: float) -> np.ndarray:
        """Which points lie in the bin's solid (below its floor, beyond a box's walls below
        its rim) by more than *margin_mm*: no part can be there."""
        out = np.zeros(len(points_mm), bool)
        if self.box is not None:
            lo, hi = self.box
            below_rim = points_mm[:, 2] < hi[2] - margin_mm  # above it, a part may stick out
            out |= below_rim & np.any(points_mm[:, :2] < lo[:2] - margin_mm, axis=1)
            out |= below_rim & np.any(points_mm[:, :2] > hi[:2] + margin_mm, axis=1)
            out |= points_mm[:, 2] < lo[2] - margin_mm
        if self.floor is not None:
            centre, normal = self.floor
            out |= (points_mm - centre) @ normal < -margin_mm
        return out

    @property
    def view(self) -> SensorView:
        return self.image.view

    @property
    def shape(self) -> tuple[int, int]:
        return self.image.shape


def _gathered(order: np.ndarray, first: np.ndarray, end: np.ndarray) -> np.ndarray:
    """The entries ``order[first[i]:end[i]]`` of every range, together and ascending."""
    count = end - first
    offsets = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
    return np.sort(order[np.repeat(first, count) + offsets])


def read_scene(
    points_mm: np.ndarray, settings: LocateSettings, bin_geometry: BinGeometry | None
) -> ScanScene:
    """Bin the scan, take the bin out and split the rest into regions."""
    view = SensorView.make(points_mm, up=settings.up, sensor_mm=settings.sensor_mm)
    image = RangeImage.build(points_mm, view, pixel_mm=settings.scan_pixel_mm)
    h, w = image.shape
    world, _ = _pixel_points(image)
    valid = np.isfinite(world[:, 0])
    window = int(np.clip(2 * round(2.5 / image.pixel_mm) + 1, 3, 7))
    normals = _normals(world.reshape(h, w, 3), view, window=window)
    rays = np.zeros_like(world)
    rays[valid] = view.directions(world[valid])
    cos = np.abs(np.einsum("ij,ij->i", np.nan_to_num(normals), rays))
    pixel_area = np.zeros(h * w)
    pixel_area[valid] = pixel_footprint(image, world[valid]) / np.maximum(cos[valid], 0.25)
    up = np.asarray(settings.up, np.float64)
    up = up / np.linalg.norm(up)
    bin_mask = _bin_pixels(world, valid, bin_geometry)
    # A pixel's point is its centre at the median depth: on a surface at an angle to the
    # rays it lies off the surface by up to half a pixel times the sine of that angle.
    slack = 0.5 * image.pixel_mm * np.sqrt(np.clip(1.0 - cos * cos, 0.0, 1.0))
    labels = _segment(world.reshape(h, w, 3), normals.reshape(h, w, 3), valid & ~bin_mask,
                      step_mm=settings.step_mm, slack_mm=slack.reshape(h, w))  # fmt: skip
    point_pixel, _, _ = image.lookup(points_mm)
    order = np.argsort(point_pixel, kind="stable")
    start = np.searchsorted(point_pixel[order], np.arange(h * w + 1))
    regions = _regions(labels, world, pixel_area)
    regions = _grow(regions, labels, world, usable=valid & ~bin_mask, shape=(h, w), step_mm=settings.step_mm,
                    image=image, raw=(points_mm, point_pixel, order, start))  # fmt: skip
    floor_plane = None
    if bin_geometry is None:
        floor = _floor_region(regions, up, float(np.nanmin(world @ up)) if valid.any() else 0.0)
        if floor is not None:
            bin_mask[regions[floor].pixels] = True
            labels[regions[floor].pixels] = -1
            r = regions[floor]
            floor_plane = (r.centre_mm, r.normal if r.normal @ up > 0 else -r.normal)
            regions = regions[:floor] + regions[floor + 1 :]
    box = bin_geometry.box_mm if bin_geometry is not None else None
    on_parts = np.flatnonzero(valid & ~bin_mask & np.isfinite(normals[:, 0]))
    return ScanScene(image, world, normals, valid, bin_mask, labels, pixel_area, tuple(regions),
                     points_mm, point_pixel, floor_plane, box,
                     (world[on_parts], normals[on_parts]), order, start)  # fmt: skip


def _pixel_points(image: RangeImage) -> tuple[np.ndarray, np.ndarray]:
    h, w = image.shape
    out = np.full((h * w, 3), np.nan)
    points, rc = image.pixel_centres()
    out[rc[:, 0] * w + rc[:, 1]] = points
    return out, rc


def pixel_footprint(image: RangeImage, points: np.ndarray) -> np.ndarray:
    """The area a pixel covers at each point, facing the sensor, mm²."""
    px2 = image.pixel_mm**2
    if image.view.orthographic:
        return np.full(len(points), px2)
    depth = (points - image.view.position_mm) @ image.view.axis
    return px2 * (depth / image.view.focal_mm) ** 2


def _normals(grid: np.ndarray, view: SensorView, *, window: int = 5) -> np.ndarray:
    """Per pixel the normal of the plane through its window's points, towards the sensor."""
    import cv2

    h, w, _ = grid.shape
    ok = np.isfinite(grid[..., 0])
    centre = np.where(ok[..., None], grid, 0.0)
    mean0 = np.nanmean(grid.reshape(-1, 3), axis=0) if ok.any() else np.zeros(3)
    p = np.where(ok[..., None], grid - mean0, 0.0)

    def box(a):
        return cv2.boxFilter(a.astype(np.float64), -1, (window, window), normalize=False,
                             borderType=cv2.BORDER_CONSTANT)  # fmt: skip

    n = box(ok.astype(np.float64))
    s = [box(p[..., i]) for i in range(3)]
    ss = {(i, j): box(p[..., i] * p[..., j]) for i in range(3) for j in range(i, 3)}
    with np.errstate(invalid="ignore", divide="ignore"):
        m = [si / n for si in s]
        cov = np.empty((h, w, 3, 3))
        for (i, j), sij in ss.items():
            cov[..., i, j] = cov[..., j, i] = sij / n - m[i] * m[j]
    good = ok & (n >= 4)
    out = np.full((h * w, 3), np.nan)
    c = cov.reshape(-1, 3, 3)[good.ravel()]
    _, vectors = np.linalg.eigh(np.nan_to_num(c))
    normal = vectors[:, :, 0]
    pts = centre.reshape(-1, 3)[good.ravel()]
    towards = -view.directions(pts)
    flip = np.einsum("ij,ij->i", normal, towards) < 0
    normal[flip] *= -1
    out[good.ravel()] = normal
    return out


def _bin_pixels(world, valid, bin_geometry: BinGeometry | None) -> np.ndarray:
    out = np.zeros(len(world), bool)
    if bin_geometry is None:
        return out
    p = world[valid]
    if bin_geometry.box_mm is not None:
        lo, hi = bin_geometry.box_mm
        inside = np.all((p >= lo + FLOOR_MM) & (p <= hi + [-FLOOR_MM, -FLOOR_MM, 1e9]), axis=1)
        out[np.flatnonzero(valid)] = ~inside
        return out
    from .._open3d import import_open3d

    o3d = import_open3d()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(bin_geometry.vertices_mm.astype(np.float32),
                        bin_geometry.triangles.astype(np.uint32))  # fmt: skip
    d = scene.compute_distance(o3d.core.Tensor(p.astype(np.float32))).numpy()
    out[np.flatnonzero(valid)] = d <= FLOOR_MM
    return out


def _segment(grid, normals, usable, *, step_mm: float, slack_mm: np.ndarray) -> np.ndarray:
    """Connected components of pixels that lie on one smooth surface (-1: none)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    h, w, _ = grid.shape
    ok = usable.reshape(h, w) & np.isfinite(normals[..., 0])
    cos_crease = math.cos(math.radians(CREASE_DEG))
    half = 0.5 * step_mm
    index = np.arange(h * w).reshape(h, w)
    rows, cols = [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a, b = neighbour_slices(h, w, dr, dc)
        both = ok[a] & ok[b]
        d = grid[b] - grid[a]
        na, nb = normals[a], normals[b]
        with np.errstate(invalid="ignore"):
            link = (
                both
                & (np.abs(np.einsum("...i,...i", d, na)) <= half + np.minimum(slack_mm[a], slack_mm[b]))
                & (np.abs(np.einsum("...i,...i", d, nb)) <= half + np.minimum(slack_mm[a], slack_mm[b]))
                & (np.einsum("...i,...i", na, nb) >= cos_crease)
            )
        rows.append(index[a][link])
        cols.append(index[b][link])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = coo_matrix((np.ones(len(r), np.int8), (r, c)), shape=(h * w, h * w))
    _, comp = connected_components(graph, directed=False)
    labels = np.where(ok.ravel(), comp, -1).astype(np.int64)
    return labels


def neighbour_slices(h: int, w: int, dr: int, dc: int) -> tuple[tuple, tuple]:
    """Slices ``a, b`` of an ``h x w`` image such that ``b`` is ``a`` moved by (dr, dc), dr >= 0."""
    a = (slice(0, h - dr), slice(max(0, -dc), w - max(0, dc)))
    b = (slice(dr, h), slice(max(0, dc), w - max(0, -dc)))
    return a, b


def _regions(labels: np.ndarray, world: np.ndarray, pixel_area: np.ndarray) -> list[Region]:
    """The components large enough, largest first, relabelled 0.. (others -1), with planes."""
    has = labels >= 0
    ids, inverse = np.unique(labels[has], return_inverse=True)
    area = np.bincount(inverse, weights=pixel_area[has], minlength=len(ids))
    order = np.lexsort((ids, -area))
    order = order[area[order] >= MIN_REGION_MM2]
    new = np.full(len(ids), -1, np.int64)
    new[order] = np.arange(len(order))
    flat = np.flatnonzero(has)
    labels[flat] = new[inverse]
    by = np.argsort(labels[flat], kind="stable")
    sorted_flat = flat[by]
    counts = np.bincount(labels[flat][labels[flat] >= 0], minlength=len(order))
    starts = np.searchsorted(labels[flat][by], np.arange(len(order)))
    out = []
    for k in range(len(order)):
        pix = sorted_flat[starts[k] : starts[k] + counts[k]]
        centre, normal, rms = fit_plane(world[pix])
        out.append(Region(pix, centre, normal, rms, float(pixel_area[pix].sum())))
    return out


def plane_area(image: RangeImage, points: np.ndarray, normal: np.ndarray) -> float:
    """The area of the pixels whose points are *points* on the plane of *normal*, mm²."""
    return float(pixel_areas_on_plane(image, points, normal).sum())


def pixel_areas_on_plane(image: RangeImage, points: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Each pixel's area on the plane of *normal* (the pixels' points *points*): its
    footprint over the cosine between the plane and its ray (at least 0.2), mm²."""
    cos = np.maximum(np.abs(image.view.directions(points) @ normal), 0.2)
    return pixel_footprint(image, points) / cos


def _grow(regions, labels, world, *, usable, shape, step_mm: float, image, raw, rounds: int = 3):
    """Add to each region the unlabelled pixels next to it that lie on its plane (within
    half a step): the rim whose normals straddle an edge."""
    if not regions:
        return regions
    h, w = shape
    centres = np.array([r.centre_mm for r in regions])
    normals = np.array([r.normal for r in regions])
    lab = labels.reshape(h, w)
    for _ in range(rounds):
        free = usable.reshape(h, w) & (lab < 0)
        grown = False
        for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0)):
            src = np.full((h, w), -1, np.int64)
            rs = slice(max(dr, 0), h + min(dr, 0))
            rd = slice(max(-dr, 0), h + min(-dr, 0))
            cs = slice(max(dc, 0), w + min(dc, 0))
            cd = slice(max(-dc, 0), w + min(-dc, 0))
            src[rd, cd] = lab[rs, cs]
            cand = np.flatnonzero((free & (src >= 0)).ravel())
            if not len(cand):
                continue
            k = src.ravel()[cand]
            d = np.einsum("ij,ij->i", world[cand] - centres[k], normals[k])
            ok = np.abs(d) <= 0.5 * step_mm
            lab.ravel()[cand[ok]] = k[ok]
            free.ravel()[cand[ok]] = False
            grown |= bool(ok.any())
        if not grown:
            break
    flat = labels
    points, point_pixel, point_order, pixel_start = raw
    by_pixel = (point_order, pixel_start)
    owner = np.full(len(flat) + 1, -1, np.int64)
    owner[:-1] = flat
    by_region = owner[point_pixel]  # point_pixel -1 -> the sentinel
    order = np.argsort(by_region, kind="stable")
    starts = np.searchsorted(by_region[order], np.arange(len(regions) + 1))
    pixel_order = np.argsort(flat, kind="stable")
    pixel_starts = np.searchsorted(flat[pixel_order], np.arange(len(regions) + 1))
    out = []
    for k, r in enumerate(regions):
        pix = pixel_order[pixel_starts[k] : pixel_starts[k + 1]]
        plane = refit_plane(points[order[starts[k] : starts[k + 1]]],
                            *fit_plane(world[pix])[:2], step_mm=step_mm)  # fmt: skip
        out += _split(pix, plane, shape, world, image=image, points=points,
                      by_pixel=by_pixel, step_mm=step_mm)  # fmt: skip
    out.sort(key=lambda r: -r.area_mm2)
    return [r for r in out if r.area_mm2 >= MIN_REGION_MM2]


def _slack(image, points, normal) -> np.ndarray:
    """How far a pixel's point may lie off a plane of *normal* for its pixel's size."""
    cos = np.abs(image.view.directions(points) @ normal)
    return 0.5 * image.pixel_mm * np.sqrt(np.clip(1.0 - cos * cos, 0.0, 1.0))


def fit_plane_raw(points, by_pixel, pixels, *, centre, normal, step_mm: float):
    """The plane of the scan's own points in *pixels* (*by_pixel*: the points' indices
    ordered by pixel, and where each pixel's start), near a first plane."""
    order, start = by_pixel
    return refit_plane(points[_gathered(order, start[pixels], start[pixels + 1])], centre, normal,
                       step_mm=step_mm)  # fmt: skip


#: How many times a region is split: a piece split off is split again while it holds a
#: second plane (three sheets stacked, ...).
MAX_SPLITS = 4


def _split(pixels, plane, shape, world, *, image, points, by_pixel, step_mm: float,
           depth: int = 0) -> list[Region]:  # fmt: skip
    """*pixels* with their *plane* as regions: the pixels off it by more than half a step
    (a sheet on this one, joined where both sides' normals straddle the step) are split
    off in 8-connected pieces, each with its own plane and split the same way in turn."""
    from scipy import ndimage

    centre, normal, rms = plane
    off = np.abs((world[pixels] - centre) @ normal) > 0.5 * step_mm + _slack(image, world[pixels], normal)
    on = pixels[~off]
    # A split piece that is nearly all off its own plane is kept whole.
    if not off.any() or depth >= MAX_SPLITS or (depth > 0 and len(on) < 3):
        return [Region(pixels, centre, normal, rms, plane_area(image, world[pixels], normal))]
    out = []
    if len(on) >= 3:
        centre, normal, rms = fit_plane_raw(points, by_pixel, on, centre=centre, normal=normal, step_mm=step_mm)
        out.append(Region(on, centre, normal, rms, plane_area(image, world[on], normal)))
    # The pieces off the plane, 8-connected, labelled in the region's box (raster order).
    w = shape[1]
    rows, cols = np.divmod(pixels[off], w)
    r0, c0 = int(rows.min()), int(cols.min())
    mask = np.zeros((int(rows.max()) - r0 + 1, int(cols.max()) - c0 + 1), bool)
    mask[rows - r0, cols - c0] = True
    lab, count = ndimage.label(mask, structure=np.ones((3, 3)))
    pr, pc = np.nonzero(lab)
    which = lab[pr, pc]
    flat = (pr + r0) * w + (pc + c0)
    by = np.argsort(which, kind="stable")
    bounds = np.searchsorted(which[by], np.arange(1, count + 2))
    for k in range(count):
        piece = flat[by[bounds[k] : bounds[k + 1]]]
        if len(piece) < 3:
            continue
        first = fit_plane(world[piece])
        piece_plane = fit_plane_raw(points, by_pixel, piece, centre=first[0], normal=first[1], step_mm=step_mm)
        out += _split(piece, piece_plane, shape, world, image=image, points=points,
                      by_pixel=by_pixel, step_mm=step_mm, depth=depth + 1)  # fmt: skip
    return out


def refit_plane(points, centre, normal, *, step_mm: float):
    """The plane of the scan's own points, found robustly: of a first plane and planes
    through random triples of points (a fixed seed), the one with the most points within
    a quarter step, fitted again to those.  Pixel centres lie off a steep surface by up to
    half a pixel, and a region joined across a step holds two planes; the points do not
    mislead it."""
    if len(points) < 10:
        return centre, normal, 0.0
    rng = np.random.default_rng(0)
    sample = points[:: max(1, len(points) // 4000)]
    triples = sample[rng.integers(0, len(sample), (64, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    length = np.linalg.norm(normals, axis=1)
    ok = length > 1e-9
    normals = np.concatenate([normal[None], normals[ok] / length[ok, None]])
    origins = np.concatenate([centre[None], triples[ok, 0]])
    band = 0.25 * step_mm
    offsets = np.einsum("nk,nk->n", origins, normals)
    dist = np.abs(sample @ normals.T - offsets)
    best = int(np.argmax((dist <= band).sum(axis=0)))
    near = np.abs((points - origins[best]) @ normals[best]) <= 2.0 * band
    if near.sum() < 10:
        return centre, normal, 0.0
    c, n, _ = fit_plane(points[near])
    near = np.abs((points - c) @ n) <= 2.0 * band
    return fit_plane(points[near]) if near.sum() >= 10 else (c, n, 0.0)


def fit_plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Least-squares plane: centre, unit normal (sign as it comes), RMS distance."""
    centre = points.mean(axis=0)
    q = points - centre
    _, s, vt = np.linalg.svd(q.T @ q)
    normal = vt[2]
    rms = float(np.sqrt(max(s[2], 0.0) / len(points)))
    return centre, normal, rms


def _floor_region(regions: list[Region], up: np.ndarray, lowest: float) -> int | None:
    """Without ``--bin``: the largest region facing up within 10 mm of the lowest point."""
    best = None
    for k, r in enumerate(regions):
        if abs(float(r.normal @ up)) < math.cos(math.radians(10.0)):
            continue
        if float(r.centre_mm @ up) > lowest + 10.0:
            continue
        if best is None or r.area_mm2 > regions[best].area_mm2:
            best = k
    return best
