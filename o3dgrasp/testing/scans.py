"""Synthetic one-sided scans of a mesh, and how a scan's grasps agree with the CAD's.

For tests and ``tools/scan_agreement.py``: :func:`synthetic_scan` samples what an
orthographic sensor sees of a part (random rays from the sensor's side, first hits
only), adds Gaussian noise along the surface normal and uniform outliers;
:func:`compare_runs` measures the agreement figures of docs/plugins.md between the
pipeline's results on the CAD part and on its scan.  Millimetres, object frame.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .._open3d import import_open3d
from ..grasps import cell_maxima, grid_cells
from ..part import make_part
from ..pipeline import generate_grasps
from ..projection import apply_seen_rule, project_part, view_frame

__all__ = [
    "Agreement",
    "cad_run_like",
    "compare_motion",
    "compare_runs",
    "synthetic_scan",
    "top_only_views",
    "top_view",
    "write_cloud",
]


def synthetic_scan(
    vertices_mm: np.ndarray,
    triangles: np.ndarray,
    *,
    towards_sensor=(0.0, 0.0, 1.0),
    points_per_mm2: float = 1.0,
    noise_mm: float = 0.3,
    outlier_fraction: float = 0.01,
    outlier_margin_mm: float = 10.0,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Points an orthographic sensor on the *towards_sensor* side sees of a mesh.

    Rays start at uniformly random positions over the part's outline seen from the
    sensor (*points_per_mm2* per mm² of that outline) and keep their first hit; each
    hit moves along its surface normal by N(0, *noise_mm*).  Then *outlier_fraction* of
    the returned points are outliers, uniform in the hits' bounding box grown by
    *outlier_margin_mm*.  The order is shuffled.

    Returns
    -------
    points : (N, 3) float64
    normals : (N, 3) float64
        Unit normals facing the sensor (the true face normal; random for outliers).
    """
    o3d = import_open3d()
    rng = np.random.default_rng(seed)
    v = np.asarray(vertices_mm, dtype=np.float64)
    t = np.asarray(towards_sensor, dtype=np.float64)
    t = t / np.linalg.norm(t)
    helper = np.eye(3)[int(np.argmin(np.abs(t)))]
    e1 = np.cross(helper, t)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(t, e1)
    local = v @ np.stack([e1, e2, t], axis=1)
    lo, hi = local.min(axis=0), local.max(axis=0)
    n_rays = round(points_per_mm2 * (hi[0] - lo[0]) * (hi[1] - lo[1]))
    uv = rng.uniform(lo[:2], hi[:2], size=(n_rays, 2))
    origins = uv[:, :1] * e1 + uv[:, 1:] * e2 + (hi[2] + 1.0) * t
    rays = np.concatenate([origins, np.broadcast_to(-t, origins.shape)], axis=1)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(v.astype(np.float32), np.asarray(triangles).astype(np.uint32))
    hit = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))
    t_hit = hit["t_hit"].numpy().astype(np.float64)
    ok = np.isfinite(t_hit)
    normals = hit["primitive_normals"].numpy().astype(np.float64)[ok]
    normals = np.where((normals @ t)[:, None] < 0, -normals, normals)
    points = origins[ok] - t_hit[ok, None] * t
    points += rng.normal(0.0, noise_mm, size=len(points))[:, None] * normals
    n_out = round(outlier_fraction * len(points) / max(1.0 - outlier_fraction, 1e-9))
    box_lo = points.min(axis=0) - outlier_margin_mm
    box_hi = points.max(axis=0) + outlier_margin_mm
    outliers = rng.uniform(box_lo, box_hi, size=(n_out, 3))
    out_normals = rng.normal(size=(n_out, 3))
    out_normals /= np.linalg.norm(out_normals, axis=1, keepdims=True)
    out_normals = np.where((out_normals @ t)[:, None] < 0, -out_normals, out_normals)
    order = rng.permutation(len(points) + n_out)
    return (
        np.concatenate([points, outliers])[order],
        np.concatenate([normals, out_normals])[order],
    )


def write_cloud(path, points: np.ndarray, normals: np.ndarray | None = None) -> str:
    """Write a point cloud with Open3D (format from the suffix; ``.npy`` with NumPy)."""
    path = str(path)
    if path.lower().endswith(".npy"):
        np.save(path, np.asarray(points, dtype=np.float64))
        return path
    o3d = import_open3d()
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    if normals is not None:
        cloud.normals = o3d.utility.Vector3dVector(np.asarray(normals, np.float64))
    if not o3d.io.write_point_cloud(path, cloud):
        raise OSError(f"{path}: could not write the point cloud")
    return path


@dataclass(frozen=True, slots=True)
class Agreement:
    """How one gripper's results on a scan agree with those on the CAD part.

    Attributes
    ----------
    gripper : str
    position_mm : float
        Over the scan's top grasps, the largest distance to the nearest CAD grasp
        position whose approach is within ``angle_limit_deg`` (inf if none is).  CAD
        grasp positions are every pixel the CAD run's pick rule treats as near-best in
        its grid cell (see :func:`compare_runs`).
    angle_deg : float
        Over the same grasps, the largest approach angle to that CAD position.
    strict_position_mm, strict_angle_deg : float
        The same against the CAD run's own grasps only.
    og_rms, combined_rms : float
        RMS difference of H_og and of H_c between the CAD's and the scan's top views,
        over the CAD's top-view part pixels where the gripper may grasp (its candidates:
        no collision), the pixels whose values reach an output.
    holes : int
        Holes (enclosed empty regions) in the CAD's top-view mask.
    holes_open : int
        Of those, holes whose inside (more than two pixels from the hole's edge) is empty
        in the scan's mask.
    hole_open_fraction : float
        Smallest fraction of a CAD hole's pixels that are empty in the scan's mask.
    """

    gripper: str
    position_mm: float
    angle_deg: float
    strict_position_mm: float
    strict_angle_deg: float
    og_rms: float
    combined_rms: float
    holes: int
    holes_open: int
    hole_open_fraction: float


def top_view(result, towards_sensor) -> int:
    """Index of the kept view whose viewer sits on the *towards_sensor* side."""
    t = np.asarray(towards_sensor, dtype=np.float64)
    scores = [float(-v.direction @ t) if v.kept else -np.inf for v in result.views]
    return int(np.argmax(scores))


def top_only_views(part, settings, *, towards_sensor=(0.0, 0.0, 1.0)):
    """The part's projections with only the view from the sensor's side kept.

    The views are the pipeline's, with the rule it applies to a one-sided scan
    (:func:`~o3dgrasp.projection.apply_seen_rule`).  Pass them to :func:`~o3dgrasp.pipeline.generate_grasps` (``views=``) to run the CAD
    part as a one-sided scan sees it: its heatmaps are then normalised over the same
    view as the scan's, and its grasps come from that view only (like with like).
    """
    views = project_part(
        part,
        pixel_size_mm=settings.pixel_size_mm,
        view_axes=settings.view_axes,
        min_view_fraction=settings.min_view_fraction,
    )
    return tuple(apply_seen_rule(views, np.asarray(towards_sensor, dtype=np.float64)))


def cad_run_like(scan, cad_part, grippers, *, settings=None, towards_sensor=(0.0, 0.0, 1.0)):
    """The CAD part's run to compare a scan's run with: same view, same frame.

    *settings* default to the scan run's (``scan.settings``): both runs must use the same.

    The CAD part is run with only its view from the sensor's side (:func:`top_only_views`),
    so both runs normalise their heatmaps over the same view.  Where the CAD part's
    frame is a tie (a part as heavy on either side of its middle, whose in-plane axes'
    signs the pipeline takes from the file's axes), the scan's noise may break the tie
    the other way, turning its frame half a turn about the top axis; the image grid and
    the grasp grid then start from the other corner.  So the CAD part is also run turned
    half a turn (results mapped back), and the run whose frame matches the scan's is
    returned.
    """
    if settings is None:
        settings = scan.settings
    scan_x = view_frame(scan.part, scan.settings.view_axes)[:3, 0]
    frame = view_frame(cad_part, settings.view_axes)
    turn = frame @ np.diag([-1.0, -1.0, 1.0, 1.0]) @ np.linalg.inv(frame)
    t = np.asarray(towards_sensor, dtype=np.float64)
    best = None
    for motion in (np.eye(4), turn):
        moved = cad_part.vertices_mm @ motion[:3, :3].T + motion[:3, 3]
        part = make_part(moved, cad_part.triangles, path=cad_part.path)
        views = top_only_views(part, settings, towards_sensor=motion[:3, :3] @ t)
        back = np.linalg.inv(motion)
        result = _moved_result(
            generate_grasps(part, grippers, settings, views=views), back, cad_part
        )
        x = back[:3, :3] @ view_frame(part, settings.view_axes)[:3, 0]
        if best is None or float(x @ scan_x) > best[0] + 1e-9:
            best = (float(x @ scan_x), result)
    return best[1]


def _moved_result(result, motion: np.ndarray, part):
    """*result* with every pose, view and normal moved by the rigid *motion* (4 x 4)."""
    r = motion[:3, :3]
    views = tuple(
        replace(
            v,
            object_from_pixel=motion @ v.object_from_pixel,
            direction=r @ v.direction,
            normals=(v.normals.astype(np.float64) @ r.T).astype(np.float32),
        )
        for v in result.views
    )
    grippers = tuple(
        replace(
            g,
            grasps=tuple(replace(q, object_from_tcp=motion @ q.object_from_tcp) for q in g.grasps),
        )
        for g in result.grippers
    )
    return replace(result, part=part, views=views, grippers=grippers)


def compare_runs(
    cad,
    scan,
    *,
    towards_sensor=(0.0, 0.0, 1.0),
    top: int = 5,
    angle_limit_deg: float = 3.0,
    tie: float | None = None,
) -> list[Agreement]:
    """Agreement of a scan's :class:`~o3dgrasp.results.GraspResult` with the CAD's.

    Both runs must use the same grippers and settings (grippers are matched by name);
    get the CAD run from :func:`cad_run_like` to compare like with like.

    A grasp is the middle of its grid cell's near-best pixels, those within the pick
    tolerance of the cell's best (:func:`~o3dgrasp.grasps.cell_maxima`).  Where many
    pixels score alike (a ring around a central hole, an edge at one distance from the
    centre of gravity) a scan's noise reshapes that set, so every near-best pixel of a
    CAD cell counts as a CAD grasp position: those within *tie* (of H_c; default the
    CAD run's own pick tolerance) of the cell's best.
    """
    if tie is None:
        tie = cad.settings.pick_tolerance * cad.settings.weights.total
    cad_top, scan_top = top_view(cad, towards_sensor), top_view(scan, towards_sensor)
    cad_view, scan_view = cad.views[cad_top], scan.views[scan_top]
    rows, cols = np.nonzero(cad_view.mask)
    _, sr, sc = _lookup(cad_view, scan_view, (rows, cols))
    holes, opened, fraction = _holes(cad_view, scan_view)
    by_name = {g.gripper.name: g for g in scan.grippers}
    out = []
    for cad_g in cad.grippers:
        scan_g = by_name[cad_g.gripper.name]
        cad_maps = cad_g.heatmaps_of(cad_view.name)
        scan_maps = scan_g.heatmaps_of(scan_view.name)
        diffs = {}
        # Over the pixels that can become the gripper's grasps in the CAD run: a value
        # where the gripper collides reaches no output.
        can = cad_maps.candidates[rows, cols]
        for attr in ("H_og", "H_c"):
            a = np.asarray(getattr(cad_maps, attr), dtype=np.float64)[rows, cols][can]
            b = np.asarray(getattr(scan_maps, attr), dtype=np.float64)[sr, sc][can]
            diffs[attr] = float(np.sqrt(np.mean((a - b) ** 2))) if len(a) else 0.0
        chosen = scan_g.grasps[:top]
        own = (
            np.array([g.position_mm for g in cad_g.grasps]).reshape(-1, 3),
            np.array([g.approach for g in cad_g.grasps]).reshape(-1, 3),
        )
        strict = _grasp_match(own, chosen, angle_limit_deg=angle_limit_deg)
        center_mm = next(p.center_mm for p in cad_g.cells if p.view == cad_view.name)
        near_best = _equivalent_positions(cad, cad_view, cad_maps, center_mm=center_mm, tie=tie)
        loose = _grasp_match(near_best, chosen, angle_limit_deg=angle_limit_deg)
        out.append(
            Agreement(
                cad_g.gripper.name,
                *loose,
                *strict,
                diffs["H_og"],
                diffs["H_c"],
                holes,
                opened,
                fraction,
            )
        )
    return out


def _equivalent_positions(
    cad, view, maps, *, center_mm: tuple[float, float], tie: float
) -> tuple[np.ndarray, np.ndarray]:
    """Positions and approaches of the pixels within *tie* of their grid cell's best.

    The grid is the CAD run's (:func:`~o3dgrasp.grasps.grid_cells`, centred on
    *center_mm*); a cell's best is the H_c at its pick without tolerance
    (:func:`~o3dgrasp.grasps.cell_maxima` then picks among the cell's exact best).
    """
    rows, cols = np.nonzero(maps.candidates)
    if len(rows) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    grid = {
        "pixel_size_mm": cad.settings.pixel_size_mm,
        "grid_mm": cad.settings.grid_mm,
        "center_mm": center_mm,
    }
    cell = grid_cells(rows, cols, **grid)
    cell_of = np.zeros(maps.candidates.shape, np.int64)
    cell_of[rows, cols] = cell
    best_rows, best_cols = cell_maxima(maps.H_c, maps.candidates, **grid)
    best = np.full(int(cell.max()) + 1, -np.inf)
    best[cell_of[best_rows, best_cols]] = maps.H_c[best_rows, best_cols]
    score = maps.H_c[rows, cols]
    good = score >= best[cell] - tie
    positions = view.pixel_to_object(rows[good], cols[good])
    approaches = -view.normals[rows[good], cols[good]].astype(np.float64)
    return positions, approaches


def compare_motion(
    base, moved, motion: np.ndarray, *, top: int | None = None, score_tie: float = 1e-5
) -> tuple[float, float]:
    """Largest position (mm) and approach (deg) change of grasps under a rigid motion.

    Each grasp of the moved run is matched to the base run's grasp of the same rank,
    moved by *motion* (4 x 4), over every gripper and the first *top* ranks (all if None).
    Grasps whose scores lie within *score_tie* of each other are one tie: their order is
    the float rounding of the run, not a property of the part, so a moved grasp may match
    any base grasp of its rank's tie (the nearest).
    """
    worst_p, worst_a = 0.0, 0.0
    by_name = {g.gripper.name: g for g in moved.grippers}
    for g in base.grippers:
        m = by_name[g.gripper.name]
        if len(m.grasps) != len(g.grasps):
            return float("inf"), float("inf")
        if not g.grasps:
            continue
        expected = np.stack([motion @ a.object_from_tcp for a in g.grasps])
        base_scores = np.array([a.score for a in g.grasps])
        for rank, b in enumerate(m.grasps[:top]):
            tie = np.abs(base_scores - base_scores[rank]) <= score_tie
            dist = np.linalg.norm(expected[:, :3, 3] - b.position_mm, axis=1)
            j = int(np.argmin(np.where(tie, dist, np.inf)))
            worst_p = max(worst_p, float(dist[j]))
            cos = float(np.clip(expected[j, :3, 2] @ b.approach, -1.0, 1.0))
            worst_a = max(worst_a, float(np.degrees(np.arccos(cos))))
    return worst_p, worst_a


def _lookup(cad_view, scan_view, pixels: tuple[np.ndarray, np.ndarray]):
    """Scan-view pixels under CAD-view *pixels* ``(rows, cols)`` (the same object point).

    Returns ``inside`` (the point falls in the scan's image) and the scan pixel's row
    and column for every point, clamped to the image: beyond it, the nearest pixel of
    the scan's image stands in for the heatmaps' values there.
    """
    rows, cols = pixels
    height = cad_view.height_mm
    if np.isnan(height[rows, cols]).any():  # off the CAD's part (holes): its median height
        filled = np.where(np.isnan(height), np.nanmedian(height), height)
        cad_view = replace(cad_view, height_mm=filled)
    points = cad_view.pixel_to_object(rows, cols)
    xy = scan_view.object_to_pixel_xy(points)
    sc = np.floor(xy[:, 0] / scan_view.pixel_size_mm).astype(np.int64)
    sr = np.floor(xy[:, 1] / scan_view.pixel_size_mm).astype(np.int64)
    h, w = scan_view.shape
    inside = (sr >= 0) & (sr < h) & (sc >= 0) & (sc < w)
    return inside, np.clip(sr, 0, h - 1), np.clip(sc, 0, w - 1)


def _holes(cad_view, scan_view) -> tuple[int, int, float]:
    import cv2

    empty = (~cad_view.mask).astype(np.uint8)
    n, labels = cv2.connectedComponents(empty, connectivity=4)
    border = set(np.unique(np.concatenate([labels[0], labels[-1], labels[:, 0], labels[:, -1]])))
    holes = [k for k in range(1, n) if k not in border]
    opened, fraction = 0, 1.0
    kernel = np.ones((3, 3), np.uint8)
    for k in holes:
        region = labels == k
        rows, cols = np.nonzero(region)
        inside, sr, sc = _lookup(cad_view, scan_view, (rows, cols))
        scan_empty = ~inside | ~scan_view.mask[sr, sc]
        fraction = min(fraction, float(scan_empty.mean()))
        # The hole's inside, more than two pixels from its edge: the scan's outline is
        # only good to about a point spacing (here a pixel) either way.
        interior = cv2.erode(region.astype(np.uint8), kernel, iterations=2) > 0
        keep = interior[rows, cols]
        opened += int(scan_empty[keep].all())
    return len(holes), opened, fraction


def _grasp_match(
    cad: tuple[np.ndarray, np.ndarray], scan_grasps, *, angle_limit_deg: float
) -> tuple[float, float]:
    """Largest distance and approach angle from *scan_grasps* to their nearest CAD grasp.

    *cad* is ``(positions (n, 3), approaches (n, 3))``; for each scan grasp only CAD
    grasps whose approach is within *angle_limit_deg* of its own count.
    """
    positions, approaches = cad
    if not scan_grasps:
        return 0.0, 0.0
    if not len(positions):
        return float("inf"), float("inf")
    worst_p, worst_a = 0.0, 0.0
    for g in scan_grasps:
        angle = np.degrees(np.arccos(np.clip(approaches @ g.approach, -1.0, 1.0)))
        dist = np.linalg.norm(positions - g.position_mm, axis=1)
        dist = np.where(angle <= angle_limit_deg, dist, np.inf)
        k = int(np.argmin(dist))
        worst_p = max(worst_p, float(dist[k]))
        worst_a = max(worst_a, float(angle[k]) if np.isfinite(dist[k]) else float("inf"))
    return worst_p, worst_a
