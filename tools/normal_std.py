"""SuctionNet-1Billion's Normal-STD baseline, ported for ``tools/bench.py --model-free``.

suctionnet-baseline's ``normal_std`` scores a pixel by how little the surface normals
around it vary, and suctions there along the normal.  Here, on the same scans:

1. the sensor's pixel grid: the scan binned into the range image ``pick`` uses
   (:class:`o3dgrasp.picking.sensor.RangeImage`), one point per pixel, kept inside the
   bin's box and more than :data:`FLOOR_MM` above its floor;
2. Open3D normals of those points (k nearest neighbours, k = 224), turned towards the
   sensor;
3. per pixel, the standard deviation of each normal component over a window of 25
   pixels, or of the gripper's outline if that is larger, averaged over the components;
   the score ``1 - std / max(std)``, 0 off the kept pixels;
4. a 15 x 15 box filter of the score, the best pixel of each 10 x 10 cell, best first,
   non-maximum suppression at 20 mm, the top 10;
5. each a grasp with its TCP at the pixel's point and its approach minus the normal (the
   gripper's x along the world's x made perpendicular).

It knows no weight and no peel.
"""

from __future__ import annotations

import math

import numpy as np

KNN = 224
WINDOW_PX = 25
BOX_PX = 15
CELL_PX = 10
NMS_MM = 20.0
TOP = 10
FLOOR_MM = 1.5


def normal_std_grasps(scan_mm: np.ndarray, gripper, *, sensor_mm, box) -> np.ndarray:
    """The baseline's grasps ``(<= 10, 4, 4)`` (world frame, mm), best first."""
    import cv2
    import open3d as o3d

    from o3dgrasp.picking.sensor import RangeImage, SensorView
    from o3dgrasp.testing.modelfree_score import spaced

    view = SensorView.make(scan_mm, up=(0.0, 0.0, 1.0), sensor_mm=sensor_mm)
    image = RangeImage.build(scan_mm, view)
    h, w = image.shape
    points, rc = image.pixel_centres()
    lo, hi = (np.asarray(b, np.float64) for b in box)
    keep = np.all((points[:, :2] >= lo[:2]) & (points[:, :2] <= hi[:2]), axis=1) & (
        points[:, 2] > lo[2] + FLOOR_MM)  # fmt: skip
    points, rc = points[keep], rc[keep]
    if len(points) < KNN:
        return np.zeros((0, 4, 4))
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(KNN), fast_normal_computation=False)
    normals = np.asarray(cloud.normals)
    towards = np.asarray(sensor_mm, np.float64) - points
    normals *= np.where(np.einsum("ij,ij->i", normals, towards) < 0, -1.0, 1.0)[:, None]
    normal_map = np.zeros((h, w, 3), np.float32)
    normal_map[rc[:, 0], rc[:, 1]] = normals
    valid = np.zeros((h, w), bool)
    valid[rc[:, 0], rc[:, 1]] = True
    reach = max(float(np.hypot(p.x_mm, p.y_mm)) + max(p.diameter_mm, p.width_mm, p.height_mm) / 2
                for p in gripper.pads)  # fmt: skip
    window = max(WINDOW_PX, 2 * math.ceil(reach / image.pixel_mm) + 1)
    mean = cv2.boxFilter(normal_map, -1, (window, window), borderType=cv2.BORDER_REFLECT)
    square = cv2.boxFilter(normal_map * normal_map, -1, (window, window), borderType=cv2.BORDER_REFLECT)
    std = np.sqrt(np.abs(square - mean * mean)).mean(axis=2)
    score = 1.0 - std / max(float(std.max()), 1e-12)
    score[~valid] = 0.0
    score = cv2.boxFilter(score.astype(np.float32), -1, (BOX_PX, BOX_PX), borderType=cv2.BORDER_CONSTANT)
    # The best pixel of each cell, best first.
    ch, cw = h // CELL_PX, w // CELL_PX
    cells = score[: ch * CELL_PX, : cw * CELL_PX].reshape(ch, CELL_PX, cw, CELL_PX).transpose(0, 2, 1, 3)
    flat = cells.reshape(ch, cw, -1)
    best = flat.argmax(axis=2)
    r = (np.arange(ch)[:, None] * CELL_PX + best // CELL_PX).ravel()
    c = (np.arange(cw)[None, :] * CELL_PX + best % CELL_PX).ravel()
    value = score[r, c]
    order = np.argsort(-value, kind="stable")
    r, c, value = r[order], c[order], value[order]
    ok = valid[r, c] & (value > 0)
    r, c = r[ok], c[ok]
    index = np.full((h, w), -1, np.int64)
    index[rc[:, 0], rc[:, 1]] = np.arange(len(rc))
    at = index[r, c]
    tcp, normal = points[at], normals[at]
    chosen = spaced(tcp, TOP, NMS_MM)  # non-maximum suppression, greedy in score order
    tcp, normal = tcp[chosen], normal[chosen]
    z = -normal
    x = np.array([1.0, 0.0, 0.0]) - z[:, :1] * z
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    out = np.tile(np.eye(4), (len(tcp), 1, 1))
    out[:, :3, :3] = np.stack([x, np.cross(z, x), z], axis=2)
    out[:, :3, 3] = tcp
    return out
