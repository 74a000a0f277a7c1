"""Open3D's documented registration recipe, one instance at a time: the baseline that
tools/bench.py --locate sets beside ``o3dgrasp locate``.

The recipe is Open3D's "Global registration" tutorial (Open3D 0.20,
docs/jupyter/pipelines/global_registration.ipynb) at the bins' scale (mm):

* voxels of :data:`VOXEL_MM`; normals with ``KDTreeSearchParamHybrid(2 voxels, 30)``;
  FPFH features with ``KDTreeSearchParamHybrid(5 voxels, 100)``;
* ``registration_ransac_based_on_feature_matching`` with the mutual filter, a distance
  threshold of 1.5 voxels, point-to-point estimation, ``ransac_n = 3``, the edge-length
  (0.9) and distance (1.5 voxels) checkers and ``RANSACConvergenceCriteria(100000, 0.999)``;
* then ``registration_icp`` with ``TransformationEstimationPointToPlane`` on the scan at
  full resolution (the tutorial refines on the original clouds too).

A bin holds many instances, so the recipe runs one instance at a time (our wrapper, not
the tutorial's): for each part in turn (in the order given), register the part's model to
the scan points no earlier instance took; accept the pose by the rule of
:data:`MIN_FITNESS`; take the scan points within :data:`TAKEN_MM` of the posed part
away; go on until the part fails :data:`MAX_FAILURES` times in a row or the bin's time
budget is spent.  The bin is taken out first as ``o3dgrasp locate`` does with
``--bin`` (points within 1.5 mm of the box's floor or walls, or outside them).

World frame, mm, z up; the bin's inner box is ``[0, X] x [0, Y] x [0, Z]``.  Deterministic:
Open3D's generator is seeded (``o3d.utility.random.seed(0)``) before each bin, and the
model samples come from numpy's generator with a fixed seed.

tools/ is no package: tools/bench_locate.py imports this with tools/ on ``sys.path``.
"""

from __future__ import annotations

import time

import numpy as np

from o3dgrasp.testing import meshes

#: The recipe's voxel, mm (the tutorial's ``voxel_size``).
VOXEL_MM = 2.0
#: Points this near the bin's floor or walls (or beyond them) are the bin's, mm; as
#: ``o3dgrasp.locating.scene.FLOOR_MM``.
FLOOR_MM = 1.5
#: The ICP's correspondence distance, mm: a first pass at 1.5 voxels (the RANSAC's
#: threshold, so that its pose is in reach), then this.
ICP_MM = 1.0
#: A pose is accepted when at least this share of the part's samples that the sensor
#: would see on the posed part (its own surface only; other parts' cover ignored) has a
#: scan point within :data:`ICP_MM` after ICP (Open3D's ``fitness``).  Instances counted
#: for recall are at least 60 % visible; noise, the grazing rays the scan drops and the
#: sensor's cover take some of that.
MIN_FITNESS = 0.5
#: ... and at least this many of those samples matched (a part seen edge-on is no pose).
MIN_MATCHED = 200
#: A part is given up after this many rejected poses in a row.
MAX_FAILURES = 2
#: Scan points this near an accepted posed part are taken away, mm.
TAKEN_MM = 2.0
#: Model surface samples per mm² (before the voxels): every voxel of the surface gets some.
SAMPLES_PER_MM2 = 2.0
#: Spacing of the model points the ICP moves, mm.
ICP_SOURCE_MM = 1.0


def _o3d():
    from o3dgrasp._open3d import import_open3d

    return import_open3d()


def surface_samples(vertices, triangles, *, per_mm2: float = SAMPLES_PER_MM2, seed: int = 0):
    """Random points spread over a mesh by area, with their triangles' unit normals.

    Returns
    -------
    points : (K, 3) float64
    normals : (K, 3) float64
        The triangles' normals as wound (outward for a closed mesh).
    """
    rng = np.random.default_rng(seed)
    tri = np.asarray(vertices, np.float64)[np.asarray(triangles, np.int64)]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    double_area = np.linalg.norm(cross, axis=1)
    normal = cross / np.maximum(double_area, 1e-300)[:, None]
    count = rng.poisson(0.5 * double_area * per_mm2)
    which = np.repeat(np.arange(len(tri)), count)
    points = meshes.random_triangle_points(tri, which, rng)
    return points, normal[which]


def _cloud(points, normals=None):
    o3d = _o3d()
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.ascontiguousarray(points)))
    if normals is not None:
        cloud.normals = o3d.utility.Vector3dVector(np.ascontiguousarray(normals))
    return cloud


def _normals_and_fpfh(cloud):
    o3d = _o3d()
    hybrid = o3d.geometry.KDTreeSearchParamHybrid
    cloud.estimate_normals(hybrid(radius=2 * VOXEL_MM, max_nn=30))
    return o3d.pipelines.registration.compute_fpfh_feature(
        cloud, hybrid(radius=5 * VOXEL_MM, max_nn=100)
    )


class _Model:
    """A part as the recipe uses it: the full surface as voxels with FPFH features (the
    RANSAC's source), dense samples (visibility, ICP source, taking points away) and the
    mesh for the sensor's view of the posed part."""

    def __init__(self, vertices, triangles) -> None:
        o3d = _o3d()
        self.vertices = np.asarray(vertices, np.float64)
        self.triangles = np.asarray(triangles, np.int64)
        self.points, self.normals = surface_samples(self.vertices, self.triangles)
        # The samples' outward normals ride along into the voxels, so that the normals
        # estimated there point out of the part, as the scan's point at the sensor.
        self.down = _cloud(self.points, self.normals).voxel_down_sample(VOXEL_MM)
        self.feature = _normals_and_fpfh(self.down)
        self.scene = o3d.t.geometry.RaycastingScene()
        self.scene.add_triangles(self.vertices.astype(np.float32), self.triangles.astype(np.uint32))

    def seen(self, world_from_object, sensor_mm) -> np.ndarray:
        """Which samples the sensor sees on the part posed by *world_from_object*: facing
        it and the first hit of the ray towards them on the part itself."""
        o3d = _o3d()
        rotation, shift = world_from_object[:3, :3], world_from_object[:3, 3]
        eye = rotation.T @ (np.asarray(sensor_mm, np.float64) - shift)  # object frame
        offset = self.points - eye
        distance = np.linalg.norm(offset, axis=1)
        facing = np.einsum("ij,ij->i", self.normals, offset) < 0
        rays = np.concatenate([np.broadcast_to(eye, offset.shape), offset / distance[:, None]], 1)
        hit = self.scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
        return facing & (hit >= distance - 0.5 * ICP_MM)


def remove_bin(scan_mm: np.ndarray, size_mm) -> np.ndarray:
    """Which scan points may be a part's: at least :data:`FLOOR_MM` inside the box's floor
    and walls (no limit above: parts may stick out of the bin)."""
    size = np.asarray(size_mm, np.float64)
    inside_xy = np.all(
        (scan_mm[:, :2] >= FLOOR_MM) & (scan_mm[:, :2] <= size[:2] - FLOOR_MM), axis=1
    )
    return inside_xy & (scan_mm[:, 2] >= FLOOR_MM)


def recipe_locate(scan_mm, meshes, *, sensor_mm, size_mm, budget_s: float = 60.0) -> dict:
    """Locate every instance of *meshes* in the scan with the recipe (see the module).

    Parameters
    ----------
    scan_mm : (N, 3) float64
        The bin's scan, world frame.
    meshes : mapping name -> (vertices_mm, triangles)
        The parts, object frame; looked for in this order.
    sensor_mm : (3,) float
    size_mm : (3,) float
        The bin's inner box ``[0, X] x [0, Y] x [0, Z]``.
    budget_s : float
        No registration starts after this many seconds (the model and scene preparation
        included).

    Returns
    -------
    dict
        ``instances``: (name, (4, 4) world_from_object, ICP fitness) in the order found;
        ``tried``: (name, pose, fitness, matched samples) of every registration, accepted
        or not; ``rejected``: how many were not accepted; ``timings_s`` (``scene``, ``models``, ``ransac``,
        ``icp``, ``take``); ``out_of_time`` (True when the budget stopped it).
    """
    from scipy.spatial import cKDTree

    o3d = _o3d()
    reg = o3d.pipelines.registration
    o3d.utility.random.seed(0)
    start = time.perf_counter()
    timings = dict.fromkeys(("scene", "models", "ransac", "icp", "take"), 0.0)
    sensor = np.asarray(sensor_mm, np.float64)
    points = np.asarray(scan_mm, np.float64)
    points = points[remove_bin(points, size_mm)]
    full = _cloud(points)
    full.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * VOXEL_MM, max_nn=30))
    full.orient_normals_towards_camera_location(sensor)
    full_normals = np.asarray(full.normals)
    # The voxels inherit the oriented normals, and the estimate keeps to them.
    down = full.voxel_down_sample(VOXEL_MM)
    feature = _normals_and_fpfh(down)
    down_points, features = np.asarray(down.points), np.asarray(feature.data)
    timings["scene"] = time.perf_counter() - start
    t0 = time.perf_counter()
    models = {name: _Model(*mesh) for name, mesh in meshes.items()}
    timings["models"] = time.perf_counter() - t0
    # Which scan points (full and voxels) no instance has taken yet.
    free_full = np.ones(len(points), bool)
    free_down = np.ones(len(down_points), bool)
    checkers = [
        reg.CorrespondenceCheckerBasedOnEdgeLength(0.9),
        reg.CorrespondenceCheckerBasedOnDistance(1.5 * VOXEL_MM),
    ]
    criteria = reg.RANSACConvergenceCriteria(100000, 0.999)
    to_plane = reg.TransformationEstimationPointToPlane()
    found, tried, rejected, out_of_time = [], [], 0, False
    for name, model in models.items():
        failures = 0
        while failures < MAX_FAILURES and np.count_nonzero(free_down) >= 3:
            if time.perf_counter() - start > budget_s:
                out_of_time = True
                break
            t0 = time.perf_counter()
            keep = np.flatnonzero(free_down)
            target = down.select_by_index(keep)
            target_feature = reg.Feature()
            target_feature.data = features[:, keep]  # the scene's features, not recomputed
            coarse = reg.registration_ransac_based_on_feature_matching(
                model.down, target, model.feature, target_feature, True, 1.5 * VOXEL_MM,
                reg.TransformationEstimationPointToPoint(False), 3, checkers, criteria,
            )  # fmt: skip
            timings["ransac"] += time.perf_counter() - t0
            t0 = time.perf_counter()
            pose = np.asarray(coarse.transformation)
            seen = model.seen(pose, sensor)
            source = _cloud(model.points[seen]).voxel_down_sample(ICP_SOURCE_MM)
            scan = _cloud(points[free_full], full_normals[free_full])
            for threshold in (1.5 * VOXEL_MM, ICP_MM):
                fine = reg.registration_icp(source, scan, threshold, pose, to_plane)
                pose = np.asarray(fine.transformation)
            timings["icp"] += time.perf_counter() - t0
            matched = len(fine.correspondence_set)
            tried.append((name, pose.copy(), float(fine.fitness), matched))
            if fine.fitness < MIN_FITNESS or matched < MIN_MATCHED:
                failures += 1
                rejected += 1
                continue
            failures = 0
            t0 = time.perf_counter()
            posed = cKDTree(model.points @ pose[:3, :3].T + pose[:3, 3])
            for free, cloud_points in ((free_full, points), (free_down, down_points)):
                index = np.flatnonzero(free)
                near = posed.query(cloud_points[index], distance_upper_bound=TAKEN_MM)[0]
                free[index[near <= TAKEN_MM]] = False
            timings["take"] += time.perf_counter() - t0
            found.append((name, pose.copy(), float(fine.fitness)))
        if out_of_time:
            break
    return {
        "instances": found,
        "tried": tried,
        "rejected": rejected,
        "timings_s": timings,
        "out_of_time": out_of_time,
        "scene_points": len(points),
        "scene_voxels": len(down_points),
    }
