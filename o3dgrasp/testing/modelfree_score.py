"""Judging model-free grasps on the true scene (``tools/bench.py --model-free``).

A reference that shares no code with ``pick --model-free``: the true parts (meshes at
their true poses), the bin's box and the gripper's pads, with Open3D's ray casting.  A
grasp (``world_from_tcp``, z the approach into the part, pads at z = 0) **holds** when:

1. its matrix is rigid (orthonormal within 1e-6, determinant +1, last row 0 0 0 1);
2. rays along the approach from 100 mm out, through each pad's centre and 3 rings of 16
   points (1/3, 2/3 and all of the pad shrunk by 0.5 mm), all first meet the same part
   within the gripper's compliance of the TCP plane (not another part, a hole, the bin,
   nothing);
3. the pads' force (vacuum x pad area, or the magnet's holding pressure x area) is at
   least twice the part's true weight (volume x density x g, the meshes are closed),
   and the peel safety F r / (W d) is at least 2: d the horizontal distance of the
   part's true centre of gravity from the pads' centroid, r the pads' reach towards it;
4. the column along -approach (radius: the farthest pad point from the TCP + 1 mm; from
   1.5 mm behind the contact plane to 150 mm back) meets no true surface (rays along the
   column on a 1 mm grid and its rim) and stays inside the bin's walls below the rim and
   above its floor.

:func:`precision_at` reads a gripper's offered grasps in pick order and gives p@1 and
p@10 (the first ten 20 mm apart, greedy on the TCPs).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["GRIPPERS", "TrueScene", "holding_grasps", "judge", "precision_at", "rules", "told", "true_scene"]

GRAVITY = 9.80665
SAFETY = 2.0
RING_POINTS = 16
OUT_MM = 100.0
COLUMN_BACK_MM = 150.0
COLUMN_FRONT_MM = 1.5
SPACING_MM = 20.0

#: The benchmark's grippers (gripper files' text) by name: a Ø20 mm pad that seals only
#: wholly covered, four Ø12 mm cups, a 40 x 20 mm magnet.
GRIPPERS = {
    "pad_20": """name = "pad_20"
kind = "vacuum"
compliance = 1.0
vacuum_kpa = 60.0
max_open_fraction = 0.0
[[pads]]
shape = "circle"
diameter = 20.0
x = 0.0
y = 0.0
""",
    "cups_12": """name = "cups_12"
kind = "vacuum"
compliance = 1.0
vacuum_kpa = 60.0
max_open_fraction = 0.0
"""
    + "".join(
        f'[[pads]]\nshape = "circle"\ndiameter = 12.0\nx = {x:g}\ny = {y:g}\n'
        for x, y in ((-15, -15), (15, -15), (-15, 15), (15, 15))
    ),
    "magnet_40x20": """name = "magnet_40x20"
kind = "magnetic"
compliance = 0.5
holding_n_per_cm2 = 12.0
[[pads]]
shape = "rect"
width = 40.0
height = 20.0
x = 0.0
y = 0.0
""",
}


@dataclass(frozen=True)
class TrueScene:
    """The true parts in the world: a ray-casting scene (geometry id = part index), each
    part's mass (kg) and centre of gravity (mm), and the bin's box ``(lo, hi)``."""

    rays: object
    mass_kg: np.ndarray
    cog_mm: np.ndarray
    box: tuple[np.ndarray, np.ndarray]
    sheet_mm2: np.ndarray | None = None
    """Each part's sheet area: half its surface (the two sides of a thin sheet), mm²."""


def true_scene(placed, box_lo, box_hi, *, density_g_cm3: float) -> TrueScene:
    """The judge's scene of *placed* parts (``o3dgrasp.testing.bins.PlacedPart``)."""
    import open3d as o3d

    rays = o3d.t.geometry.RaycastingScene()
    masses, cogs, sheets = [], [], []
    for p in placed:
        rot, shift = p.world_from_object[:3, :3], p.world_from_object[:3, 3]
        v = p.vertices_mm @ rot.T + shift
        t = np.asarray(p.triangles)
        rays.add_triangles(v.astype(np.float32), t.astype(np.uint32))
        volume, centre = _solid(v, t)
        masses.append(volume / 1000.0 * density_g_cm3 / 1000.0)
        cogs.append(centre)
        sheets.append(0.25 * np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1).sum())
    return TrueScene(rays, np.array(masses), np.array(cogs).reshape(-1, 3),
                     (np.asarray(box_lo, float), np.asarray(box_hi, float)), np.array(sheets))  # fmt: skip


def told(scene: TrueScene, *, thickness_mm: float, density_g_cm3: float) -> TrueScene:
    """The scene with each part's mass as the command is told it: its sheet area x
    *thickness_mm* x *density_g_cm3* (the denominator A of p@10 is counted at it)."""
    import dataclasses

    mass = scene.sheet_mm2 * thickness_mm / 1000.0 * density_g_cm3 / 1000.0
    return dataclasses.replace(scene, mass_kg=mass)


def _solid(v: np.ndarray, t: np.ndarray) -> tuple[float, np.ndarray]:
    """Volume (mm³) and centroid of a closed mesh (signed tetrahedra from the origin)."""
    a, b, c = v[t[:, 0]], v[t[:, 1]], v[t[:, 2]]
    six = np.einsum("ij,ij->i", a, np.cross(b, c))
    volume = six.sum() / 6.0
    centre = ((a + b + c) * six[:, None]).sum(axis=0) / (4.0 * six.sum())
    return abs(float(volume)), centre


def _pad_points(pad) -> tuple[np.ndarray, np.ndarray]:
    """A pad's judged points (centre, 3 rings of 16 on the pad shrunk by 0.5 mm) and its
    outline (64 points), in the TCP frame's x, y."""
    k = np.arange(RING_POINTS) * 2 * math.pi / RING_POINTS
    unit = np.stack([np.cos(k), np.sin(k)], axis=1)
    fine = np.arange(64) * 2 * math.pi / 64
    fine_unit = np.stack([np.cos(fine), np.sin(fine)], axis=1)
    if pad.shape == "circle":
        r = pad.diameter_mm / 2.0
        rings = [unit * (f * (r - 0.5)) for f in (1 / 3, 2 / 3, 1.0)]
        outline = fine_unit * r
    else:
        half = np.array([pad.width_mm / 2.0, pad.height_mm / 2.0])

        def square(u, h):  # the unit directions pushed out onto the rectangle of half-sides h
            scale = 1.0 / np.max(np.abs(u) / h, axis=1)
            return u * scale[:, None]

        rings = [square(unit, f * (half - 0.5)) for f in (1 / 3, 2 / 3, 1.0)]
        outline = square(fine_unit, half)
    turn = math.radians(getattr(pad, "angle_deg", 0.0))
    rot = np.array([[math.cos(turn), -math.sin(turn)], [math.sin(turn), math.cos(turn)]])
    centre = np.array([pad.x_mm, pad.y_mm])
    pts = np.concatenate([np.zeros((1, 2)), *rings]) @ rot.T + centre
    return pts, outline @ rot.T + centre


def _pad_area_mm2(pad) -> float:
    if pad.shape == "circle":
        return math.pi * (pad.diameter_mm / 2.0) ** 2
    return pad.width_mm * pad.height_mm


def judge(world_from_tcp: np.ndarray, gripper, scene: TrueScene) -> np.ndarray:
    """Per grasp ``(N,)``: whether it holds on the true scene (rules 1-4)."""
    return np.all(rules(world_from_tcp, gripper, scene), axis=0)


def rules(world_from_tcp: np.ndarray, gripper, scene: TrueScene) -> np.ndarray:
    """Per rule (rigid, on one part, force, peel, column) and grasp, ``(5, N)``: whether
    the grasp passes it."""
    import open3d as o3d

    m = np.asarray(world_from_tcp, np.float64).reshape(-1, 4, 4)
    n = len(m)
    if n == 0:
        return np.zeros((5, 0), bool)
    rot, tcp = m[:, :3, :3], m[:, :3, 3]
    rigid = (np.abs(rot @ rot.transpose(0, 2, 1) - np.eye(3)).max(axis=(1, 2)) <= 1e-6) & (
        np.linalg.det(rot) > 0) & np.all(m[:, 3] == (0.0, 0.0, 0.0, 1.0), axis=1)  # fmt: skip
    pads = [_pad_points(p) for p in gripper.pads]
    points = np.concatenate([p for p, _ in pads])  # (K, 2)
    outline = np.concatenate([o for _, o in pads])
    approach = rot[:, :, 2]
    # Rule 2: the pad points' rays from 100 mm out.
    local = np.concatenate([points, np.full((len(points), 1), -OUT_MM)], axis=1)
    origins = np.einsum("nij,kj->nki", rot, local) + tcp[:, None]
    dirs = np.broadcast_to(approach[:, None], origins.shape)
    cast = scene.rays.cast_rays(o3d.core.Tensor(
        np.concatenate([origins, dirs], axis=2).reshape(-1, 6).astype(np.float32)))  # fmt: skip
    t = cast["t_hit"].numpy().reshape(n, -1)
    gid = cast["geometry_ids"].numpy().astype(np.int64).reshape(n, -1)
    hit = np.isfinite(t) & (np.abs(t - OUT_MM) <= gripper.compliance_mm)
    part = gid[:, 0]
    on_part = np.all(hit & (gid == part[:, None]), axis=1) & (part < len(scene.mass_kg))
    # Rule 3: force against twice the true weight, and peel.
    index = np.where(on_part, part, 0)
    weight = scene.mass_kg[index] * GRAVITY
    area_m2 = sum(_pad_area_mm2(p) for p in gripper.pads) / 1e6
    if str(getattr(gripper.kind, "name", gripper.kind)) == "magnetic":
        force = gripper.holding_n_per_cm2 * area_m2 * 1e4
    else:
        force = gripper.vacuum_kpa * 1000.0 * area_m2
    up = np.array([0.0, 0.0, 1.0])
    centroid_xy = np.array([p.x_mm for p in gripper.pads]), np.array([p.y_mm for p in gripper.pads])
    pads_centre = np.stack([centroid_xy[0].mean(), centroid_xy[1].mean(), 0.0])
    centre_w = np.einsum("nij,j->ni", rot, pads_centre) + tcp
    offset = scene.cog_mm[index] - centre_w
    offset -= (offset @ up)[:, None] * up
    d = np.linalg.norm(offset, axis=1)
    towards = offset / np.maximum(d, 1e-9)[:, None]
    outline_w = np.einsum("nij,kj->nki", rot, np.concatenate(
        [outline - pads_centre[:2], np.zeros((len(outline), 1))], axis=1))  # fmt: skip
    reach = np.max(np.einsum("nkj,nj->nk", outline_w, towards), axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        peel = np.where(d > 1e-9, force * reach / (weight * d), np.inf)
    return np.stack([rigid, on_part, force >= SAFETY * weight, peel >= SAFETY,
                     _column_free(rot, tcp, outline, scene)])  # fmt: skip


def _column_free(rot, tcp, outline: np.ndarray, scene: TrueScene) -> np.ndarray:
    import open3d as o3d

    radius = float(np.linalg.norm(outline, axis=1).max()) + 1.0
    g = np.arange(-radius, radius + 1e-9, 1.0)
    gx, gy = np.meshgrid(g, g)
    disc = np.stack([gx.ravel(), gy.ravel()], axis=1)
    disc = disc[np.linalg.norm(disc, axis=1) <= radius]
    k = np.arange(64) * 2 * math.pi / 64
    disc = np.concatenate([disc, radius * np.stack([np.cos(k), np.sin(k)], axis=1)])
    length = COLUMN_BACK_MM - COLUMN_FRONT_MM
    start = np.concatenate([disc, np.full((len(disc), 1), -COLUMN_BACK_MM)], axis=1)
    origins = np.einsum("nij,kj->nki", rot, start) + tcp[:, None]
    dirs = np.broadcast_to(rot[:, :, 2][:, None], origins.shape)
    cast = scene.rays.cast_rays(o3d.core.Tensor(
        np.concatenate([origins, dirs], axis=2).reshape(-1, 6).astype(np.float32)))  # fmt: skip
    t = cast["t_hit"].numpy().reshape(len(tcp), -1)
    clear = ~np.any(t < length, axis=1)
    # The bin: points along the column's rim inside the walls below the rim, above the floor.
    lo, hi = scene.box
    along = np.linspace(-COLUMN_BACK_MM, -COLUMN_FRONT_MM, 30)
    rim = radius * np.stack([np.cos(k), np.sin(k)], axis=1)
    pts = np.concatenate([np.repeat(rim, len(along), axis=0), np.tile(along, len(rim))[:, None]], axis=1)
    world = np.einsum("nij,kj->nki", rot, pts) + tcp[:, None]
    below_rim = world[..., 2] < hi[2]
    inside = np.all((world[..., :2] >= lo[:2]) & (world[..., :2] <= hi[:2]), axis=2)
    in_bin = np.all(~below_rim | inside, axis=1) & np.all(world[..., 2] >= lo[2], axis=1)
    return clear & in_bin


def spaced(tcp_mm: np.ndarray, count: int = 10, spacing_mm: float = SPACING_MM) -> np.ndarray:
    """The first *count* of the TCPs (in their order) each at least *spacing_mm* from those
    kept before it (indices)."""
    kept: list[int] = []
    for i, p in enumerate(tcp_mm):
        if len(kept) >= count:
            break
        if not kept or np.linalg.norm(tcp_mm[kept] - p, axis=1).min() >= spacing_mm:
            kept.append(i)
    return np.array(kept, np.int64)


def holding_grasps(gripper, scene: TrueScene, *, parts=None, step_mm: float = 10.0) -> int:
    """A: how many holding grasps 20 mm apart the true scene offers on *parts* (indices;
    None: all): on a grid of *step_mm* over the bin, where a ray down first meets one of
    them, grasps along that surface's normal at 0°, 45°, 90° and 135°, judged, then spaced
    greedily (at most 10 are needed)."""
    import open3d as o3d

    lo, hi = scene.box
    xs = np.arange(lo[0] + step_mm / 2, hi[0], step_mm)
    ys = np.arange(lo[1] + step_mm / 2, hi[1], step_mm)
    gx, gy = np.meshgrid(xs, ys)
    xy = np.stack([gx.ravel(), gy.ravel()], axis=1)
    top = hi[2] + 200.0
    origins = np.concatenate([xy, np.full((len(xy), 1), top)], axis=1)
    cast = scene.rays.cast_rays(o3d.core.Tensor(np.concatenate(
        [origins, np.tile([0.0, 0.0, -1.0], (len(xy), 1))], axis=1).astype(np.float32)))  # fmt: skip
    t = cast["t_hit"].numpy()
    normal = cast["primitive_normals"].numpy().astype(np.float64)
    ok = np.isfinite(t)
    if parts is not None:
        ok &= np.isin(cast["geometry_ids"].numpy().astype(np.int64), np.asarray(parts, np.int64))
    normal = normal[ok] * np.where(normal[ok, 2:3] < 0, -1.0, 1.0)  # towards the sensor
    tcp = np.concatenate([xy[ok], (top - t[ok])[:, None]], axis=1)
    z = -normal
    helper = np.where(np.abs(z[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    x0 = helper - np.einsum("ij,ij->i", helper, z)[:, None] * z
    x0 /= np.linalg.norm(x0, axis=1, keepdims=True)
    y0 = np.cross(z, x0)
    out = []
    for angle in (0.0, 45.0, 90.0, 135.0):
        a = math.radians(angle)
        x = math.cos(a) * x0 + math.sin(a) * y0
        m = np.tile(np.eye(4), (len(tcp), 1, 1))
        m[:, :3, :3] = np.stack([x, np.cross(z, x), z], axis=2)
        m[:, :3, 3] = tcp
        out.append(m[judge(m, gripper, scene)])
    good = np.concatenate(out)
    return len(spaced(good[:, :3, 3])) if len(good) else 0


def precision_at(holds: np.ndarray, tcp_mm: np.ndarray, available: int) -> tuple[float, float, int, int]:
    """p@1 and p@10 of one gripper's offered grasps in pick order (*holds* per grasp), with
    *available* (A) holding grasps on the true scene; and p@10's numerator and denominator."""
    if not len(holds):
        first = 1.0 if available == 0 else 0.0
        return first, (1.0 if available == 0 else 0.0), 0, min(10, available)
    first = float(holds[0])
    top = spaced(tcp_mm)
    good = int(holds[top].sum())
    denominator = max(len(top), min(10, available))
    return first, good / denominator if denominator else 1.0, good, denominator
