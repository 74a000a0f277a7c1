"""Is a pose right?  The posed part's surface, checked against what the sensor sees.

Each surface sample of the posed part that faces the sensor (within :data:`FACING_DEG`
of its ray) falls on a pixel of the range image, where the scan's first surface is:

- **seen** within the tolerance (plus the depth change across a pixel at its slope):
  the scan confirms the part there;
- **nearer**: something covers the part there (neutral);
- **farther**, or nothing with the pixels around seen farther: the sensor sees past
  the part's surface, which cannot be where the pose puts it (**through**);
- no data: not seen.

``fitness`` is seen over all facing samples that are not covered; a pose with more than
:data:`MAX_THROUGH` of them *through* hides scan points seen behind it and is wrong, and
so is one that puts the part into the bin's floor or walls (those samples count as
*through* too, facing or not).
``visible_fraction`` is the share of the up-facing samples (normal within 70° of up)
seen, covered ones included in the count.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .model import OUTLINE_STEP_MM, Face, PartModel, bilinear
from .scene import ScanScene

__all__ = ["Check", "check_outline", "check_pose", "explained_pixels"]

#: The outline is checked this far outside it, mm.
OUTLINE_OFFSET_MM = 2.0
#: A pose whose outline runs through more than this share of continuing surface (where
#: it is not covered and not at a hole or edge) is wrong: the part would end mid-surface.
MAX_CONTINUED = 0.12
#: The step-down edges must fix the shift in both in-plane directions: at least this much
#: seen edge (mm) across the least fixed one.
MIN_FIXED_MM = 8.0

#: Samples whose normal is further than this from the sensor's ray do not count, degrees.
FACING_DEG = 75.0
#: A pose may see through at most this share of its uncovered facing samples.
MAX_THROUGH = 0.08
#: Up-facing, for ``visible_fraction``: normal within this of up, degrees.
UP_FACING_DEG = 70.0
#: Depth change across a pixel is capped at this slope (steeper is edge-on).
_MAX_TAN = 4.0


@dataclass(frozen=True, slots=True)
class Check:
    """A pose's verdict from the scan (see the module docstring); areas in mm²."""

    fitness: float
    through: float
    seen_mm2: float
    through_mm2: float
    visible_fraction: float
    seen_pixels: np.ndarray
    uncovered_mask: np.ndarray | None = None

    @property
    def score(self) -> float:
        """What the poses of one region are ranked by: area seen, less thrice what the pose
        would hide."""
        return self.seen_mm2 - 3.0 * self.through_mm2


def check_pose(
    scene: ScanScene, model: PartModel, world_from_object: np.ndarray, *, tolerance_mm: float,
    up: np.ndarray, stride: int = 1, mask: bool = False,
) -> Check:  # fmt: skip
    """Check one pose against the scan (*stride* > 1: every stride-th sample, for ranking)."""
    rot, shift = world_from_object[:3, :3], world_from_object[:3, 3]
    s = model.samples_mm[::stride]
    n = model.sample_normals[::stride] @ rot.T
    x = s @ rot.T + shift
    image = scene.image
    inside_bin = ~scene.outside(x, tolerance_mm)
    rays = scene.view.directions(x)
    cos = -np.einsum("ij,ij->i", n, rays)
    facing = cos >= math.cos(math.radians(FACING_DEG))
    flat, seen_depth, own = image.lookup(x[facing])
    c = np.clip(cos[facing], 1e-6, 1.0)
    tol = tolerance_mm + 0.75 * image.pixel_mm * np.minimum(np.sqrt(1 - c * c) / c, _MAX_TAN)
    with np.errstate(invalid="ignore"):
        diff = seen_depth - own
        seen = np.abs(diff) <= tol
        nearer = diff < -tol
        farther = diff > tol
    uncovered = ~nearer
    count = max(int(uncovered.sum()), 1)
    area = model.sample_area_mm2 * stride
    up_facing = (n @ up) >= math.cos(math.radians(UP_FACING_DEG))
    up_seen = _per_sample(facing, seen)
    visible = float(up_seen[up_facing].sum()) / max(int(up_facing.sum()), 1)
    # Samples in the bin's solid are impossible, like cover where the sensor sees through;
    # and so is a sample facing away from the sensor in space it saw empty (the edges of
    # a channel's walls turned down beside what it shows).  Surfaces seen edge-on are left
    # out: a thin wall edge-on is no pixel of the range image.
    away = cos <= -math.cos(math.radians(FACING_DEG))
    free = image.in_front(x[away], tolerance_mm + image.pixel_mm)
    solid = int((~inside_bin).sum()) + int(free.sum())
    return Check(
        fitness=float(seen.sum()) / count,
        through=float(farther.sum() + solid) / count,
        seen_mm2=float(seen.sum()) * area,
        through_mm2=float(farther.sum() + solid) * area,
        visible_fraction=visible,
        seen_pixels=np.unique(flat[seen & (flat >= 0)]),
        uncovered_mask=_per_sample(facing, uncovered) if mask else None,
    )


def _per_sample(facing: np.ndarray, among_facing: np.ndarray) -> np.ndarray:
    """Per sample: facing the sensor and *among_facing* (a mask over the facing ones)."""
    out = np.zeros(len(facing), bool)
    out[np.flatnonzero(facing)[among_facing]] = True
    return out


def check_outline(
    scene: ScanScene, model: PartModel, world_from_object: np.ndarray, *, face: Face,
    step_mm: float,
) -> tuple[float, float]:  # fmt: skip
    """The posed face's outline against the scan just outside it.

    Outside each outline point (along the outline's normal in the face's plane, by
    :data:`OUTLINE_OFFSET_MM` or one and a half pixels) the sensor must see something
    farther (a step down: the part's edge is there) or nearer (something covers the edge);
    the face's own plane continuing there means the pose is wrong.  Where the part itself
    continues (a bend), nothing is judged.  Returns the share of judged points where the
    plane continues and how well the step-down points fix the shift in the plane: the
    smaller eigenvalue of the sum of their outline normals' outer products, times the
    outline's spacing (about the length of seen edge, mm, facing the direction the part
    could slide in: 0 when all seen edges are parallel).  Returns the share of outline points where the plane
    continues (of those not covered and with data) and the count of step-down points.
    """
    sdf, corner, cell = face.sdf()
    stride = max(1, len(face.outline_uv) // 2000)
    uv = face.outline_uv[::stride]
    _, gx, gy = bilinear(sdf, (uv[:, ::-1] - corner) / cell - 0.5, cell)
    g = np.stack([gx, gy], axis=1)
    norm = np.linalg.norm(g, axis=1)
    ok = norm > 0.5
    offset = max(OUTLINE_OFFSET_MM, 1.5 * scene.image.pixel_mm)
    out_uv = uv[ok] + offset * g[ok] / norm[ok, None]
    local = np.concatenate([out_uv, np.zeros((len(out_uv), 1))], axis=1)
    in_object = local @ face.frame[:3, :3].T + face.frame[:3, 3]
    on_part = model.distance_mm(in_object) <= 0.5 * offset  # the part goes on: a bend
    x = in_object[~on_part] @ world_from_object[:3, :3].T + world_from_object[:3, 3]
    frame = world_from_object @ face.frame
    _, seen_depth, own = scene.image.lookup(x)
    normal = frame[:3, 2]
    cos = np.abs(scene.view.directions(x) @ normal)
    margin = 0.5 * step_mm / np.maximum(cos, 0.2)  # half a step along the normal, as depth
    with np.errstate(invalid="ignore"):
        diff = seen_depth - own
        down = diff > 2.0 * margin
        continued = np.abs(diff) <= margin
    judged = int(down.sum() + continued.sum())
    # How well the seen edges fix the shift: the outline normals where a step down is seen,
    # in both in-plane directions (a strip whose both ends are covered may slide along).
    n = (g[ok] / norm[ok, None])[~on_part][down]
    spread = np.linalg.eigvalsh(n.T @ n) if len(n) else np.zeros(2)
    fixed = float(spread[0]) * stride * OUTLINE_STEP_MM  # mm of edge across the weak way
    return (float(continued.sum()) / judged if judged else 0.0), fixed


def explained_pixels(
    scene: ScanScene, model: PartModel, world_from_object: np.ndarray, *, tolerance_mm: float
) -> np.ndarray:
    """The valid pixels whose point lies on the posed part's surface (flat indices)."""
    rot, shift = world_from_object[:3, :3], world_from_object[:3, 3]
    x = model.samples_mm @ rot.T + shift
    uv, _ = scene.view.to_image(x)
    img = scene.image
    f = (uv - img.origin_uv) / img.pixel_mm
    h, w = img.shape
    lo = np.floor(np.nanmin(f, axis=0)).astype(int) - 2
    hi = np.ceil(np.nanmax(f, axis=0)).astype(int) + 2
    c0, r0 = max(lo[0], 0), max(lo[1], 0)
    c1, r1 = min(hi[0], w), min(hi[1], h)
    if c1 <= c0 or r1 <= r0:
        return np.zeros(0, np.int64)
    rr, cc = np.mgrid[r0:r1, c0:c1]
    flat = (rr * w + cc).ravel()
    flat = flat[scene.valid[flat] & ~scene.bin_mask[flat]]
    local = (scene.points[flat] - shift) @ rot
    d = model.distance_mm(local)
    return flat[d <= tolerance_mm]
