"""The bin's scan split into the surfaces a model-free pick may grasp (``pick --model-free``).

The scan is binned into the sensor's range image and split as ``locate`` splits it
(:func:`o3dgrasp.locating.scene.read_scene`): per-pixel points and normals, the bin's
floor and walls taken out, and the rest cut into connected smooth regions at depth
steps (a sheet on another is at least one thickness higher; a rib is a step) and at
creases.  Each region takes in its rim (the pixels within :data:`RIM_PX` on its plane)
and is cut into its connected pieces.  Each keeps:

- its **area** on the surface (each pixel's footprint over the cosine between its ray and
  the region's plane) and its **centroid**, the area-weighted mean of its pixels'
  points;
- its **normal** (the least-squares plane's, towards the sensor) and a frame
  ``world_from_region`` (origin at the centroid, z along the normal);
- its **part**: regions that meet at a crease are one bent sheet (:func:`_parts`), with
  their area together and their joint area centroid as its centre of gravity;
- whether that part is **bounded** (:func:`_part_bounded`): the pixels just outside it
  are a step down (to what lies below, through a hole) or the bin, bar a few, and it
  rests on something near below its border.  A border under a higher surface (the part
  goes on under another), at the same height (a neighbour touching it), into pixels
  with no data (a wall seen edge-on) or off the image leaves its extent, and so its
  mass, unknown; so does a sheet whose every border drops far (held by what the sensor
  does not see: a bracket's flange on its web);
- its **mesh**: its pixels' points as a height field (two triangles per 2 x 2 block of
  its pixels, the heights averaged over :data:`SMOOTH_PX` pixels), in the region's
  frame, the surface the grasps are computed on.

What the sensor cannot see is not weighed (docs/picking.md, "Model-free picking",
limits).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..results.locating import LocateSettings
from ..results.picking import BinGeometry, SurfaceRegion

__all__ = ["OPEN_SHARE", "UNDER_SHARE", "SurfaceRegion", "scan_regions"]

#: At most this share of a bounded region's border pixels may be other than a step down
#: or the bin (pixels on the edge's face at the region's height, edge pixels with no
#: data) ...
OPEN_SHARE = 0.15
#: ... and at most this share under a higher surface (noise).
UNDER_SHARE = 0.02
#: The region takes in the pixels on its plane this many pixels around it before its
#: border is judged.
RIM_PX = 3
#: A bounded part rests on something: the drop beyond its border is at most this (at
#: this percentile of its border's drops), mm.
SUPPORT_MM = 10.0
SUPPORT_PERCENTILE = 2.0
#: A border pixel is closed when a step down or the bin is within this many pixels.
CLOSE_PX = 2
#: The mesh's heights are averaged over this many pixels square.
SMOOTH_PX = 5
#: Two regions are one bent part when they meet at a crease: their planes at least this
#: far apart, degrees, ...
JOIN_DEG = 10.0
#: ... the line where the planes meet within this (and a pixel) of the pixels of each
#: within JOIN_PX of the other (of JOIN_PERCENTILE % of them: a wall seen steeply shows
#: its far side near the other region too), at least JOIN_MIN_PX of those each, and the
#: two that far apart at the nearest, mm.
JOIN_MM = 2.0
JOIN_PERCENTILE = 10.0
JOIN_PX = 3
JOIN_MIN_PX = 8
#: Regions smaller than this are not grasped, mm².
MIN_AREA_MM2 = 150.0


@dataclass(frozen=True, slots=True)
class ScanRegions:
    """The scan's range image and its regions."""

    image: object
    regions: tuple[SurfaceRegion, ...]


def scan_regions(
    scan_mm: np.ndarray,
    *,
    bin_geometry: BinGeometry,
    up=(0.0, 0.0, 1.0),
    sensor_mm=None,
    step_mm: float = 0.8,
    scan_pixel_mm: float | None = None,
) -> ScanRegions:
    """Split the scan (world frame, mm) into :class:`SurfaceRegion` objects, largest first."""
    from ..locating.scene import pixel_areas_on_plane, read_scene

    settings = LocateSettings(
        up=tuple(float(x) for x in up),
        sensor_mm=None if sensor_mm is None else tuple(float(x) for x in sensor_mm),
        step_mm=step_mm,
        scan_pixel_mm=scan_pixel_mm,
    )
    scene = read_scene(scan_mm, settings, bin_geometry)
    h, w = scene.shape
    towards_up = np.asarray(up, np.float64) / np.linalg.norm(up)
    kept = []  # (pixels with the rim, centroid, normal, area)
    meshes = []  # (world_from_region, vertices, triangles)
    for r in scene.regions:
        if r.area_mm2 < MIN_AREA_MM2:
            continue
        normal = _towards_sensor(scene, r.normal, r.centre_mm)
        grown = _with_rim(scene, r.pixels, r.centre_mm, normal, step_mm=step_mm)
        for pixels in _pieces(grown, (h, w)):  # apart in the image: not one sheet
            area = pixel_areas_on_plane(scene.image, scene.points[pixels], normal)
            if area.sum() < MIN_AREA_MM2:
                continue
            centroid = (scene.points[pixels] * area[:, None]).sum(axis=0) / area.sum()
            frame = _region_frame(centroid, normal, towards_up)
            mesh = _height_field(pixels, scene.points[pixels], (h, w), frame)
            if len(mesh[1]):  # not a thread of pixels
                kept.append((pixels, centroid, normal, float(area.sum())))
                meshes.append((frame, *mesh))
    order = sorted(range(len(kept)), key=lambda k: (-kept[k][3], int(kept[k][0][0])))
    kept, meshes = [kept[k] for k in order], [meshes[k] for k in order]
    near = [_near(p, (h, w)) for p, _, _, _ in kept]
    part = _parts(scene, kept, near)
    out = []
    for k, (pixels, centroid, normal, area) in enumerate(kept):
        mates = [j for j in range(len(kept)) if part[j] == part[k]]
        bounded = _part_bounded(scene, kept, near, mates, step_mm=step_mm)
        total = sum(kept[j][3] for j in mates)
        cog = sum(kept[j][1] * kept[j][3] for j in mates) / total
        frame, vertices, triangles = meshes[k]
        ident = f"region_{k + 1}"
        out.append(SurfaceRegion(ident, pixels, area, centroid, normal, bounded, frame, vertices,
                                 triangles, f"part_{part[k] + 1}", total, cog))  # fmt: skip
    return ScanRegions(scene.image, tuple(out))


def _pieces(pixels: np.ndarray, shape) -> list[np.ndarray]:
    """*pixels* (flat) split into their 8-connected pieces, each ascending."""
    import cv2

    w = shape[1]
    rows, cols = np.divmod(pixels, w)
    r0, c0 = int(rows.min()), int(cols.min())
    mask = np.zeros((int(rows.max()) - r0 + 1, int(cols.max()) - c0 + 1), np.uint8)
    mask[rows - r0, cols - c0] = 1
    count, labels = cv2.connectedComponents(mask, connectivity=8)
    if count <= 2:
        return [pixels]
    which = labels[rows - r0, cols - c0]
    return [pixels[which == k] for k in range(1, count)]


def _near(pixels: np.ndarray, shape) -> np.ndarray:
    """The pixels (flat, ascending) within :data:`JOIN_PX` of *pixels* (a square), them too."""
    import cv2

    h, w = shape
    rows, cols = np.divmod(pixels, w)
    pad = JOIN_PX + 1
    r0, c0 = max(int(rows.min()) - pad, 0), max(int(cols.min()) - pad, 0)
    r1, c1 = min(int(rows.max()) + pad + 1, h), min(int(cols.max()) + pad + 1, w)
    mask = np.zeros((r1 - r0, c1 - c0), np.uint8)
    mask[rows - r0, cols - c0] = 1
    grown = cv2.dilate(mask, np.ones((2 * JOIN_PX + 1, 2 * JOIN_PX + 1), np.uint8))
    rr, cc = np.nonzero(grown)
    return (rr + r0) * w + (cc + c0)


def _parts(scene, kept, near) -> np.ndarray:
    """Which part each region belongs to (an index): regions meeting at a crease (their
    planes at least :data:`JOIN_DEG` apart, their line of intersection near both where
    they meet, and they touch: :data:`JOIN_MM`) are one part, a bent sheet."""
    from scipy.spatial import cKDTree

    n = len(kept)
    parent = np.arange(n)

    def root(i):
        while parent[i] != i:
            i = parent[i]
        return i

    owner = np.full(scene.valid.size, -1, np.int64)
    for k, (pixels, _, _, _) in enumerate(kept):
        owner[pixels[owner[pixels] < 0]] = k
    reach = JOIN_MM + scene.image.pixel_mm
    for k in range(n):
        around = np.unique(owner[near[k]])
        for j in around[around > k]:
            pk, ck, nk, _ = kept[k]
            pj, cj, nj, _ = kept[j]
            cross = np.cross(nk, nj)
            if np.linalg.norm(cross) < np.sin(np.radians(JOIN_DEG)):
                continue
            u = cross / np.linalg.norm(cross)
            p0 = np.linalg.solve(np.stack([nk, nj, u]), [nk @ ck, nj @ cj, u @ ck])
            facing = [pk[np.isin(pk, near[j])], pj[np.isin(pj, near[k])]]
            if min(len(f) for f in facing) < JOIN_MIN_PX:
                continue
            a, b = scene.points[facing[0]], scene.points[facing[1]]
            off = [np.percentile(np.linalg.norm(np.cross(x - p0, u), axis=1), JOIN_PERCENTILE)
                   for x in (a, b)]  # fmt: skip
            if max(off) <= reach and cKDTree(b).query(a)[0].min() <= reach:
                parent[root(j)] = root(k)
    roots = np.array([root(i) for i in range(n)], np.int64)
    return np.unique(roots, return_inverse=True)[1].ravel()


def _towards_sensor(scene, normal: np.ndarray, point: np.ndarray) -> np.ndarray:
    towards = -scene.view.directions(point[None])[0]
    return normal if normal @ towards >= 0 else -normal


def _region_frame(centroid: np.ndarray, normal: np.ndarray, up: np.ndarray) -> np.ndarray:
    """``world_from_region``: z along *normal*, x the world x made perpendicular (else y)."""
    helper = np.eye(3)[0] if abs(normal[0]) < 0.9 else np.eye(3)[1]
    x = helper - (helper @ normal) * normal
    x /= np.linalg.norm(x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, np.cross(normal, x), normal, centroid
    return m


def _height_field(pixels: np.ndarray, points: np.ndarray, shape, frame: np.ndarray):
    """The region's pixels as a mesh in its frame: a vertex per pixel, two triangles per
    2 x 2 block of its pixels (one where three are)."""
    from .sensor import block_triangles

    h, w = shape
    rows, cols = np.divmod(pixels, w)
    triangles = block_triangles(rows, cols, shape)
    local = (points - frame[:3, 3]) @ frame[:3, :3]
    local[:, 2] = _smoothed(local[:, 2], rows, cols, (h, w))
    # Triangles wound so that their normals face the sensor (+z of the region's frame).
    v = local[triangles]
    flip = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])[:, 2] < 0
    triangles[flip] = triangles[flip][:, [0, 2, 1]]
    return local, triangles


def _smoothed(z: np.ndarray, rows, cols, shape) -> np.ndarray:
    """The heights *z* of the region's pixels averaged over each pixel's
    :data:`SMOOTH_PX` x :data:`SMOOTH_PX` neighbours in the region: the scan's noise along
    the rays (a few tenths of a mm) would tilt each triangle by degrees, and grasps are
    aimed along the surface's normal."""
    import cv2

    r0, c0 = int(rows.min()), int(cols.min())
    hh, ww = int(rows.max()) - r0 + 1, int(cols.max()) - c0 + 1
    total = np.zeros((hh, ww), np.float64)
    count = np.zeros((hh, ww), np.float64)
    total[rows - r0, cols - c0] = z
    count[rows - r0, cols - c0] = 1.0
    k = (SMOOTH_PX, SMOOTH_PX)
    total = cv2.boxFilter(total, -1, k, normalize=False, borderType=cv2.BORDER_CONSTANT)
    count = cv2.boxFilter(count, -1, k, normalize=False, borderType=cv2.BORDER_CONSTANT)
    return total[rows - r0, cols - c0] / count[rows - r0, cols - c0]


def _window(scene, pixels: np.ndarray, pad: int):
    """The image window around *pixels* grown by *pad*: its flat pixels (0 off the image),
    which are on the image, and *pixels*' (row, column) in it."""
    h, w = scene.shape
    rows, cols = np.divmod(pixels, w)
    r0, c0 = int(rows.min()) - pad, int(cols.min()) - pad
    rr, cc = np.mgrid[r0 : int(rows.max()) + pad + 1, c0 : int(cols.max()) + pad + 1]
    on_image = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
    return np.where(on_image, rr * w + cc, 0), on_image, (rows - r0, cols - c0)


def _classes(scene, flat, on_image, centroid, normal, *, step_mm: float):
    """Per window pixel: on the region's plane (within a step), a step down or the bin, and
    under a higher surface."""
    with np.errstate(invalid="ignore"):
        height = np.where(on_image, (scene.points[flat] - centroid) @ normal, np.nan)
        usable = on_image & scene.valid[flat] & ~scene.bin_mask[flat]
        level = usable & (np.abs(height) <= step_mm)
        closed = on_image & (scene.bin_mask[flat] | (usable & (height < -step_mm)))
        under = usable & (height > step_mm)
    return level, closed, under


def _with_rim(scene, pixels: np.ndarray, centroid, normal, *, step_mm: float) -> np.ndarray:
    """The region with the pixels within :data:`RIM_PX` of it on its plane (its rim, where
    the pixels straddle an edge and their normals tilt, and single pixels inside it the
    segmentation left out for their noise): flat, ascending."""
    flat, on_image, (rows, cols) = _window(scene, pixels, RIM_PX + 2)
    level, _, _ = _classes(scene, flat, on_image, centroid, normal, step_mm=step_mm)
    inside = np.zeros(flat.shape, bool)
    inside[rows, cols] = True
    for _ in range(RIM_PX):
        inside |= _next_to(inside) & level
    return np.sort(flat[inside])


def _part_bounded(scene, kept, near, mates: list[int], *, step_mm: float) -> bool:
    """Whether the part of regions *mates* is bounded: of the pixels next to its regions
    (4-neighbours, and the image's edge; not those near another of its regions), all but
    :data:`OPEN_SHARE` are a step down or the bin, at most :data:`UNDER_SHARE` under a
    higher surface, and it rests on something (:data:`SUPPORT_MM`)."""
    count = open_ = under_ = 0
    drops = []
    for k in mates:
        pixels, centroid, normal, _ = kept[k]
        flat, on_image, (rows, cols) = _window(scene, pixels, 2 + CLOSE_PX)
        _, closed, under = _classes(scene, flat, on_image, centroid, normal, step_mm=step_mm)
        with np.errstate(invalid="ignore"):
            below = np.where(on_image & scene.valid[flat], (centroid - scene.points[flat]) @ normal, np.nan)
        inside = np.zeros(flat.shape, bool)
        inside[rows, cols] = True
        ring = _next_to(inside) & ~inside
        # A border pixel is closed when a step down or the bin is within CLOSE_PX of it
        # (an edge pixel straddles the edge); a pixel higher than the region counts when
        # a neighbour is higher too (one outlier is noise).
        closed = _dilated(closed, CLOSE_PX)
        under &= _count3(under) >= 2
        for j in mates:
            if j != k:
                ring &= ~(np.isin(flat, near[j]) & on_image)
        count += int(ring.sum())
        open_ += int((ring & ~closed).sum())
        under_ += int((ring & under).sum())
        beyond = _dilated(ring, CLOSE_PX) & ~inside
        drops.append(below[beyond & np.isfinite(below) & (below > step_mm)])
    drops = np.concatenate(drops)
    # A sheet rests on something: somewhere along its border what lies beyond is near
    # below it.  A sheet whose every border drops far is held by what the sensor does not
    # see (a bracket's upper flange on its web, a channel's web on its walls hanging down).
    resting = len(drops) > 0 and float(np.percentile(drops, SUPPORT_PERCENTILE)) <= SUPPORT_MM
    return bool(count) and resting and under_ <= UNDER_SHARE * count and open_ <= OPEN_SHARE * count


def _dilated(mask: np.ndarray, px: int) -> np.ndarray:
    import cv2

    kernel = np.ones((2 * px + 1, 2 * px + 1), np.uint8)
    return cv2.dilate(mask.astype(np.uint8), kernel).astype(bool)


def _count3(mask: np.ndarray) -> np.ndarray:
    """How many of each pixel's 3 x 3 neighbourhood (itself included) are in *mask*."""
    import cv2

    return cv2.boxFilter(mask.astype(np.uint8), cv2.CV_16U, (3, 3), normalize=False,
                         borderType=cv2.BORDER_CONSTANT)  # fmt: skip


def _next_to(mask: np.ndarray) -> np.ndarray:
    """The pixels with a 4-neighbour in *mask* (the mask itself included)."""
    out = mask.copy()
    out[1:] |= mask[:-1]
    out[:-1] |= mask[1:]
    out[:, 1:] |= mask[:, :-1]
    out[:, :-1] |= mask[:, 1:]
    return out
