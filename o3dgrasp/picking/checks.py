"""The pick check: which grasps of the parts found in a bin are free right now.

Every grasp of every instance is checked in one pass over arrays (Python loops run over
grippers and instances, never over grasps).  World frame, mm.

1. ``tilt``: the approach is within ``max_tilt_deg`` of straight down (-up).
2. ``covered``: every switched-on pad lies on surface the scan sees.  Rays along the
   approach from points on each pad find the posed part's own surface under the pad (its
   material: within the gripper's compliance and the tolerance of the contact plane; a
   point over a hole is not material); a material point is *seen* when the scan's first
   surface at its pixel is there (:meth:`~o3dgrasp.picking.sensor.RangeImage.seen`), not
   nearer (another part covers it) and not farther or missing (out of sight).  A pad
   passes when at least ``min_seen_fraction`` of its material points are seen.
3. ``collision``: the volume the gripper sweeps from its pre-grasp to the grasp
   (:mod:`o3dgrasp.picking.volumes`) holds no scan surface and no bin: rays along the
   approach over the volume's cylinders must reach the contact plane (less the
   clearance: the gripper's compliance plus the tolerance, the instance's own surface)
   without hitting the scan's surface or the bin, and must not start behind the scan's
   surface (inside what the sensor cannot see through).
4. ``holds``: the grasps JSON says the grasp holds (null, unknown, fails unless
   ``allow_unknown_holds``).

The pick order (:attr:`~o3dgrasp.picking.model.PickResult.order`) ranks the instances that
have a free grasp: the most exposed first (the seen fraction of the part's surface that
faces the sensor, in steps of 10 %), then the highest (centre of gravity along up), then
the best free grasp's score.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from .._open3d import import_open3d
from ..results.picking import (
    DEFAULT_APPROACH_MM,
    BinScene,
    InstancePicks,
    PickResult,
    PickSettings,
)
from .sensor import RangeImage, SensorView
from .volumes import pad_samples, sweep_rays, wall_columns

__all__ = ["approach_distance_mm", "check_picks"]

logger = logging.getLogger(__name__)

#: Rays cast in one call at most (memory).
_RAY_CHUNK = 2_000_000
#: A part's surface facing the sensor this little (cosine) does not count for exposure.
_MIN_FACING = 0.2
#: Exposure is ranked in steps of this size.
_EXPOSURE_STEP = 0.1


@dataclass(frozen=True, slots=True)
class _Grasps:
    """Every grasp of every instance in one set of arrays."""

    world_from_tcp: np.ndarray  # (G, 4, 4) mm
    instance: np.ndarray  # (G,) index into scene.instances
    gripper: np.ndarray  # (G,) index into grippers
    pads_on: np.ndarray  # (G, P) bool
    holds: np.ndarray  # (G,) int8
    grippers: tuple  # unique Gripper objects
    starts: np.ndarray  # (I + 1,) first grasp of each instance


def approach_distance_mm(gripper, settings: PickSettings) -> float:
    """The approach distance for *gripper*: the settings', else the gripper's, else 50 mm."""
    if settings.approach_distance_mm is not None:
        return settings.approach_distance_mm
    value = getattr(gripper, "approach_distance_mm", None)
    return float(value) if value else DEFAULT_APPROACH_MM


def _stack(scene: BinScene) -> _Grasps:
    grippers: list = []
    where: dict[int, int] = {}
    poses, inst, grip, on, holds, starts = [], [], [], [], [], [0]
    width = max((i.pads_on.shape[1] for i in scene.instances), default=1)
    for k, i in enumerate(scene.instances):
        for gripper in i.grippers:
            if id(gripper) not in where:
                where[id(gripper)] = len(grippers)
                grippers.append(gripper)
        local = np.array([where[id(gripper)] for gripper in i.grippers], np.int64)
        poses.append(i.world_from_object @ i.object_from_tcp)
        inst.append(np.full(i.count, k, np.int64))
        grip.append(local[i.gripper_index])
        block = np.zeros((i.count, width), bool)
        block[:, : i.pads_on.shape[1]] = i.pads_on
        on.append(block)
        holds.append(i.holds)
        starts.append(starts[-1] + i.count)

    def cat(parts, shape, dtype):
        return np.concatenate(parts) if parts else np.zeros(shape, dtype)

    return _Grasps(
        cat(poses, (0, 4, 4), np.float64),
        cat(inst, (0,), np.int64),
        cat(grip, (0,), np.int64),
        cat(on, (0, width), bool),
        cat(holds, (0,), np.int8),
        tuple(grippers),
        np.array(starts, np.int64),
    )


def _cast(scene, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First hits ``t (M,)`` (inf on a miss) and unit hit normals ``(M, 3)``, in chunks."""
    o3d = import_open3d()
    t = np.empty(len(origins), np.float64)
    n = np.empty((len(origins), 3), np.float64)
    for a in range(0, len(origins), _RAY_CHUNK):
        b = min(a + _RAY_CHUNK, len(origins))
        rays = np.concatenate([origins[a:b], directions[a:b]], axis=1).astype(np.float32)
        hit = scene.cast_rays(o3d.core.Tensor(rays))
        t[a:b] = hit["t_hit"].numpy()
        n[a:b] = hit["primitive_normals"].numpy()
    return t, n


def _placed(poses: np.ndarray, local: np.ndarray) -> np.ndarray:
    """Gripper-frame points ``local (S, 3)`` placed at each pose: ``(G, S, 3)``.

    Elementwise, not matmul: BLAS threads for thousands of 3 x 3 products only cost time.
    """
    r = poses[:, None, :3, :3]
    out = poses[:, None, :3, 3] + r[..., 0] * local[None, :, :1]
    out += r[..., 1] * local[None, :, 1:2]
    out += r[..., 2] * local[None, :, 2:3]
    return out


def _turned(vectors: np.ndarray, rotation: np.ndarray) -> np.ndarray:
    """``vectors (N, 3) @ rotation.T`` without BLAS."""
    return np.einsum("nj,ij->ni", vectors, rotation)


def _seen_fractions(
    g: _Grasps, scene: BinScene, image: RangeImage, *, settings: PickSettings, mask: np.ndarray
) -> np.ndarray:
    """Per grasp in *mask*, the smallest seen fraction of the material under its switched-on
    pads (NaN for the others)."""
    o3d = import_open3d()
    tol = settings.surface_tolerance_mm
    G, P = g.pads_on.shape
    samples = [pad_samples(gripper) for gripper in g.grippers]
    rows, pads, materials, points, normals = [], [], [], [], []
    parts: dict[int, object] = {}  # one RaycastingScene per part, in its own frame
    for i, inst in enumerate(scene.instances):
        # The part's own surface under each pad point: rays along the approach, in the
        # part's frame, from a little above the contact plane.
        a, b = g.starts[i], g.starts[i + 1]
        for k, gripper in enumerate(g.grippers):
            idx = a + np.flatnonzero((g.gripper[a:b] == k) & mask[a:b])
            if not len(idx):
                continue
            part = parts.get(id(inst.part))
            if part is None:
                part = parts[id(inst.part)] = o3d.t.geometry.RaycastingScene()
                part.add_triangles(
                    inst.part.vertices_mm.astype(np.float32), inst.part.triangles.astype(np.uint32)
                )
            s = samples[k]
            back = gripper.compliance_mm + tol + 2.0
            poses = inst.object_from_tcp[idx - a]
            on = g.pads_on[idx][:, s.pad]
            n, m = np.nonzero(on)
            local = np.column_stack([s.xy, np.full(len(s.pad), -back)])
            origins = _placed(poses, local)[on]
            dirs = poses[n, :3, 2]
            t, hit_normals = _cast(part, origins, dirs)
            material = np.abs(t - back) <= gripper.compliance_mm + tol
            e = origins[material] + t[material, None] * dirs[material]
            r, shift = inst.world_from_object[:3, :3], inst.world_from_object[:3, 3]
            points.append(_turned(e, r) + shift)
            normals.append(_turned(hit_normals[material], r))
            rows.append(idx[n])
            pads.append(s.pad[m])
            materials.append(material)
    out = np.full(G, np.nan)
    if not rows:
        return out
    rows, pads, material = np.concatenate(rows), np.concatenate(pads), np.concatenate(materials)
    points, normals = np.concatenate(points), np.concatenate(normals)
    cos = np.abs(np.einsum("ij,ij->i", normals, image.view.directions(points)))
    seen = np.zeros(len(rows), bool)
    seen[material] = image.seen(points, tolerance_mm=tol, cos_to_ray=cos)
    key = rows * P + pads
    have = np.bincount(key, weights=material, minlength=G * P).reshape(G, P)
    good = np.bincount(key, weights=seen, minlength=G * P).reshape(G, P)
    with np.errstate(invalid="ignore", divide="ignore"):
        fraction = np.where(have > 0, good / have, 0.0)
    fraction = np.where(g.pads_on, fraction, np.inf)
    worst = fraction[mask].min(axis=1) if P else np.zeros(int(mask.sum()))
    out[mask] = np.where(np.isfinite(worst), worst, 0.0)  # no pad on: nothing holds it
    return out


def _collides(
    g: _Grasps, surface, image: RangeImage, *, settings: PickSettings, mask: np.ndarray
) -> np.ndarray:
    """Per grasp in *mask*, whether the swept gripper meets the scan's surface or the bin."""
    out = np.zeros(len(g.instance), bool)
    for k, gripper in enumerate(g.grippers):
        idx = np.flatnonzero((g.gripper == k) & mask)
        if not len(idx):
            continue
        clearance = gripper.compliance_mm + settings.surface_tolerance_mm
        rays = sweep_rays(
            gripper,
            approach_mm=approach_distance_mm(gripper, settings),
            clearance_mm=clearance,
        )
        if not len(rays.xy):
            continue
        poses = g.world_from_tcp[idx]
        local = np.column_stack([rays.xy, -rays.start_mm])
        origins = _placed(poses, local).reshape(-1, 3)
        dirs = np.repeat(poses[:, :3, 2], len(local), axis=0)
        t, _ = _cast(surface, origins, dirs) if surface is not None else (np.inf, None)
        hit = np.reshape(t < np.tile(rays.length_mm, len(idx)), (len(idx), -1))
        inside = image.behind(origins, clearance).reshape(len(idx), -1)
        out[idx] = (hit | inside).any(axis=1)
    return out


def _near_walls(g: _Grasps, bin_geometry, *, settings: PickSettings, mask: np.ndarray) -> np.ndarray:
    """Per grasp in *mask*, whether its swept gripper (pads at the grasp, along the approach
    and at the pre-grasp, and its body) comes nearer a wall of the bin than the clearance.

    Below the rim everything outside the bin's inside is solid: the walls have a
    thickness the scan never shows.  For a box, each column of the pads' and the body's
    sweep (:func:`~o3dgrasp.picking.volumes.wall_columns`), cut at the rim, must lie inside
    the inner box shrunk by the clearance; for a mesh bin, points along the columns must
    be farther than the clearance from its surface and not behind it.
    """
    out = np.zeros(len(g.instance), bool)
    if bin_geometry is None:
        return out
    c = settings.bin_clearance_mm
    for k, gripper in enumerate(g.grippers):
        idx = np.flatnonzero((g.gripper == k) & mask)
        if not len(idx):
            continue
        cols = wall_columns(gripper, approach_mm=approach_distance_mm(gripper, settings))
        poses = g.world_from_tcp[idx]
        near = _placed(poses, np.column_stack([cols.xy, -cols.near_mm]))  # (n, Q, 3)
        far = _placed(poses, np.column_stack([cols.xy, -cols.far_mm]))
        if bin_geometry.box_mm is not None:
            out[idx] = _outside_box(near, far, bin_geometry.box_mm, clearance_mm=c)
        else:
            out[idx] = _near_mesh(near, far, bin_geometry, clearance_mm=c)
    return out


def _outside_box(near: np.ndarray, far: np.ndarray, box_mm, *, clearance_mm: float) -> np.ndarray:
    """(n,) whether any segment near -> far (n, Q, 3), cut at the rim (the box's top),
    leaves the box's inside shrunk by the clearance sideways."""
    lo, hi = (np.asarray(b, np.float64) for b in box_mm)
    rim = hi[2]
    zn, zf = near[..., 2], far[..., 2]
    below = (zn <= rim) | (zf <= rim)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.clip((rim - zn) / (zf - zn), 0.0, 1.0)
    # the part of each segment below the rim: from its lower end to the rim (or its top)
    low, high = np.where((zn <= zf)[..., None], near, far), np.where((zn <= zf)[..., None], far, near)
    crossing = np.maximum(zn, zf) > rim
    cut = np.where(crossing[..., None], near + t[..., None] * (far - near), high)
    inside_lo, inside_hi = lo[:2] + clearance_mm, hi[:2] - clearance_mm

    def outside(p):
        xy = p[..., :2]
        return ((xy < inside_lo) | (xy > inside_hi)).any(axis=-1)

    return (below & (outside(low) | outside(cut))).any(axis=1)


def _near_mesh(near: np.ndarray, far: np.ndarray, bin_geometry, *, clearance_mm: float):
    """(n,) whether points along the segments near -> far come within the clearance of a
    mesh bin's walls (its faces steeper than 45°: the floor is the parts' to lie on), or lie
    behind them (seen from the bin's vertical axis)."""
    o3d = import_open3d()
    v, t = bin_geometry.vertices_mm, bin_geometry.triangles
    normal = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    steep = np.abs(normal[:, 2]) < np.sqrt(0.5) * np.linalg.norm(normal, axis=1)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(v.astype(np.float32), t[steep].astype(np.uint32))
    length = float(np.linalg.norm(far - near, axis=-1).max(initial=0.0))
    steps = max(1, math.ceil(length / max(clearance_mm, 1.0)))
    t = np.linspace(0.0, 1.0, steps + 1)
    points = near[:, :, None] + t[None, None, :, None] * (far - near)[:, :, None]  # (n, Q, S, 3)
    flat = points.reshape(-1, 3).astype(np.float32)
    distance = scene.compute_distance(o3d.core.Tensor(flat)).numpy()
    close = distance < clearance_mm
    # behind a wall: a horizontal ray from the point towards the bin's axis meets it first
    lo, hi = bin_geometry.vertices_mm.min(axis=0), bin_geometry.vertices_mm.max(axis=0)
    axis = 0.5 * (lo + hi)
    towards = np.column_stack([axis[0] - flat[:, 0], axis[1] - flat[:, 1], np.zeros(len(flat))])
    span = np.linalg.norm(towards, axis=1)
    unit = towards / np.maximum(span, 1e-9)[:, None]
    below_rim = flat[:, 2] <= hi[2]
    rays = np.concatenate([flat, unit.astype(np.float32)], axis=1).astype(np.float32)
    hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    behind = below_rim & (hit < span)
    return (close | behind).reshape(len(near), -1).any(axis=1)


def _outside_bin(scene: BinScene, *, tolerance_mm: float) -> np.ndarray:
    """(I,) whether each instance's centre of gravity lies beyond a wall or below the floor
    of the bin by more than *tolerance_mm* (a mesh bin: its bounding box)."""
    out = np.zeros(len(scene.instances), bool)
    if scene.bin is None or not len(scene.instances):
        return out
    if scene.bin.box_mm is not None:
        lo, hi = (np.asarray(b, np.float64) for b in scene.bin.box_mm)
    else:
        lo, hi = scene.bin.vertices_mm.min(axis=0), scene.bin.vertices_mm.max(axis=0)
    for i, inst in enumerate(scene.instances):
        m = inst.world_from_object
        cog = m[:3, :3] @ inst.part.center_of_gravity_mm + m[:3, 3]
        beyond = (cog[:2] < lo[:2] - tolerance_mm) | (cog[:2] > hi[:2] + tolerance_mm)
        out[i] = bool(beyond.any() or cog[2] < lo[2] - tolerance_mm)
    return out


def _surface_scene(image: RangeImage, bin_geometry):
    """The scan's first surface and the bin in one RaycastingScene (None if both empty)."""
    o3d = import_open3d()
    scene = o3d.t.geometry.RaycastingScene()
    vertices, triangles = image.surface()
    empty = True
    if len(triangles):
        scene.add_triangles(vertices, triangles)
        empty = False
    if bin_geometry is not None and len(bin_geometry.triangles):
        scene.add_triangles(
            bin_geometry.vertices_mm.astype(np.float32), bin_geometry.triangles.astype(np.uint32)
        )
        empty = False
    return None if empty else scene


def _exposure(inst, image: RangeImage, *, tol: float, rng: np.random.Generator) -> float:
    """Seen fraction of the posed part's surface that faces the sensor (area-weighted)."""
    m = inst.world_from_object
    v = inst.part.vertices_mm @ m[:3, :3].T + m[:3, 3]
    tri = v[inst.part.triangles]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    double = np.linalg.norm(cross, axis=1)
    keep = double > 0
    tri, cross, double = tri[keep], cross[keep], double[keep]
    normal = cross / double[:, None]
    facing = -np.einsum("ij,ij->i", normal, image.view.directions(tri.mean(axis=1)))
    weight = np.where(facing > _MIN_FACING, 0.5 * double * facing, 0.0)
    total = float(weight.sum())
    if total <= 0:
        return 0.0
    count = int(np.clip(total / image.pixel_mm**2, 64, 4000))
    pick = rng.choice(len(tri), size=count, p=weight / total)
    a, b = rng.random(count), rng.random(count)
    flip = a + b > 1
    a, b = np.where(flip, 1 - a, a), np.where(flip, 1 - b, b)
    t = tri[pick]
    points = t[:, 0] + a[:, None] * (t[:, 1] - t[:, 0]) + b[:, None] * (t[:, 2] - t[:, 0])
    return float(image.seen(points, tolerance_mm=tol, cos_to_ray=facing[pick]).mean())


def check_picks(scene: BinScene, settings: PickSettings | None = None) -> PickResult:
    """Check every grasp of every instance in the bin; the verdicts and the pick order.

    Parameters
    ----------
    scene : BinScene
        From :func:`o3dgrasp.picking.load_scene` (or built in memory).
    settings : PickSettings, optional

    Returns
    -------
    PickResult

    Examples
    --------
    >>> scene = load_scene("samples/bin/scan.npy", "samples/bin/POSES.json",
    ...                    bin="0,0,0,450,330,150")  # doctest: +SKIP
    >>> result = check_picks(scene, PickSettings(max_tilt_deg=30))  # doctest: +SKIP
    >>> first = result.instances[result.order[0]]  # doctest: +SKIP
    """
    settings = settings or PickSettings()
    timings: dict[str, float] = {}
    clock = [time.perf_counter()]

    def lap(name: str) -> None:
        now = time.perf_counter()
        timings[name] = now - clock[0]
        clock[0] = now

    up = np.asarray(settings.up, dtype=np.float64)
    view = SensorView.make(scene.scan_mm, up=up, sensor_mm=settings.sensor_mm)
    image = RangeImage.build(scene.scan_mm, view, pixel_mm=settings.scan_pixel_mm)
    lap("range image")
    surface = _surface_scene(image, scene.bin)
    lap("surface")
    g = _stack(scene)
    approach = g.world_from_tcp[:, :3, 2]
    tilt = np.degrees(np.arccos(np.clip(-(approach @ up), -1.0, 1.0)))
    holds_ok = (g.holds == 1) | ((g.holds == -1) & settings.allow_unknown_holds)
    distance = np.array([approach_distance_mm(gr, settings) for gr in g.grippers])
    pre = g.world_from_tcp.copy()
    if len(g.instance):
        pre[:, :3, 3] -= distance[g.gripper, None] * approach
    lap("tilt, holds")
    # Each check runs on the grasps that passed the ones before it (the verdict is the
    # first failed check); holds, a look-up, runs on all.
    steep = tilt > settings.max_tilt_deg + 1e-9
    seen = _seen_fractions(g, scene, image, settings=settings, mask=~steep)
    with np.errstate(invalid="ignore"):
        unseen = seen < settings.min_seen_fraction
    lap("covered")
    candidates = ~steep & ~unseen
    collides = _collides(g, surface, image, settings=settings, mask=candidates)
    collides |= _near_walls(g, scene.bin, settings=settings, mask=candidates)
    lap("collision")
    outside = _outside_bin(scene, tolerance_mm=settings.surface_tolerance_mm)
    away = outside[g.instance] if len(g.instance) else np.zeros(0, bool)
    failed = np.stack([steep, unseen, collides, ~holds_ok, away], axis=1)
    failed[away, :-1] = False  # nothing else is checked for a part outside the bin
    verdict = np.where(failed.any(axis=1), failed.argmax(axis=1) + 1, 0).astype(np.int8)
    rng = np.random.default_rng(0)
    picks, keys = [], []
    for i, inst in enumerate(scene.instances):
        a, b = g.starts[i], g.starts[i + 1]
        free = np.flatnonzero(verdict[a:b] == 0)
        free = free[np.lexsort((inst.rank[free], inst.gripper_index[free]))]
        cog = inst.world_from_object[:3, :3] @ inst.part.center_of_gravity_mm
        height = float((cog + inst.world_from_object[:3, 3]) @ up)
        if outside[i]:
            logger.warning(
                "%s: instance %r lies outside the bin (its centre of gravity is beyond a "
                "wall or below the floor): none of its grasps is free",
                scene.poses_path,
                inst.id,
            )
        exposure = _exposure(inst, image, tol=settings.surface_tolerance_mm, rng=rng)
        picks.append(
            InstancePicks(
                inst.id,
                verdict[a:b],
                failed[a:b],
                seen[a:b],
                tilt[a:b],
                g.world_from_tcp[a:b],
                pre[a:b],
                free.astype(np.int64),
                exposure,
                height,
                bool(outside[i]),
            )
        )
        if len(free):
            step = round(exposure / _EXPOSURE_STEP)
            keys.append((-step, -height, -float(inst.score[free].max()), i))
    order = tuple(k[-1] for k in sorted(keys))
    lap("exposure, order")
    return PickResult(scene, settings, tuple(picks), order, image.pixel_mm, timings)
