"""The gripper's body: what stands above its contact surface (``[[body]]`` in a gripper TOML).

Cup holders, bellows, a magnet's housing, the quick changer, the robot's last link: each
element is a solid in the gripper frame (mm, origin at the TCP, z along the approach, into
the part) that occupies, over its outline in the xy plane, the heights ``z_min`` to
``z_max`` above the contact plane, measured away from the part (the contact plane is z = 0;
a height h is the gripper point z = -h).  An outline is a circle (``cylinder``), a turned
rectangle (``box``), or a mesh's footprint, height band by height band (``mesh``).

:func:`body_elements` reads the tables, :func:`body_plan` rasterises the elements on a
view's pixel grid at every angle of a gripper's plan, the way
:meth:`~o3dgrasp.gripper.Gripper.pad_footprints` rasterises its pads (the same mirrored
map from the view's image grid into the gripper frame, the same half-open edges), and
:mod:`~o3dgrasp.clearance` checks them against a view's heights.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import _checks
from ..errors import InvalidInputError
from ._raster import TIE_SHIFT, inside_outline

__all__ = [
    "DEFAULT_BAND_MM",
    "BodyElement",
    "body_elements",
    "body_footprints",
    "body_plan",
    "body_symmetric",
]

logger = logging.getLogger(__name__)

#: Height of the bands a mesh element is sliced into, mm (the ``band`` key); ``band`` may
#: not be finer than MIN_BAND_MM, and is raised (with a warning) so that an element has at
#: most MAX_BANDS bands.
DEFAULT_BAND_MM = 2.0
MIN_BAND_MM = 0.1
MAX_BANDS = 500
SHAPES = ("cylinder", "box", "mesh")
_KEYS = {
    "cylinder": {"shape", "diameter", "x", "y", "z_min", "z_max"},
    "box": {"shape", "width", "height", "angle", "x", "y", "z_min", "z_max"},
    "mesh": {"shape", "mesh", "mesh_units", "band"},
}
# A mesh's footprint is sampled on a grid of at most this many cells along its longer side.
_MESH_GRID_CELLS = 400
# Heights below the contact plane a mesh may reach by rounding (mm).
_BELOW_TOLERANCE_MM = 1e-6
# The rays cross the mesh in float32: heights this close to a band's edge are on it (mm).
_EDGE_MM = 1e-4


@dataclass(frozen=True, slots=True)
class BodyElement:
    """One solid of the gripper's body, in the gripper frame (mm).

    ``shape`` is ``"cylinder"`` (``diameter_mm``), ``"box"`` (``width_mm`` along x,
    ``height_mm`` along y, turned by ``angle_deg`` about z), both centred at
    (``x_mm``, ``y_mm``), or ``"mesh"``: one height band of a mesh, whose outline is the
    set cells of ``grid`` ((Ny, Nx) bool; cell (i, j) covers x in ``x0 + [j, j + 1) *
    step``, y in ``y0 + [i, i + 1) * step`` with ``(x0, y0) = grid_origin_mm``).  It
    occupies the heights ``z_min_mm`` to ``z_max_mm`` above the contact plane.
    ``source`` names it in messages (``[[body]] #2``, ``[[body]] #3 band 12-14 mm``).
    """

    shape: str
    z_min_mm: float
    z_max_mm: float
    x_mm: float = 0.0
    y_mm: float = 0.0
    diameter_mm: float = 0.0
    width_mm: float = 0.0
    height_mm: float = 0.0
    angle_deg: float = 0.0
    grid: np.ndarray | None = None
    grid_origin_mm: tuple[float, float] = (0.0, 0.0)
    grid_step_mm: float = 0.0
    source: str = ""
    path: str | None = None

    @property
    def radius_mm(self) -> float:
        """Distance from the TCP to the element's farthest point."""
        if self.shape == "mesh":
            i, j = np.nonzero(self.grid)
            x0, y0 = self.grid_origin_mm
            s = self.grid_step_mm
            x = np.maximum(np.abs(x0 + j * s), np.abs(x0 + (j + 1) * s))
            y = np.maximum(np.abs(y0 + i * s), np.abs(y0 + (i + 1) * s))
            return float(np.hypot(x, y).max()) if len(i) else 0.0
        if self.shape == "cylinder":
            reach = self.diameter_mm / 2
        else:
            reach = math.hypot(self.width_mm, self.height_mm) / 2
        return math.hypot(self.x_mm, self.y_mm) + reach

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Which gripper-frame points (mm) lie on the element's outline (half-open edges)."""
        if self.shape == "mesh":
            x0, y0 = self.grid_origin_mm
            j = np.floor((x - x0) / self.grid_step_mm).astype(np.int64)
            i = np.floor((y - y0) / self.grid_step_mm).astype(np.int64)
            ny, nx = self.grid.shape
            inside = (i >= 0) & (i < ny) & (j >= 0) & (j < nx)
            out = np.zeros(np.shape(x), bool)
            out[inside] = self.grid[i[inside], j[inside]]
            return out
        return inside_outline(self, x, y, circle=self.shape == "cylinder")


# ------------------------------------------------------------------------------ rasterising


def _half_size(elements: tuple[BodyElement, ...], pixel_size_mm: float) -> int:
    return math.ceil(max(e.radius_mm for e in elements) / pixel_size_mm) + 1


def body_footprints(
    elements: tuple[BodyElement, ...], pixel_size_mm: float, angle_deg: float = 0.0
) -> np.ndarray:
    """Rasterise each element, the gripper turned by *angle_deg* about its approach axis.

    Returns
    -------
    (E, 2k + 1, 2k + 1) bool
        On the view's image grid (rows = image y), TCP at the centre pixel, ``k`` the
        smallest half size that holds every element; the map from the image grid into the
        gripper frame is :meth:`~o3dgrasp.gripper.Gripper.pad_footprints`'s (mirrored: the
        TCP's z axis points away from the viewer).
    """
    k = _half_size(elements, pixel_size_mm)
    offsets = np.arange(-k, k + 1) * pixel_size_mm
    dx, dy = np.meshgrid(offsets, offsets)
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    tie = TIE_SHIFT * pixel_size_mm
    gx, gy = dx * c + dy * s + tie, dx * s - dy * c + tie
    return np.stack([e.contains(gx, gy) for e in elements])


def body_plan(
    elements: tuple[BodyElement, ...],
    angles_deg: tuple[float, ...],
    *,
    pixel_size_mm: float,
    floor_mm: float,
) -> dict:
    """The body rasterised at every angle, as :class:`~o3dgrasp.gripper.AnglePlan` keeps it.

    Each element's lower face is ``max(z_min, floor_mm)``: material within the pads'
    compliance (*floor_mm*) of the contact plane is the pads' business
    (:func:`~o3dgrasp.heatmaps.collision_mask`).  Elements are sorted by lower face, and
    each one's footprint loses the pixels of the elements below it: material above an
    upper face's height there is above the lower one's too, so the answer is the same and
    the max filters are smaller.

    Returns
    -------
    dict
        ``{}`` without elements; else ``body_footprints`` (A, E, k, k) bool and
        ``body_lower_mm`` (E,) float64, ascending.
    """
    if not elements:
        return {}
    lower = np.array([max(e.z_min_mm, floor_mm) for e in elements])
    order = np.argsort(lower, kind="stable")
    stack = np.stack([body_footprints(elements, pixel_size_mm, a)[order] for a in angles_deg])
    below = np.zeros(stack.shape[:1] + stack.shape[2:], bool)
    for e in range(stack.shape[1]):
        stack[:, e] &= ~below
        below |= stack[:, e]
    return {"body_footprints": stack, "body_lower_mm": lower[order]}


def body_symmetric(elements: tuple[BodyElement, ...], angle_deg: float) -> bool:
    """Whether turning the gripper by *angle_deg* maps every element onto itself.

    The rule of :meth:`~o3dgrasp.gripper.Gripper.symmetry_deg`: at radius / 48 per pixel,
    fewer pixels differ than half the footprint's boundary pixels.
    """
    import cv2

    pixel = max(e.radius_mm for e in elements) / 48
    base = body_footprints(elements, pixel)
    turned = body_footprints(elements, pixel, angle_deg)
    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    for b, t in zip(base, turned, strict=True):
        inner = cv2.erode(b.astype(np.uint8), cross, borderType=cv2.BORDER_REPLICATE)
        edge = int(np.count_nonzero(b & ~inner.astype(bool)))
        if np.count_nonzero(b ^ t) > 0.5 * max(edge, 1):
            return False
    return True


# ------------------------------------------------------------------------------ reading


def body_elements(data: dict, *, path: str) -> dict:
    """The ``[[body]]`` tables of a gripper file as ``{"body": (BodyElement, …)}``.

    ``{}`` when the file has none, so that such a gripper is built as before.

    Raises
    ------
    InvalidInputError
        Not a list of tables, unknown shapes or keys, sizes not > 0, ``z_min`` < 0 or
        ``z_max`` <= ``z_min``, a mesh that reaches below the contact plane.
    SourceError
        A mesh file that is missing or cannot be read.
    """
    if "body" not in data:
        return {}
    tables = data["body"]
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        raise InvalidInputError(f"{path}: `body` must be a non-empty list of [[body]] tables")
    out: list[BodyElement] = []
    for index, table in enumerate(tables, 1):
        where = f"[[body]] #{index}"
        shape = table.get("shape")
        if shape not in _KEYS:
            raise InvalidInputError(
                f"{path}: {where}: unknown body shape {shape!r} (expected one of "
                f"{', '.join(SHAPES)})"
            )
        _checks.known_keys(table, _KEYS[shape], where=path, what=where)
        if shape == "mesh":
            out.extend(_mesh_bands(table, path=path, where=where))
        else:
            out.append(_solid(shape, table, path=path, where=where))
    return {"body": tuple(out)}


def _solid(shape: str, table: dict, *, path: str, where: str) -> BodyElement:
    required = ("diameter",) if shape == "cylinder" else ("width", "height")
    for key in (*required, "z_min", "z_max"):
        if key not in table:
            raise InvalidInputError(
                f"{path}: {where}: a {shape} needs {', '.join(f'`{k}`' for k in required)}, "
                "`z_min` and `z_max`"
            )
    z_min = _checks.length(f"{where} z_min", table["z_min"], low_open=False, where=path)
    z_max = _checks.length(f"{where} z_max", table["z_max"], low=z_min, where=path)
    sizes = {
        f"{key}_mm": _checks.length(f"{where} {key}", table[key], where=path) for key in required
    }
    return BodyElement(
        shape,
        z_min,
        z_max,
        x_mm=_checks.coordinate(f"{where} x", table.get("x", 0.0), where=path),
        y_mm=_checks.coordinate(f"{where} y", table.get("y", 0.0), where=path),
        angle_deg=_checks.number(f"{where} angle", table.get("angle", 0.0), where=path),
        source=where,
        **sizes,
    )


def _mesh_bands(table: dict, *, path: str, where: str) -> list[BodyElement]:
    """A mesh element as its height bands, each the footprint it adds to the ones below."""
    from ..part import make_part
    from ..sources.mesh import read_mesh

    name = table.get("mesh")
    if not isinstance(name, str):
        raise InvalidInputError(f"{path}: {where}: `mesh` must be a file path, got {name!r}")
    band = _checks.number(
        f"{where} band", table.get("band", DEFAULT_BAND_MM), low=MIN_BAND_MM, high=1e4, where=path
    )
    full = Path(path).parent / name if path != "<memory>" else Path(name)
    vertices, triangles = read_mesh(full)
    units = table.get("mesh_units", "mm")
    part = make_part(vertices, triangles, path=str(full), units=units)
    v, t = part.vertices_mm, part.triangles
    _checks.within_reach(v, where=str(full), what=f"the body mesh of {where} (mesh_units = {units})")
    if v[:, 2].max() > _BELOW_TOLERANCE_MM:
        raise InvalidInputError(
            f"{full}: the body mesh of {where} reaches {v[:, 2].max():g} mm below the contact "
            "plane (z > 0 is towards the part; the contact plane is z = 0)"
        )
    height = float(-v[:, 2].min(initial=0.0))
    if height / band > MAX_BANDS:
        wider = math.ceil(height / MAX_BANDS * 10.0) / 10.0
        logger.warning(
            "%s: %s: `band` = %g mm slices its %g mm into more than %d bands; using %g mm",
            path,
            where,
            band,
            height,
            MAX_BANDS,
            wider,
        )
        band = wider
    solid = _solid_cells(v, t)
    cell, low, high = solid.cells
    bands = []
    below = np.zeros(solid.shape, bool)
    for j in range(max(1, math.ceil(float(high.max(initial=0.0)) / band))):
        lo, hi = j * band, (j + 1) * band
        # a height within float32 rounding of a band's edge belongs to the band above it
        meets = (low < hi - _EDGE_MM) & (high > lo + _EDGE_MM)
        occupied = np.zeros(solid.shape, bool)
        occupied.flat[cell[meets]] = True
        new = occupied & ~below
        if not new.any():
            continue
        below |= occupied
        own = meets & new.flat[cell]
        bands.append(
            BodyElement(
                "mesh",
                float(np.maximum(low[own], lo).min()),
                float(np.minimum(high[own], hi).max()),
                grid=new,
                grid_origin_mm=solid.origin_mm,
                grid_step_mm=solid.step_mm,
                source=f"{where} band {lo:g}-{hi:g} mm",
                path=str(full),
            )
        )
    if not bands:
        raise InvalidInputError(f"{full}: the body mesh of {where} has no volume")
    return bands


@dataclass(frozen=True, slots=True)
class _SolidCells:
    """Where a mesh is solid over an xy grid of ``shape`` cells (origin, step in mm):
    ``cells`` is (cell index (flat), lowest height, highest height) of each solid run."""

    shape: tuple[int, int]
    origin_mm: tuple[float, float]
    step_mm: float
    cells: tuple[np.ndarray, np.ndarray, np.ndarray]


def _solid_cells(v: np.ndarray, t: np.ndarray) -> _SolidCells:
    """One ray per cell centre along +z lists every crossing of the mesh (Open3D).

    In a closed mesh the crossings pair up as entries and exits; a ray with an odd count
    (an open mesh, a crossing on an edge) is taken as solid from its first crossing to
    its last.  Heights are above the contact plane (-z).
    """
    from .._open3d import import_open3d

    o3d = import_open3d()
    lo, hi = v[:, :2].min(axis=0), v[:, :2].max(axis=0)
    step = max(float((hi - lo).max()) / _MESH_GRID_CELLS, 1e-3)
    origin = lo - 0.5 * step
    nx, ny = (np.ceil((hi - origin) / step).astype(int) + 1).tolist()
    # Rays through the cell centres, nudged by an irrational bit off a regular mesh's
    # edges; the mesh is centred so that float32 keeps its precision.
    centre = np.array([*((lo + hi) / 2), float(v[:, 2].min()) - 1.0])
    nudge = step * 1e-3 / math.pi
    gx, gy = np.meshgrid(
        origin[0] + (np.arange(nx) + 0.5) * step + nudge - centre[0],
        origin[1] + (np.arange(ny) + 0.5) * step + nudge - centre[1],
    )
    rays = np.zeros((gx.size, 6), np.float32)
    rays[:, 0], rays[:, 1], rays[:, 5] = gx.ravel(), gy.ravel(), 1.0
    mesh = o3d.t.geometry.TriangleMesh()
    mesh.vertex.positions = o3d.core.Tensor((v - centre).astype(np.float32))
    mesh.triangle.indices = o3d.core.Tensor(t.astype(np.int32))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(mesh)
    hits = scene.list_intersections(o3d.core.Tensor(rays))
    ray = hits["ray_ids"].numpy().astype(np.int64)
    z = hits["t_hit"].numpy().astype(np.float64) + centre[2]
    order = np.lexsort((z, ray))
    ray, z = ray[order], z[order]
    # the same crossing listed twice (a ray through an edge shared by two triangles)
    fresh = np.ones(len(ray), bool)
    fresh[1:] = (ray[1:] != ray[:-1]) | (z[1:] - z[:-1] > 1e-6)
    ray, z = ray[fresh], z[fresh]
    counts = np.bincount(ray, minlength=gx.size)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    rank = np.arange(len(ray)) - first[ray]
    enter = np.flatnonzero((counts[ray] % 2 == 0) & (rank % 2 == 0))
    odd = np.flatnonzero(counts % 2 == 1)
    z_in = np.concatenate([z[enter], z[first[odd]]])
    z_out = np.concatenate([z[enter + 1], z[first[odd] + counts[odd] - 1]])
    return _SolidCells(
        (ny, nx),
        (float(origin[0]), float(origin[1])),
        step,
        (np.concatenate([ray[enter], odd]), -z_out, -z_in),
    )
