"""The bin's scan split into the surfaces a model-free pick may grasp (``pick --model-free``).

The scan is binned into the sensor's range image and split as ``locate`` splits it
(:func:`o3dgrasp.locating.scene.read_scene`): per-pixel points and normals, the bin's
floor and walls taken out, and the rest cut into connected smooth regions at depth
steps (a sheet on another is at least one thickness higher; a rib is a step) and at
creases.  Each region keeps:

- its **area** on the surface (each pixel's footprint over the cosine of its tilt) and
  its **centroid**, the area-weighted mean of its pixels' points: the centre of gravity
  of a sheet of even thickness with that outline;
- its **normal** (the least-squares plane's, towards the sensor) and a frame
  ``world_from_region`` (origin at the centroid, z along the normal);
- whether it is **bounded**: every pixel just outside it (4-neighbours) is a step down
  (to what lies below, through a hole) or the bin, up to :data:`OPEN_SHARE` of them (a
  few pixels of noise).  A border under a higher surface (the part goes on under
  another), at the same height (a bend, a neighbour touching it), into pixels with no
  data (a wall seen edge-on, a shadow) or off the image leaves the part's extent, and so
  its mass, unknown;
- its **mesh**: its pixels' points as a height field (two triangles per 2 x 2 block of
  its pixels), in the region's frame, the surface the grasps are computed on.

What the sensor cannot see is not known: a flange hanging straight down under a region
(a channel upside down) looks like a step down, and the region is then taken for a flat
sheet lighter than the part (docs/picking.md, "Model-free picking", limits).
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
#: The mesh's heights are averaged over this many pixels square.
SMOOTH_PX = 5
#: Regions smaller than this are not grasped, mm².
MIN_AREA_MM2 = 150.0


@dataclass(frozen=True, slots=True)
class ScanRegions:
    """The scan's range image and its regions."""

    image: object
    regions: tuple[SurfaceRegion, ...]
    bin_mask: np.ndarray
    labels: np.ndarray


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
    from ..locating.scene import read_scene

    settings = LocateSettings(
        up=tuple(float(x) for x in up),
        sensor_mm=None if sensor_mm is None else tuple(float(x) for x in sensor_mm),
        step_mm=step_mm,
        scan_pixel_mm=scan_pixel_mm,
    )
    scene = read_scene(scan_mm, settings, bin_geometry)
    h, w = scene.shape
    towards_up = np.asarray(up, np.float64) / np.linalg.norm(up)
    out = []
    for r in scene.regions:
        if r.area_mm2 < MIN_AREA_MM2:
            continue
        normal = _towards_sensor(scene, r.normal, r.centre_mm)
        pixels, bounded = _grown(scene, r.pixels, r.centre_mm, normal, step_mm=step_mm)
        pts = scene.points[pixels]
        area = scene.pixel_area[pixels]
        centroid = (pts * area[:, None]).sum(axis=0) / area.sum()
        frame = _region_frame(centroid, normal, towards_up)
        vertices, triangles = _height_field(pixels, pts, (h, w), frame)
        if not len(triangles):
            continue
        ident = f"region_{len(out) + 1}"
        out.append(SurfaceRegion(ident, pixels, float(area.sum()), centroid, normal, bounded,
                                 frame, vertices, triangles))  # fmt: skip
    return ScanRegions(scene.image, tuple(out), scene.bin_mask, scene.labels)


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
    h, w = shape
    rows, cols = np.divmod(pixels, w)
    index = np.full((h + 1, w + 1), -1, np.int64)
    index[rows, cols] = np.arange(len(pixels))
    a, b = index[:-1, :-1], index[:-1, 1:]
    c, d = index[1:, :-1], index[1:, 1:]
    va, vb, vc, vd = a >= 0, b >= 0, c >= 0, d >= 0
    four = va & vb & vc & vd
    tris = [np.stack([a[four], d[four], b[four]], axis=1), np.stack([a[four], c[four], d[four]], axis=1)]
    three = (va.astype(int) + vb + vc + vd) == 3
    for missing, corners in ((va, (b, c, d)), (vb, (a, c, d)), (vc, (a, d, b)), (vd, (a, c, b))):
        m = three & ~missing
        tris.append(np.stack([k[m] for k in corners], axis=1))
    triangles = np.concatenate(tris).astype(np.int64)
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


def _grown(scene, pixels: np.ndarray, centroid, normal, *, step_mm: float):
    """The region with the pixels within :data:`RIM_PX` of it on its plane (its rim, where
    the pixels straddle an edge and their normals tilt, and single pixels inside it the
    segmentation left out for their noise), and whether it is bounded: all but
    :data:`OPEN_SHARE` of the pixels next to that (4-neighbours, and the image's edge) are
    a step down or the bin, at most :data:`UNDER_SHARE` under a higher surface.  Returns
    the pixels (flat, ascending) and the verdict."""
    h, w = scene.shape
    rows, cols = np.divmod(pixels, w)
    pad = RIM_PX + 2
    r0, c0 = int(rows.min()) - pad, int(cols.min()) - pad
    r1, c1 = int(rows.max()) + pad + 1, int(cols.max()) + pad + 1
    rr, cc = np.mgrid[r0:r1, c0:c1]
    on_image = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
    flat = np.where(on_image, rr * w + cc, 0)
    with np.errstate(invalid="ignore"):
        height = np.where(on_image, (scene.points[flat] - centroid) @ normal, np.nan)
        usable = on_image & scene.valid[flat] & ~scene.bin_mask[flat]
        level = usable & (np.abs(height) <= step_mm)
        closed = on_image & (scene.bin_mask[flat] | (usable & (height < -step_mm)))
        under = usable & (height > step_mm)
    inside = np.zeros(rr.shape, bool)
    inside[rows - r0, cols - c0] = True
    for _ in range(RIM_PX):
        inside |= _next_to(inside) & level
    ring = _next_to(inside) & ~inside
    count = int(ring.sum())
    bounded = bool(
        int((ring & under).sum()) <= UNDER_SHARE * count
        and int((ring & ~closed).sum()) <= OPEN_SHARE * count
    )
    return np.sort(flat[inside]), bounded


def _next_to(mask: np.ndarray) -> np.ndarray:
    """The pixels with a 4-neighbour in *mask* (the mask itself included)."""
    out = mask.copy()
    out[1:] |= mask[:-1]
    out[:-1] |= mask[1:]
    out[:, 1:] |= mask[:, :-1]
    out[:, :-1] |= mask[:, 1:]
    return out
