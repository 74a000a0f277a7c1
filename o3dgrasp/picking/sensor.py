"""The sensor's view of a bin: the scan as a range image, and as a surface to cast rays at.

A scan (world frame, mm) is binned on the sensor's image grid, keeping per pixel the
median distance from the sensor (:class:`RangeImage`).  Pixels with no neighbour at a
similar distance are dropped as outliers, and a pixel with no point whose neighbours
mostly have one is filled with the nearest of them (sampling gaps).  What the sensor sees
is then the first surface along each of its rays; everything behind it is unknown and is
treated as occupied: :meth:`RangeImage.surface` meshes the pixels as a height field seen
from the sensor (neighbouring pixels are joined whatever their distance, so steps become
steep walls), and a point is :meth:`~RangeImage.behind` the surface when it lies farther
from the sensor than the surface at its pixel.

Two sensor models (:class:`SensorView`):

* **orthographic** (no position: a sensor far above along *up*): rays along -up, image
  axes ``e1, e2`` perpendicular to it, depth = distance along -up from the scan's top;
* **perspective** (a position ``s``): rays from ``s``; the image plane is perpendicular to
  the axis from ``s`` to the scan's median point, at the median distance ``f`` (so image
  coordinates are mm at the scan), ``u = f (q . e1) / (q . axis)`` with ``q = p - s``,
  and depth is the range ``|q|``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import InvalidInputError

__all__ = ["RangeImage", "SensorView", "block_triangles"]

#: The range image's pixel, in point spacings (on a surface facing the sensor, about two
#: points per pixel: few pixels without one, and outlines resolved to a point spacing).
PIXEL_SPACINGS = 1.5
#: The range image may have at most this many pixels.
MAX_PIXELS = 16_000_000
#: A pixel is kept when at least this many of its 8 neighbours lie within the support
#: distance of it (else it is an outlier: a stray point with nothing around it).
_MIN_SUPPORT = 2
#: An empty pixel with at least this many of its 8 neighbours seen is a sampling gap.
_MIN_GAP_NEIGHBOURS = 4
_NEIGHBOURS = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]
#: Slope allowance of a depth comparison is capped at tan(76 deg): steeper is edge-on.
_MAX_TAN = 4.0


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


@dataclass(frozen=True, slots=True)
class SensorView:
    """Where the sensor is and how its image maps to the world (see the module docstring).

    Attributes
    ----------
    axis : (3,) float64
        The direction the sensor looks (orthographic: -up).
    e1, e2 : (3,) float64
        Image axes, perpendicular to ``axis``.
    position_mm : (3,) float64 or None
        The sensor (perspective); None for an orthographic view.
    reference_mm : float
        Orthographic: the depth origin along ``axis``.
    focal_mm : float
        Perspective: the image plane's distance from the sensor.
    """

    axis: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    position_mm: np.ndarray | None = None
    reference_mm: float = 0.0
    focal_mm: float = 1.0

    @classmethod
    def make(cls, points_mm: np.ndarray, *, up, sensor_mm=None) -> SensorView:
        """The view of a sensor at *sensor_mm* (None: far above along *up*) on *points_mm*."""
        up = _unit(up)
        if sensor_mm is None:
            axis = -up
            e1, e2 = _image_axes(axis)
            reference = float((points_mm @ axis).min()) - 1.0
            return cls(axis, e1, e2, None, reference, 1.0)
        s = np.asarray(sensor_mm, dtype=np.float64)
        centre = np.median(points_mm, axis=0)
        if not np.linalg.norm(centre - s) > 0:
            raise InvalidInputError("`--sensor` lies at the middle of the scan")
        axis = _unit(centre - s)
        e1, e2 = _image_axes(axis)
        w = (points_mm - s) @ axis
        if not (w > 0).mean() > 0.5:
            raise InvalidInputError(
                f"`--sensor` {s.tolist()}: most of the scan lies behind the sensor"
            )
        return cls(axis, e1, e2, s, 0.0, float(np.median(w[w > 0])))

    @property
    def orthographic(self) -> bool:
        return self.position_mm is None

    def to_image(self, points_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image coordinates ``(M, 2)`` (mm) and depth ``(M,)`` of world points (NaN behind)."""
        p = np.asarray(points_mm, dtype=np.float64)
        axes = np.stack([self.e1, self.e2, self.axis], axis=1)  # one product for all three
        # einsum, not matmul: BLAS threads for an (N, 3) x (3, 3) product only cost time.
        if self.orthographic:
            local = np.einsum("...j,jk->...k", p, axes)
            return local[..., :2], local[..., 2] - self.reference_mm
        q = p - self.position_mm
        local = np.einsum("...j,jk->...k", q, axes)
        w = local[..., 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            scale = np.where(w > 0, self.focal_mm / w, np.nan)
        return local[..., :2] * scale[..., None], np.linalg.norm(q, axis=-1)

    def to_world(self, uv: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """World points at image coordinates *uv* ``(M, 2)`` and *depth* ``(M,)``."""
        uv = np.asarray(uv, dtype=np.float64)
        d = np.asarray(depth, dtype=np.float64)[..., None]
        if self.orthographic:
            return (
                uv[..., :1] * self.e1 + uv[..., 1:] * self.e2 + (d + self.reference_mm) * self.axis
            )
        ray = uv[..., :1] * self.e1 + uv[..., 1:] * self.e2 + self.focal_mm * self.axis
        return self.position_mm + d * ray / np.linalg.norm(ray, axis=-1, keepdims=True)

    def directions(self, points_mm: np.ndarray) -> np.ndarray:
        """Unit directions ``(M, 3)`` of the sensor's rays through world points."""
        p = np.asarray(points_mm, dtype=np.float64)
        if self.orthographic:
            return np.broadcast_to(self.axis, p.shape)
        q = p - self.position_mm
        return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _image_axes(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Image axes: world x made perpendicular to *axis* (y where x is along it)."""
    helper = np.eye(3)[0] if abs(axis[0]) < 0.9 else np.eye(3)[1]
    e1 = _unit(helper - (helper @ axis) * axis)
    return e1, np.cross(e1, axis)


@dataclass(frozen=True, slots=True)
class RangeImage:
    """The scan on the sensor's image grid.

    Attributes
    ----------
    view : SensorView
    origin_uv : (2,) float64
        Image coordinates (mm) of the corner of pixel (0, 0); pixel (r, c) spans
        ``origin + ((c, r), (c + 1, r + 1)) * pixel_mm``.
    pixel_mm : float
    depth : (H, W) float32
        Distance from the sensor of the first surface (orthographic: along the axis);
        NaN where the scan has nothing.
    """

    view: SensorView
    origin_uv: np.ndarray
    pixel_mm: float
    depth: np.ndarray
    _framed: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        # The depth inside a one-pixel frame of NaN, flattened, for look-ups.
        framed = np.pad(np.asarray(self.depth, np.float32), 1, constant_values=np.nan).ravel()
        object.__setattr__(self, "_framed", framed)

    @classmethod
    def build(
        cls, points_mm: np.ndarray, view: SensorView, *, pixel_mm: float | None = None
    ) -> RangeImage:
        """Bin the scan: per pixel the median depth; outliers dropped, gaps filled.

        *pixel_mm* defaults to :data:`PIXEL_SPACINGS` times the point spacing on the
        image plane.
        """
        uv, depth = view.to_image(points_mm)
        ok = np.isfinite(uv).all(axis=1) & np.isfinite(depth)
        if not ok.all():
            uv, depth = uv[ok], depth[ok]
        if len(uv) < 3:
            raise InvalidInputError("the scan has fewer than 3 points in front of the sensor")
        px = float(pixel_mm) if pixel_mm is not None else PIXEL_SPACINGS * image_spacing_mm(uv)
        lo = uv.min(axis=0) - px
        size = np.ceil((uv.max(axis=0) + px - lo) / px).astype(np.int64)
        w, h = int(size[0]), int(size[1])
        if w * h > MAX_PIXELS:
            raise InvalidInputError(
                f"the scan's range image would have {w} x {h} pixels of {px:g} mm: "
                "give a larger pixel (--scan-pixel MM)"
            )
        cell = np.floor((uv - lo) / px).astype(np.int64)
        lin = np.clip(cell[:, 1], 0, h - 1) * w + np.clip(cell[:, 0], 0, w - 1)
        # One sort by pixel, then depth: the depth, scaled into [0, 0.5], added to the pixel.
        span = float(depth.max() - depth.min()) or 1.0
        order = np.argsort(lin + 0.5 * (depth - depth.min()) / span)
        counts = np.bincount(lin, minlength=w * h)
        starts = np.cumsum(counts) - counts
        has = np.flatnonzero(counts)
        image = np.full(w * h, np.nan, np.float32)
        image[has] = depth[order[starts[has] + (counts[has] - 1) // 2]]
        image = image.reshape(h, w)
        image = _drop_isolated(image, support_mm=4.0 * px + 2.0)
        image = _fill_gaps(image)
        return cls(view, lo, px, image)

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth.shape

    def _fractional(self, points_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(column, row) in pixels (pixel (r, c) spans [c, c + 1) x [r, r + 1)) and depth."""
        uv, depth = self.view.to_image(points_mm)
        f = (uv - self.origin_uv) / self.pixel_mm
        return f[..., 0], f[..., 1], depth

    def _gather(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Depth at integer pixels (NaN outside the image)."""
        h, w = self.shape
        # Pixels outside land on the NaN frame around the image: no masks needed.
        flat = np.clip(rows + 1, 0, h + 1) * (w + 2) + np.clip(cols + 1, 0, w + 1)
        return self._framed[flat]

    def lookup(self, points_mm: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each point's pixel (flat index ``row * W + col``, -1 outside the image), the
        depth the scan has there (NaN: nothing) and the point's own depth."""
        c, r, d = self._fractional(points_mm)
        h, w = self.shape
        ok = np.isfinite(c) & np.isfinite(r)
        rows = np.where(ok, np.floor(np.nan_to_num(r)), -1).astype(np.int64)
        cols = np.where(ok, np.floor(np.nan_to_num(c)), -1).astype(np.int64)
        inside = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
        flat = np.where(inside, rows * w + cols, -1)
        return flat, self._gather(rows, cols), d

    def in_front(self, points_mm: np.ndarray, margin_mm: float) -> np.ndarray:
        """Which points lie in space the sensor saw empty: more than *margin_mm* nearer the
        sensor than the first surface at their pixel and at the four pixels whose centres
        surround them (a point on an edge seen edge-on shares its pixel with what lies
        beyond the edge; such a point is not in free space)."""
        c, r, d = self._fractional(points_mm)
        bad = ~(np.isfinite(c) & np.isfinite(r))
        c, r = np.where(bad, -9.0, c), np.where(bad, -9.0, r)
        with np.errstate(invalid="ignore"):
            out = self._gather(np.floor(r).astype(np.int64), np.floor(c).astype(np.int64)) - d > margin_mm
            c0 = np.floor(c - 0.5).astype(np.int64)
            r0 = np.floor(r - 0.5).astype(np.int64)
            for dr in (0, 1):
                for dc in (0, 1):
                    out &= self._gather(r0 + dr, c0 + dc) - d > margin_mm
        return out & ~bad

    def behind(self, points_mm: np.ndarray, margin_mm: float) -> np.ndarray:
        """Which points lie more than *margin_mm* behind the first surface at their pixel."""
        c, r, d = self._fractional(points_mm)
        bad = ~(np.isfinite(c) & np.isfinite(r))
        rows = np.where(bad, -1, np.floor(np.nan_to_num(r))).astype(np.int64)
        cols = np.where(bad, -1, np.floor(np.nan_to_num(c))).astype(np.int64)
        seen = self._gather(rows, cols)
        with np.errstate(invalid="ignore"):
            return d > seen + margin_mm

    def seen(
        self, points_mm: np.ndarray, *, tolerance_mm: float, cos_to_ray: np.ndarray
    ) -> np.ndarray:
        """Which points on a surface the scan sees: the first surface is there.

        A point is seen when its pixel's depth is within the tolerance of its own:
        *tolerance_mm* plus, for a surface at an angle to the sensor's ray (*cos_to_ray*:
        the cosine between its normal and the ray), the depth change across three
        quarters of a pixel.  Nearer (something covers the point), farther (a hole) or
        nothing (out of sight) is not seen.  A pixel that is farther or has no data
        defers to the four pixels whose centres surround the point (any of them will
        do): a point near its own surface's edge shares its pixel with what lies beyond
        the edge.  A nearer pixel does not: a point near the edge of a part lying over
        it counts as covered.
        """
        c, r, d = self._fractional(points_mm)
        cos = np.clip(np.abs(np.asarray(cos_to_ray, dtype=np.float64)), 1e-6, 1.0)
        tan = np.minimum(np.sqrt(1.0 - cos * cos) / cos, _MAX_TAN)
        tol = tolerance_mm + 0.75 * self.pixel_mm * tan
        bad = ~(np.isfinite(c) & np.isfinite(r))
        c, r = np.where(bad, -9.0, c), np.where(bad, -9.0, r)
        own = self._gather(np.floor(r).astype(np.int64), np.floor(c).astype(np.int64))
        with np.errstate(invalid="ignore"):
            out = np.abs(own - d) <= tol
            gap = np.flatnonzero(np.isnan(own) | (own - d > tol))
            if len(gap):
                c0 = np.floor(c[gap] - 0.5).astype(np.int64)
                r0 = np.floor(r[gap] - 0.5).astype(np.int64)
                near = np.zeros(len(gap), bool)
                for dr in (0, 1):
                    for dc in (0, 1):
                        near |= np.abs(self._gather(r0 + dr, c0 + dc) - d[gap]) <= tol[gap]
                out[gap] = near
        return out

    def pixel_centres(self) -> tuple[np.ndarray, np.ndarray]:
        """World points ``(K, 3)`` of the seen pixels' centres, and their ``(K, 2)`` (row, col)."""
        rows, cols = np.nonzero(np.isfinite(self.depth))
        uv = self.origin_uv + (np.stack([cols, rows], axis=1) + 0.5) * self.pixel_mm
        points = self.view.to_world(uv, self.depth[rows, cols].astype(np.float64))
        return points, np.stack([rows, cols], axis=1)

    def surface(self) -> tuple[np.ndarray, np.ndarray]:
        """The first surface as a triangle mesh: vertices ``(K, 3)`` float32, triangles uint32.

        One vertex per seen pixel (at its centre and depth); each 2 x 2 block of pixels
        gives two triangles when all four are seen, one when three are.
        """
        points, rc = self.pixel_centres()
        triangles = block_triangles(rc[:, 0], rc[:, 1], self.shape).astype(np.uint32)
        return points.astype(np.float32), triangles


def block_triangles(rows: np.ndarray, cols: np.ndarray, shape) -> np.ndarray:
    """Triangles ``(T, 3)`` over pixels (row, column), each pixel a vertex in the given
    order: two per 2 x 2 block of them, one where three of the block are."""
    h, w = shape
    index = np.full((h + 1, w + 1), -1, np.int64)  # padded: blocks at the last row/col
    index[rows, cols] = np.arange(len(rows))
    a, b = index[:-1, :-1], index[:-1, 1:]
    c, d = index[1:, :-1], index[1:, 1:]
    va, vb, vc, vd = a >= 0, b >= 0, c >= 0, d >= 0
    four = va & vb & vc & vd
    tris = [
        np.stack([a[four], b[four], d[four]], axis=1),
        np.stack([a[four], d[four], c[four]], axis=1),
    ]
    three = (va.astype(int) + vb + vc + vd) == 3
    for missing, corners in (
        (va, (b, d, c)),
        (vb, (a, d, c)),
        (vc, (a, b, d)),
        (vd, (a, b, c)),
    ):
        m = three & ~missing
        tris.append(np.stack([k[m] for k in corners], axis=1))
    return np.concatenate(tris)


def image_spacing_mm(uv: np.ndarray) -> float:
    """Typical spacing of points on the image plane: ``1 / sqrt(points per mm²)``.

    The density is the median count of points per occupied cell of a grid whose cells
    would hold about 16 points if the points filled their bounding box, over the cell's
    area (cells on an outline count less, but the median is an inner cell's).
    """
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    area = max(float(np.prod(np.maximum(hi - lo, 1e-9))), 1e-12)
    cell = math.sqrt(16.0 * area / len(uv))
    ij = np.floor((uv - lo) / cell).astype(np.int64)
    counts = np.bincount(ij[:, 0] * (int(ij[:, 1].max()) + 1) + ij[:, 1])
    density = float(np.median(counts[counts > 0])) / cell**2
    return max(1.0 / math.sqrt(density), 1e-3)


def _shifted(image: np.ndarray, dr: int, dc: int) -> np.ndarray:
    """``out[r, c] = image[r + dr, c + dc]`` (NaN outside)."""
    h, w = image.shape
    out = np.full_like(image, np.nan)
    out[max(0, -dr) : h - max(0, dr), max(0, -dc) : w - max(0, dc)] = image[
        max(0, dr) : h - max(0, -dr), max(0, dc) : w - max(0, -dc)
    ]
    return out


def _drop_isolated(image: np.ndarray, *, support_mm: float) -> np.ndarray:
    """NaN where fewer than :data:`_MIN_SUPPORT` neighbours lie within *support_mm*."""
    support = np.zeros(image.shape, np.int16)
    with np.errstate(invalid="ignore"):
        for dr, dc in _NEIGHBOURS:
            support += np.abs(_shifted(image, dr, dc) - image) <= support_mm
    return np.where(support >= _MIN_SUPPORT, image, np.nan).astype(np.float32)


def _fill_gaps(image: np.ndarray) -> np.ndarray:
    """Fill an empty pixel most of whose neighbours are seen with the nearest of them."""
    empty = np.isnan(image)
    count = np.zeros(image.shape, np.int16)
    nearest = np.full(image.shape, np.inf, np.float32)
    for dr, dc in _NEIGHBOURS:
        s = _shifted(image, dr, dc)
        ok = np.isfinite(s)
        count += ok
        nearest = np.where(ok, np.minimum(nearest, s), nearest)
    fill = empty & (count >= _MIN_GAP_NEIGHBOURS)
    return np.where(fill, nearest, image).astype(np.float32)
