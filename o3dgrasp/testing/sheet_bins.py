"""Bins of sheet-metal parts with known poses, for ``o3dgrasp locate``'s tests and benchmark.

World frame, mm, z up; the bin's inner box is ``[0, X] x [0, Y] x [0, Z]`` (``size``,
default :data:`~o3dgrasp.testing.bins.DEMO_BIN`), as in :mod:`~o3dgrasp.testing.bins`,
whose :class:`~o3dgrasp.testing.bins.PlacedPart`, :func:`~o3dgrasp.testing.bins.bin_shell`
and :func:`~o3dgrasp.testing.bins.drop` this module builds on.

* :func:`sheet_layout` drops the sample parts (``samples/parts/*.stl``) and the extra
  sheet-metal shapes of :data:`SHAPES` (a Z-bracket, a U-channel, a notched plate without
  symmetry, a washer) one after another at random spots, yaws and tilts, some upside
  down, brackets on either flange, often near earlier ones so that they partly cover
  each other.
* :func:`pinhole_scan` scans the bin with one perspective sensor above it: a regular
  pixel grid, first hits only, noise along the ray, no return at grazing incidence,
  a few outliers.
* :func:`visible_fractions` measures how much of each part's up-facing surface the
  sensor sees first.
* :func:`write_locate_scene` writes the scan, the part files and ``TRUTH.json``;
  :mod:`~o3dgrasp.testing.locating_score` scores a locator's answer against it.

No physics anywhere: a part is lowered along -z until it clears what lies below, so a
tilted part hovers on its lowest contact point instead of tipping over, and nothing
slides.  Everything is deterministic for a seed.
"""

from __future__ import annotations

import json
import os
import shutil
from functools import cache
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from .._open3d import import_open3d
from ..errors import InvalidInputError
from . import meshes, parts
from .bins import DEMO_BIN, GAP_MM, PARTS, PlacedPart, bin_shell, drop, sample_part

__all__ = [
    "SAMPLE_NAMES",
    "SHAPES",
    "default_sensor",
    "part_mesh",
    "pinhole_rays",
    "pinhole_scan",
    "sheet_layout",
    "visible_fractions",
    "write_locate_scene",
]

#: The sample parts a sheet layout draws from (``samples/parts/<name>.stl``).
SAMPLE_NAMES: tuple[str, ...] = (
    "hex_plate",
    "rect_plate_slots",
    "narrow_strip",
    "ribbed_plate",
    "l_bracket",
    "plate_holes",
    "card_guide",
)
#: The extra sheet-metal shapes, built by :mod:`~o3dgrasp.testing.parts` with their
#: defaults; :func:`write_locate_scene` writes them as ``<name>.stl``.
SHAPES = {
    "z_bracket": parts.z_bracket,
    "u_channel": parts.u_channel,
    "notched_plate": parts.notched_plate,
    "washer": parts.washer,
}
#: Height of the default sensor above the bin's floor, mm.
SENSOR_HEIGHT_MM = 1000.0
#: Clearance a sheet layout keeps between a part and what it rests on, mm.  Larger than
#: ``bins.GAP_MM``: it covers what sampling the surfaces at a finite density may miss.
CLEARANCE_MM = 0.2
#: Spacing of the points along a mesh's creases that :func:`sheet_layout` checks, mm.
EDGE_STEP_MM = 0.1
#: A surface counts as up-facing for :func:`visible_fractions` within this of +z, degrees.
UP_FACING_DEG = 70.0
#: A sample is visible when the sensor's first hit lies within this of it, mm.
VISIBLE_TOLERANCE_MM = 0.1

_FLIP_X = Rotation.from_euler("x", 180, degrees=True).as_matrix()
# An L-bracket on its flange: its flange's outer face (x = 0, normal -x) turned to -z.
_ON_FLANGE = Rotation.from_euler("y", -90, degrees=True).as_matrix()


@cache
def part_mesh(name: str) -> tuple[np.ndarray, np.ndarray]:
    """The object-frame mesh (mm) of a sample part or a :data:`SHAPES` shape, read-only.

    A sample part is read as :func:`o3dgrasp.part.load_part` reads its STL.  A shape's
    vertices are rounded to float32, as its STL file stores them, so that the mesh in a
    scene and the file a locator reads are the same.
    """
    if name in SHAPES:
        v, t = SHAPES[name]()
        v = v.astype(np.float32).astype(np.float64)
    elif name in SAMPLE_NAMES or (PARTS / f"{name}.stl").is_file():
        v, t = sample_part(name)
    else:
        known = ", ".join([*SAMPLE_NAMES, *SHAPES])
        raise InvalidInputError(f"`names`: unknown part {name!r}; known parts: {known}")
    v, t = np.ascontiguousarray(v, np.float64), np.ascontiguousarray(t, np.int64)
    v.flags.writeable = False
    t.flags.writeable = False
    return v, t


def default_sensor(size=DEMO_BIN) -> np.ndarray:
    """The default sensor position: above the bin's centre, :data:`SENSOR_HEIGHT_MM` up."""
    x, y, _ = size
    return np.array([x / 2, y / 2, SENSOR_HEIGHT_MM])


# --------------------------------------------------------------------------- sampling


def _triangle_areas(tri: np.ndarray) -> np.ndarray:
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def _points_in_triangles(tri: np.ndarray, which: np.ndarray, rng) -> np.ndarray:
    """One uniform random point in each triangle ``tri[which]``."""
    a, b = rng.random(len(which)), rng.random(len(which))
    flip = a + b > 1
    a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
    t = tri[which]
    return t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])


def _face_samples(vertices, triangles, per_mm2: float, seed: int = 1):
    """Points spread over every triangle, ``max(1, round(area * per_mm2))`` each.

    Returns the points and each one's weight (its triangle's area over its count), so
    that weighted means are exact area-weighted means.
    """
    rng = np.random.default_rng(seed)
    tri = vertices[triangles]
    area = _triangle_areas(tri)
    count = np.maximum(np.rint(area * per_mm2), 1).astype(np.int64)
    which = np.repeat(np.arange(len(tri)), count)
    return _points_in_triangles(tri, which, rng), (area / count)[which]


def _crease_samples(vertices, triangles, step_mm: float = EDGE_STEP_MM) -> np.ndarray:
    """Points every *step_mm* (or closer) along the mesh's creases, ends included.

    A crease is an edge whose two triangles are not coplanar (the diagonals that split
    a flat face are left out): where two surfaces' height fields cross, they cross at
    creases, between the points spread over their faces.
    """
    tri = vertices[triangles]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    edges = np.sort(triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
    owner = np.repeat(np.arange(len(triangles)), 3)
    order = np.lexsort((edges[:, 1], edges[:, 0]))
    edges, owner = edges[order], owner[order]
    first = np.ones(len(edges), bool)
    first[1:] = np.any(edges[1:] != edges[:-1], axis=1)
    start = np.flatnonzero(first)
    # Each edge of a closed mesh has two triangles: compare the first with the last.
    last = np.append(start[1:], len(edges)) - 1
    crease = np.einsum("ij,ij->i", normal[owner[start]], normal[owner[last]]) < 1 - 1e-9
    a, b = vertices[edges[start[crease], 0]], vertices[edges[start[crease], 1]]
    n = np.maximum(np.ceil(np.linalg.norm(b - a, axis=1) / step_mm), 1).astype(np.int64)
    which = np.repeat(np.arange(len(a)), n + 1)
    s = (np.arange(len(which)) - np.repeat(np.cumsum(n + 1) - (n + 1), n + 1)) / n[which]
    return a[which] + s[:, None] * (b - a)[which]


def _crease_points(vertices, triangles) -> np.ndarray:
    """A part's vertices and points along its creases (every :data:`EDGE_STEP_MM`)."""
    return np.concatenate([vertices, _crease_samples(vertices, triangles)])


# --------------------------------------------------------------------------- layouts


def _scene(mesh_list):
    o3d = import_open3d()
    scene = o3d.t.geometry.RaycastingScene()
    for v, t in mesh_list:
        scene.add_triangles(np.asarray(v, np.float32), np.asarray(t, np.uint32))
    return scene


def _vertical_hits(scene, xy: np.ndarray, *, from_z: float, direction: float) -> np.ndarray:
    """z of the first surface hit by a vertical ray from *from_z* at each (x, y) (NaN: none)."""
    o3d = import_open3d()
    rays = np.zeros((len(xy), 6), np.float32)
    rays[:, :2], rays[:, 2], rays[:, 5] = xy, from_z, direction
    t = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64)
    return np.where(np.isfinite(t), from_z + direction * t, np.nan)


def _settle(mesh, pose: np.ndarray, *, scene, placed_points: list[np.ndarray], creases):
    """*pose* (from :func:`~o3dgrasp.testing.bins.drop`) raised until the part clears by
    :data:`CLEARANCE_MM` what lies below, checked both ways.

    ``drop`` leaves the part's vertices and points over its faces ``bins.GAP_MM`` above
    the surfaces below (*scene*).  Two thin sheets may still cross where a crease of one
    passes between those points of the other; so the part's own crease points
    (*creases*, object frame, :func:`_crease_points`) are checked against the surfaces
    below, and the crease points of the parts placed before (*placed_points*, world)
    that lie under it against its underside.  The part moves only along +z.
    """
    v, t = mesh
    own = meshes.transform_vertices(creases, pose)
    top = _vertical_hits(scene, own[:, :2], from_z=10_000.0, direction=-1.0)
    lift = max(-GAP_MM, float(np.max(np.nan_to_num(top - own[:, 2], nan=-np.inf))))
    world = meshes.transform_vertices(v, pose)
    lo, hi = world[:, :2].min(axis=0), world[:, :2].max(axis=0)
    below = [p[np.all((p[:, :2] >= lo) & (p[:, :2] <= hi), axis=1)] for p in placed_points]
    below = np.concatenate([np.zeros((0, 3)), *below])
    if len(below):
        bottom = _vertical_hits(_scene([(world, t)]), below[:, :2], from_z=-10_000.0, direction=1)
        lift = max(lift, float(np.max(np.nan_to_num(below[:, 2] - bottom, nan=-np.inf))))
    pose = pose.copy()
    pose[2, 3] += max(lift + CLEARANCE_MM, 0.0)
    return pose


def _rough_rest(vertices, sparse, scene, *, rotation, xy) -> tuple[float, float]:
    """About how :func:`~o3dgrasp.testing.bins.drop` puts the part at *rotation* and
    *xy*, from its vertices and a few points, *sparse*, only: the share of them over
    an earlier part (not over the floor), and the height of its top (mm)."""
    turned = vertices @ rotation.T
    lo, hi = turned.min(axis=0), turned.max(axis=0)
    shift = np.append(np.asarray(xy, float) - (lo[:2] + hi[:2]) / 2, -lo[2])
    points = sparse @ rotation.T + shift
    below = np.nan_to_num(
        _vertical_hits(scene, points[:, :2], from_z=10_000.0, direction=-1.0), nan=0.0
    )
    rise = max(float(np.max(below - points[:, 2])), 0.0)
    return float(np.mean(below > 1e-3)), rise + float(hi[2] - lo[2])


def _rest(name: str, rng) -> tuple[np.ndarray, str]:
    """A resting orientation (object to world, before yaw and tilt) and its description."""
    if name in ("l_bracket", "z_bracket"):  # on either flange, half of the time each
        if rng.random() < 0.5:
            return (_ON_FLANGE if name == "l_bracket" else _FLIP_X), "on its other flange"
        return np.eye(3), "on its base flange"
    if rng.random() < 0.25:
        return _FLIP_X, "upside down"
    return np.eye(3), "right way up"


def _draw_turn(name: str, rng, max_tilt_deg: float) -> tuple[np.ndarray, str]:
    """A resting orientation, a random yaw and a tilt about a random horizontal axis:
    the rotation (object to world) and its description."""
    rest, how = _rest(name, rng)
    yaw = Rotation.from_euler("z", rng.uniform(0, 360), degrees=True).as_matrix()
    tilt_deg = rng.uniform(0, max_tilt_deg)
    heading = rng.uniform(0, 2 * np.pi)
    axis = np.array([np.cos(heading), np.sin(heading), 0.0])
    tilt = Rotation.from_rotvec(axis * np.radians(tilt_deg)).as_matrix()
    return tilt @ yaw @ rest, f"{how}, tilted {tilt_deg:.1f} deg"


def sheet_layout(
    count: int,
    *,
    seed: int = 0,
    size=DEMO_BIN,
    names=None,
    max_tilt_deg: float = 20.0,
    near_fraction: float = 0.3,
    tries: int = 12,
) -> list[PlacedPart]:
    """*count* sheet-metal parts dropped into the bin one after another, in layers.

    Each part is drawn from *names* (default: :data:`SAMPLE_NAMES` and :data:`SHAPES`),
    turned to a resting orientation (a quarter of the flat parts and channels upside
    down; an L- or Z-bracket on either flange, half and half), yawed at random and
    tilted by up to *max_tilt_deg* about a random horizontal axis, moved over a spot
    that keeps it inside the bin, and lowered onto what lies below with
    :func:`~o3dgrasp.testing.bins.drop`.  The spot is, with probability
    *near_fraction*, near an earlier part's middle (so that parts cover each other,
    some fully): the first of up to *tries* random spots there where the part stays
    under the bin's top.  Otherwise it is, of *tries* random spots where the part stays
    under the bin's top, the one least over earlier parts (so that the floor fills
    first, as when a bin is filled).  Where half of the tries found no spot under the
    top, the rest turn the part again, tilted less and less, and the lowest top is kept
    where none fits: the last parts of a full bin lie flatter, and may stick out of it.
    Last the part is raised until it clears everything below by :data:`CLEARANCE_MM`
    (creases checked too, both ways: see :func:`_settle`; ``drop`` alone lets thin
    sheets cross by up to about 0.1 mm).

    Limits: no physics.  A tilted part hovers on its lowest contact point; a part
    resting across two others does not settle between them; nothing slides off,
    bounces or falls over, so a pile grows higher than a real one.  Parts are kept
    inside the bin by their bounding boxes, not by the walls.  The default parts cover
    about the floor's area every 10 parts: most instances of a 10-part bin are partly
    covered.

    Returns
    -------
    list of PlacedPart
        Ids ``<name>_<k>`` (k from 1), in dropping order; ``role`` says how each rests
        (``"upside down"``, ``"on its other flange"``, ... and the tilt in degrees).
    """
    rng = np.random.default_rng(seed)
    names = tuple(names) if names else (*SAMPLE_NAMES, *SHAPES)
    centre = np.asarray(size[:2], float) / 2
    placed: list[tuple[np.ndarray, np.ndarray]] = [bin_shell(size)]
    placed_points: list[np.ndarray] = []
    creases: dict[str, np.ndarray] = {}
    sparse: dict[str, np.ndarray] = {}
    out: list[PlacedPart] = []
    for k in range(count):
        name = names[int(rng.integers(len(names)))]
        v, t = part_mesh(name)
        if name not in creases:
            creases[name] = _crease_points(v, t)
            sparse[name] = np.concatenate([v, _face_samples(v, t, 0.05)[0]])
        scene = _scene(placed)
        near = bool(out) and rng.random() < near_fraction
        best = None
        tries = max(int(tries), 1)
        half = tries // 2
        rotation, how = _draw_turn(name, rng, max_tilt_deg)
        for attempt in range(tries):
            if attempt >= half and best[0][0]:  # no spot under the bin's top yet
                # A tilted part stands higher than a flat one: turn it again, less tilted.
                less = 1 - (attempt - half + 1) / (tries - half)
                rotation, how = _draw_turn(name, rng, max_tilt_deg * less)
            turned = v @ rotation.T
            room = np.maximum(centre - np.ptp(turned[:, :2], axis=0) / 2 - 1.0, 0.0)
            if near:
                other = out[int(rng.integers(len(out)))].world_vertices[:, :2]
                middle = (other.min(axis=0) + other.max(axis=0)) / 2
                target = middle + rng.uniform(-0.5, 0.5, 2) * np.ptp(other, axis=0)
            else:
                target = centre + rng.uniform(-room, room)
            xy = np.clip(target, centre - room, centre + room)
            over, top = _rough_rest(v, sparse[name], scene, rotation=rotation, xy=xy)
            # Near: the first that fits under the bin's top, else the lowest top.
            # Free: the least over other parts, of those that fit.
            fits = top <= size[2] - 2.0
            score = (not fits, top) if near or not fits else (False, round(over, 2), top)
            if best is None or score < best[0]:
                best = (score, rotation, xy, how)
            if near and fits:
                break
        _, rotation, xy, how = best
        pose = drop(v, t, placed, rotation=rotation, xy_mm=xy)
        pose = _settle(
            (v, t), pose, scene=scene, placed_points=placed_points, creases=creases[name]
        )
        part = PlacedPart(f"{name}_{k + 1}", name, v, t, pose, how)
        out.append(part)
        placed.append((part.world_vertices, t))
        placed_points.append(meshes.transform_vertices(creases[name], pose))
    return out


# --------------------------------------------------------------------------- scans


def _scene_of(parts: list[PlacedPart], size):
    """A raycasting scene: geometry 0 the bin's shell, geometry k the k-th part."""
    return _scene([bin_shell(size)] + [(p.world_vertices, p.triangles) for p in parts])


def pinhole_rays(size=DEMO_BIN, *, sensor_mm=None, pixels=None, spacing_mm: float = 1.0):
    """The sensor's rays: origin and unit direction through each pixel centre.

    The sensor looks straight down (image plane horizontal) from *sensor_mm*; its pixel
    grid is regular in the image plane, so it is regular on the floor too.  The grid
    covers the bin's opening: its footprint on the floor (z = 0) is the smallest
    rectangle holding the opening's corners (z = Z) projected from the sensor, so the
    floor, the inner walls and any part inside the bin are in view.  *pixels* ``(W, H)``
    sets the grid's size; by default it has one pixel per *spacing_mm* on the floor
    (about 529 x 388 for the demo bin seen from 1 m: 1 ray per mm² on the floor).

    Returns
    -------
    (H, W, 6) float64
        ``[x, y, z, dx, dy, dz]`` per pixel, row 0 at the footprint's smallest y.
    """
    x, y, z = size
    sensor = default_sensor(size) if sensor_mm is None else np.asarray(sensor_mm, float)
    if sensor[2] <= z:
        raise InvalidInputError(
            f"`sensor_mm` must be above the bin (z > {z:g}), got {sensor.tolist()}"
        )
    corners = np.array([[0, 0], [x, 0], [0, y], [x, y]], float)
    floor = sensor[:2] + (corners - sensor[:2]) * sensor[2] / (sensor[2] - z)
    lo, hi = floor.min(axis=0), floor.max(axis=0)
    if pixels is None:
        if not spacing_mm > 0:
            raise InvalidInputError(f"`spacing_mm` must be > 0, got {spacing_mm}")
        w, h = np.ceil((hi - lo) / spacing_mm).astype(int)
    else:
        w, h = (int(n) for n in pixels)
        if w < 1 or h < 1:
            raise InvalidInputError(f"`pixels` must be two counts >= 1, got {pixels}")
    u = lo[0] + (np.arange(w) + 0.5) * (hi[0] - lo[0]) / w
    v = lo[1] + (np.arange(h) + 0.5) * (hi[1] - lo[1]) / h
    fu, fv = np.meshgrid(u, v)
    direction = np.stack([fu - sensor[0], fv - sensor[1], np.full(fu.shape, -sensor[2])], -1)
    direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
    return np.concatenate([np.broadcast_to(sensor, direction.shape), direction], axis=-1)


def pinhole_scan(
    parts: list[PlacedPart],
    *,
    size=DEMO_BIN,
    sensor_mm=None,
    pixels=None,
    spacing_mm: float = 1.0,
    noise_mm: float = 0.2,
    grazing_deg: float = 80.0,
    outlier_fraction: float = 0.001,
    seed: int = 0,
) -> np.ndarray:
    """A scan of the filled bin by one perspective sensor above it (world points, mm).

    The rays are :func:`pinhole_rays`' (the sensor at *sensor_mm*, default
    :func:`default_sensor`: 1 m above the floor's centre; *pixels* or *spacing_mm* set
    the grid).  Each ray returns its first hit on the bin's shell and the parts, moved
    along the ray by N(0, *noise_mm*); a ray that misses, or meets the surface at more
    than *grazing_deg* from its normal, returns nothing.  Then *outlier_fraction* of the
    returns are added again as outliers, uniform in the bin's inner box.  The points
    are shuffled.

    Limits: one return per pixel at its centre (no footprint, no mixed pixels at
    edges), noise independent of range and angle, no multipath, no shadowing by a
    projector (a structured-light sensor's second viewpoint).

    Returns
    -------
    (N, 3) float64
        Deterministic for *seed*.
    """
    o3d = import_open3d()
    rays = pinhole_rays(size, sensor_mm=sensor_mm, pixels=pixels, spacing_mm=spacing_mm)
    rays = rays.reshape(-1, 6)
    hits = _scene_of(parts, size).cast_rays(o3d.core.Tensor(rays.astype(np.float32)))
    t = hits["t_hit"].numpy().astype(np.float64)
    normals = hits["primitive_normals"].numpy().astype(np.float64)
    cos = np.abs(np.einsum("ij,ij->i", normals, rays[:, 3:]))
    keep = np.isfinite(t) & (cos >= np.cos(np.radians(grazing_deg)))
    rng = np.random.default_rng(seed)
    t = t[keep] + rng.normal(0.0, noise_mm, int(keep.sum())) if noise_mm > 0 else t[keep]
    points = rays[keep, :3] + t[:, None] * rays[keep, 3:]
    n_out = round(outlier_fraction * len(points))
    outliers = rng.uniform(0.0, 1.0, (n_out, 3)) * np.asarray(size, float)
    points = np.concatenate([points, outliers])
    return points[rng.permutation(len(points))]


def visible_fractions(parts: list[PlacedPart], *, sensor_mm=None, size=DEMO_BIN) -> np.ndarray:
    """The share of each part's up-facing surface that the sensor sees first.

    Up-facing: the part's triangles whose world normal is within :data:`UP_FACING_DEG`
    of +z.  They are sampled about 1 point per mm² (every triangle at least once,
    deterministic) and each sample weighted by its share of its triangle's area; a
    sample is visible when the first hit of the ray from the sensor (*sensor_mm*,
    default :func:`default_sensor`) towards it, on the bin and every part, lies within
    :data:`VISIBLE_TOLERANCE_MM` of it.

    Limits: what the sensor sees, not what :func:`pinhole_scan` returns: grazing
    incidence and the pixel grid's density are ignored.  A part with no up-facing
    surface (none in practice: every part rests on a face) gets NaN.

    Returns
    -------
    (len(parts),) float64
        In [0, 1].
    """
    o3d = import_open3d()
    sensor = default_sensor(size) if sensor_mm is None else np.asarray(sensor_mm, float)
    samples, weights, owner = [], [], []
    for k, p in enumerate(parts):
        v = p.world_vertices
        tri = v[p.triangles]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(normal, axis=1)
        up = normal[:, 2] >= np.cos(np.radians(UP_FACING_DEG)) * length
        points, w = _face_samples(v, p.triangles[up & (length > 0)], 1.0)
        samples.append(points)
        weights.append(w)
        owner.append(np.full(len(points), k))
    points, w, owner = np.concatenate(samples), np.concatenate(weights), np.concatenate(owner)
    offset = points - sensor
    distance = np.linalg.norm(offset, axis=1)
    rays = np.concatenate([np.broadcast_to(sensor, offset.shape), offset / distance[:, None]], 1)
    t = _scene_of(parts, size).cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"]
    seen = t.numpy().astype(np.float64) >= distance - VISIBLE_TOLERANCE_MM
    total = np.bincount(owner, w, minlength=len(parts))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.bincount(owner, w * seen, minlength=len(parts)) / total


# --------------------------------------------------------------------------- files


def _write_stl(path: Path, vertices: np.ndarray, triangles: np.ndarray) -> None:
    """A binary STL (Open3D's writer, per-triangle normals; byte-identical per mesh)."""
    o3d = import_open3d()
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(np.array(vertices, np.float64)),
        o3d.utility.Vector3iVector(np.array(triangles, np.int32)),
    )
    mesh.compute_triangle_normals()
    if not o3d.io.write_triangle_mesh(str(path), mesh, write_ascii=False):
        raise OSError(f"{path}: Open3D could not write the mesh")


def _json_numbers(values, decimals: int):
    """Nested lists of floats rounded to *decimals*, without negative zeros."""
    return (np.round(np.asarray(values, np.float64), decimals) + 0.0).tolist()


def write_locate_scene(
    folder: str | os.PathLike[str],
    parts: list[PlacedPart],
    scan: np.ndarray,
    *,
    sensor_mm=None,
    size=DEMO_BIN,
    visible=None,
    scan_name: str = "scan.npy",
) -> dict[str, Path]:
    """Write a scene for ``o3dgrasp locate``: the scan, the part files and ``TRUTH.json``.

    * ``scan.npy`` (float32, (N, 3) mm) or *scan_name* with a point-cloud suffix;
    * each part's mesh, ``<name>.stl``: a sample part's file copied byte for byte, any
      other part (a :data:`SHAPES` shape, a test's own mesh) written from its object-frame
      mesh;
    * ``TRUTH.json``: ``{"units": "mm", "sensor_mm": [x, y, z], "bin": [0, 0, 0, X, Y, Z],
      "instances": [{"id", "part", "world_from_object", "visible_fraction"}, ...]}``,
      one instance per line in the parts' order; ``part`` is the part file's path
      relative to *folder*, the pose a row-major 4 x 4 rounded to 1e-6 and the visible
      fraction (*visible*, default :func:`visible_fractions` for *sensor_mm*) to 1e-4.

    Byte-identical for the same inputs.  Returns the paths written: ``scan``, ``truth``
    and each part's name.
    """
    from .scans import write_cloud

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    sensor = default_sensor(size) if sensor_mm is None else np.asarray(sensor_mm, float)
    if visible is None:
        visible = visible_fractions(parts, sensor_mm=sensor, size=size)
    written: dict[str, Path] = {}
    for p in parts:
        if p.name in written:
            continue
        path = folder / f"{p.name}.stl"
        if p.name in SAMPLE_NAMES:
            shutil.copyfile(PARTS / f"{p.name}.stl", path)
        else:
            _write_stl(path, p.vertices_mm, p.triangles)
        written[p.name] = path
    scan_path = folder / scan_name
    if scan_name.lower().endswith(".npy"):
        np.save(scan_path, np.asarray(scan, np.float32))
    else:
        write_cloud(scan_path, np.asarray(scan, np.float64))
    written["scan"] = scan_path
    lines = [
        "  "
        + json.dumps(
            {
                "id": p.id,
                "part": written[p.name].name,
                "world_from_object": _json_numbers(p.world_from_object, 6),
                "visible_fraction": _json_numbers(f, 4),
            }
        )
        for p, f in zip(parts, visible, strict=True)
    ]
    head = {
        "units": "mm",
        "sensor_mm": _json_numbers(sensor, 6),
        "bin": _json_numbers([0.0, 0.0, 0.0, *size], 6),
    }
    text = json.dumps(head)[:-1] + ',\n "instances": [\n' + ",\n".join(lines) + "\n ]}\n"
    (folder / "TRUTH.json").write_text(text, encoding="utf-8")
    written["truth"] = folder / "TRUTH.json"
    return written
