"""Would the free grasps of a pick hold the parts where they really lie?

For ``pick --grasps``'s test and benchmark: the poses came from ``locate``, so a free
grasp is judged against the scene's known poses (``TRUTH.json``), not the located ones.
A free grasp **holds** when, with the gripper at its ``world_from_tcp``:

1. every switched-on pad's centre and a ring at :data:`RING` of its size, cast along the
   approach from :data:`BACK_MM` behind the contact plane, first meets the part it was
   planned on, at its true pose, within :data:`PLANE_MM` of the TCP plane;
2. on a flat part (no bend): the approach is within :data:`NORMAL_DEG` of the normal of
   the face the pads meet, and the TCP lies within :data:`PLANE_MM` of that face's plane;
3. on a flat part: each pad, less :data:`RIM_MM` at its rim, lies wholly on material
   (every point of it meets the part within :data:`PLANE_MM` of the TCP plane: inside the
   outline, off the holes).

A free grasp of a report that matches no true instance holds nothing.  Pads are circles
or rectangles (the grippers of the benchmark); a gripper with a contact mesh is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .._open3d import import_open3d
from ..picking.volumes import disc_points

__all__ = ["HoldScore", "free_grasps_hold"]

#: The ring's size as a share of the pad's (its radius, or its half sides).
RING = 0.9
#: How far behind the contact plane the rays start, mm.
BACK_MM = 20.0
#: How near the TCP plane a ray must meet the part, mm.
PLANE_MM = 1.0
#: How far the approach may be from the face's normal on a flat part, degrees.
NORMAL_DEG = 5.0
#: What is left off the pad's rim for the material check, mm.
RIM_MM = 0.5
#: The spacing of the material check's points inside a rectangle pad, mm.
_GRID_MM = 2.0


@dataclass(frozen=True, slots=True)
class HoldScore:
    """Free grasps checked, and those that hold, in all and per failed criterion."""

    free: int
    holds: int
    missed_part: int
    """... of which this many do not meet their part where planned (or have no true part)."""
    off_normal: int
    off_material: int

    @property
    def share(self) -> float:
        return self.holds / self.free if self.free else float("nan")


def _pad_points(pad) -> tuple[np.ndarray, np.ndarray]:
    """(centre and ring points, material points) of one pad, gripper frame xy (mm)."""
    if pad.shape == "circle":
        r = pad.diameter_mm / 2.0
        n = 16
        angle = np.arange(n) * (2.0 * math.pi / n)
        ring = RING * r * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        inner = disc_points(max(r - RIM_MM, 0.0))
    elif pad.shape == "rectangle":
        hw, hh = pad.width_mm / 2.0, pad.height_mm / 2.0
        ring = RING * np.array([[-hw, -hh], [hw, -hh], [hw, hh], [-hw, hh], [0, -hh], [hw, 0],
                                [0, hh], [-hw, 0]])  # fmt: skip
        u = np.linspace(-(hw - RIM_MM), hw - RIM_MM, max(2, math.ceil(2 * hw / _GRID_MM) + 1))
        v = np.linspace(-(hh - RIM_MM), hh - RIM_MM, max(2, math.ceil(2 * hh / _GRID_MM) + 1))
        inner = np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)
        c, s = math.cos(math.radians(pad.angle_deg)), math.sin(math.radians(pad.angle_deg))
        turn = np.array([[c, s], [-s, c]])
        ring, inner = ring @ turn, inner @ turn
    else:
        raise ValueError(f"pad shape {pad.shape!r} is not scored")
    centre = np.array([[pad.x_mm, pad.y_mm]])
    return np.concatenate([centre, ring + centre]), inner + centre


def free_grasps_hold(picks, score, truth, meshes, *, flat) -> HoldScore:
    """Check every free grasp of *picks* (a PickResult on located instances).

    Parameters
    ----------
    picks : PickResult
        ``check_picks`` on the scene of the located instances.
    score : Score
        ``match_instances`` of those instances against *truth* (report k is
        ``picks.scene.instances[k]``).
    truth : sequence of (part_name, (4, 4) world_from_object, visible_fraction)
    meshes : mapping part_name -> (vertices_mm, triangles)
    flat : mapping part_name -> bool
        Whether the part has no bend (criteria 2 and 3 apply).
    """
    o3d = import_open3d()
    scene = o3d.t.geometry.RaycastingScene()
    for name, pose, _ in truth:
        v, t = meshes[name]
        world = np.asarray(v, np.float64) @ pose[:3, :3].T + pose[:3, 3]
        scene.add_triangles(world.astype(np.float32), np.asarray(t, np.uint32))
    truth_of = {i.report: i.truth for i in score.instances if i.report >= 0}
    counts = np.zeros(5, np.int64)  # free, holds, missed part, off normal, off material
    for k, (inst, verdicts) in enumerate(zip(picks.scene.instances, picks.instances, strict=True)):
        grasps = np.asarray(verdicts.free, np.int64)
        counts[0] += len(grasps)
        j = truth_of.get(k)
        if j is None:
            counts[2] += len(grasps)
            continue
        for gi, gripper in enumerate(inst.grippers):
            mine = grasps[inst.gripper_index[grasps] == gi]
            if len(mine):
                counts[1:] += _judge(scene, o3d, gripper, verdicts.world_from_tcp[mine],
                                     inst.pads_on[mine, : len(gripper.pads)], part=j,
                                     flat=flat[truth[j][0]])  # fmt: skip
    return HoldScore(*(int(c) for c in counts))


def _judge(scene, o3d, gripper, world_from_tcp, pads_on, *, part: int, flat: bool) -> np.ndarray:
    """(holds, missed part, off normal, off material) of one gripper's free grasps."""
    if gripper.contact_triangles_mm is not None:
        raise ValueError(f"gripper {gripper.name!r}: a contact mesh is not scored")
    rings, inner = zip(*(_pad_points(p) for p in gripper.pads), strict=True)
    # Per grasp, every pad's points; a pad switched off passes whatever it meets.
    ids, t, normals = _cast(scene, o3d, world_from_tcp, _stacked(rings))  # (N, P, R)
    meets = (ids == part) & (np.abs(t - BACK_MM) <= PLANE_MM)
    ok = np.all(meets | ~pads_on[:, :, None], axis=(1, 2)) & pads_on.any(axis=1)
    normal_ok = np.ones(len(ok), bool)
    material_ok = np.ones(len(ok), bool)
    if flat:
        n = len(ok)
        first = np.argmax(pads_on, axis=1)  # the first switched-on pad's centre ray
        normal = np.where((ids[np.arange(n), first, 0] == part)[:, None],
                          normals[np.arange(n), first, 0], 0.0)  # fmt: skip
        approach = world_from_tcp[:, :3, 2]
        cos = -np.einsum("ij,ij->i", normal, approach)
        centre = np.array([(p.x_mm, p.y_mm) for p in gripper.pads])[first]
        hit = (world_from_tcp[:, :3, 3] + centre[:, :1] * world_from_tcp[:, :3, 0]
               + centre[:, 1:] * world_from_tcp[:, :3, 1]
               + (t[np.arange(n), first, 0] - BACK_MM)[:, None] * approach)  # fmt: skip
        off_plane = np.abs(np.einsum("ij,ij->i", world_from_tcp[:, :3, 3] - hit, normal))
        normal_ok = (cos >= math.cos(math.radians(NORMAL_DEG))) & (off_plane <= PLANE_MM)
        ids_in, t_in, _ = _cast(scene, o3d, world_from_tcp, _stacked(inner))
        on = (ids_in == part) & (np.abs(t_in - BACK_MM) <= PLANE_MM)
        material_ok = np.all(on | ~pads_on[:, :, None], axis=(1, 2))
    return np.array([
        int((ok & normal_ok & material_ok).sum()), int((~ok).sum()),
        int((ok & ~normal_ok).sum()), int((ok & normal_ok & ~material_ok).sum()),
    ])  # fmt: skip


def _stacked(points: tuple[np.ndarray, ...]) -> np.ndarray:
    """Per pad point lists as one ``(P, R, 2)`` array (a shorter list repeats its first
    point, which judges the same)."""
    most = max(len(x) for x in points)
    return np.stack([np.concatenate([x, np.repeat(x[:1], most - len(x), 0)]) for x in points])


def _cast(scene, o3d, world_from_tcp: np.ndarray, xy: np.ndarray):
    """First hits of rays along each grasp's approach through gripper points *xy*
    (``(P, R, 2)``, from :data:`BACK_MM` behind the contact plane), ``(N, P, R)`` each:
    geometry ids (-1: none), t, and normals ``(N, P, R, 3)``."""
    local = np.concatenate([xy, np.full((*xy.shape[:2], 1), -BACK_MM)], axis=-1)
    rot, shift = world_from_tcp[:, :3, :3], world_from_tcp[:, :3, 3]
    origins = np.einsum("nij,prj->npri", rot, local) + shift[:, None, None]
    directions = np.broadcast_to(world_from_tcp[:, None, None, :3, 2], origins.shape)
    rays = np.concatenate([origins, directions], axis=-1).reshape(-1, 6)
    out = scene.cast_rays(o3d.core.Tensor(np.ascontiguousarray(rays, np.float32)))
    shape = origins.shape[:3]
    ids = out["geometry_ids"].numpy().astype(np.int64).reshape(shape)
    ids[ids == 4294967295] = -1
    t = out["t_hit"].numpy().astype(np.float64).reshape(shape)
    return ids, t, out["primitive_normals"].numpy().astype(np.float64).reshape(*shape, 3)
