"""Synthetic sheet-metal bins for ``o3dgrasp locate``: layouts, pinhole scans, visible
fractions, scene files and the scoring, against answers known before the test runs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from o3dgrasp._open3d import import_open3d
from o3dgrasp.part import is_closed, load_part
from o3dgrasp.testing import locating_score as score
from o3dgrasp.testing import sheet_bins as sb
from o3dgrasp.testing.bins import DEMO_BIN, PlacedPart
from o3dgrasp.testing.shapes import box, notched_plate, washer

ROOT = Path(__file__).resolve().parents[1]
CX, CY = DEMO_BIN[0] / 2, DEMO_BIN[1] / 2  # under the default sensor


def _pose(x=0.0, y=0.0, z=0.0, yaw_deg=0.0) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("z", yaw_deg, degrees=True).as_matrix()
    pose[:3, 3] = x, y, z
    return pose


def _plate(ident: str, size_xyz, x, y, z=0.0, yaw_deg=0.0) -> PlacedPart:
    """A box with its bottom face at height *z*, centred over (x, y)."""
    v, t = box(size_xyz, center=(0.0, 0.0, size_xyz[2] / 2))
    return PlacedPart(ident, ident, v, t, _pose(x, y, z, yaw_deg))


def test_new_shapes_are_closed_and_as_symmetric_as_built():
    for build in sb.SHAPES.values():
        assert is_closed(build()[1])
    v, t = notched_plate()
    turn = _pose(160.0, 100.0, 0.0, 180.0)  # half a turn about the plate's middle
    assert score.pose_error_mm(v, t, turn, np.eye(4), samples=500) > 20.0
    v, t = washer()
    assert score.pose_error_mm(v, t, _pose(yaw_deg=37.0), np.eye(4), samples=500) < 0.05


def test_lone_plate_scan_lies_on_its_top_face():
    plate = _plate("plate", (120.0, 80.0, 2.0), 200.0, 150.0, yaw_deg=30.0)
    points = sb.pinhole_scan([plate], noise_mm=0.2, outlier_fraction=0.0, seed=1)
    assert points.dtype == np.float64 and points.shape[1] == 3
    local = (points - plate.world_from_object[:3, 3]) @ plate.world_from_object[:3, :3]
    on = (np.abs(local[:, 0]) < 59.0) & (np.abs(local[:, 1]) < 39.0) & (local[:, 2] > -5)
    assert 8000 < on.sum() < 11000  # 120 x 80 mm at about 1 point per mm²
    dz = points[on, 2] - 2.0
    assert np.abs(dz).max() < 1.2 and 0.17 < dz.std() < 0.23  # noise N(0, 0.2) along rays
    inner = np.all((points[:, :2] > 10.0) & (points[:, :2] < np.array(DEMO_BIN[:2]) - 10.0), 1)
    floor = inner & (np.abs(local[:, 0]) > 70.0)  # off the plate, off the bin's walls
    assert floor.sum() > 50_000 and np.abs(points[floor, 2]).max() < 1.2


def test_no_return_at_grazing_incidence():
    # A tall block next to the nadir: its walls meet the rays at about 87-88 degrees.
    block = _plate("block", (20.0, 100.0, 100.0), CX + 30.0, CY)

    def wall(p):  # on the block's sides (the bin's walls are seen: they are further out)
        near = (np.abs(p[:, 0] - CX - 30.0) < 15.0) & (np.abs(p[:, 1] - CY) < 55.0)
        return near & (p[:, 2] > 5.0) & (p[:, 2] < 95.0)

    scan = sb.pinhole_scan([block], noise_mm=0.0, outlier_fraction=0.0, spacing_mm=2.0)
    assert not wall(scan).any()
    top = (np.abs(scan[:, 0] - CX - 30.0) < 9.0) & (np.abs(scan[:, 1] - CY) < 49.0)
    assert top.sum() > 400 and np.abs(scan[top, 2] - 100.0).max() < 1e-3  # its top returns
    steep = sb.pinhole_scan(
        [block], noise_mm=0.0, outlier_fraction=0.0, spacing_mm=2.0, grazing_deg=89.9
    )
    assert wall(steep).sum() > 50


def test_visible_fractions_lone_half_and_fully_covered():
    parts = [
        _plate("half", (100.0, 100.0, 2.0), CX, CY),
        # Covers x > CX of "half": the cover's edge lies in the plane through the nadir.
        _plate("cover", (100.0, 120.0, 2.0), CX + 50.0, CY, z=2.2),
        _plate("hidden", (40.0, 40.0, 2.0), 100.0, 80.0),
        _plate("lid", (100.0, 100.0, 2.0), 100.0, 80.0, z=2.2),
    ]
    vis = sb.visible_fractions(parts, sensor_mm=(CX, CY, 1000.0))
    np.testing.assert_allclose(vis, [0.5, 1.0, 0.0, 1.0], atol=0.02)
    alone = sb.visible_fractions(parts[2:3])
    np.testing.assert_allclose(alone, [1.0])


def test_pose_error_of_true_shifted_and_symmetric_poses():
    v, t = box((100.0, 60.0, 2.0), center=(0.0, 0.0, 1.0))
    truth = _pose(200.0, 150.0, 10.0, 25.0)
    shifted = truth.copy()
    shifted[0, 3] += 1.5
    half_turn = truth @ _pose(yaw_deg=180.0)
    errors = score.pose_errors_mm(v, t, np.stack([truth, shifted, half_turn]), truth)
    # compute_distance works in float32: about 1e-4 of the part's size
    np.testing.assert_allclose(errors, [0.0, 1.5, 0.0], atol=0.01)
    assert score.pose_error_mm(v, t, shifted, truth) == pytest.approx(errors[1])


def test_match_instances_duplicates_wrong_parts_and_visibility():
    meshes = {
        "box": box((100.0, 60.0, 2.0), center=(0.0, 0.0, 1.0)),
        "disc": washer(),
    }
    t1, t2 = _pose(100.0, 100.0), _pose(300.0, 200.0, yaw_deg=40.0)
    t3, t4 = _pose(100.0, 250.0), _pose(350.0, 80.0)
    truth = [("box", t1, 1.0), ("box", t2, 0.9), ("disc", t3, 0.3), ("disc", t4, 0.2)]
    near_t3 = t3.copy()
    near_t3[1, 3] += 0.5
    reported = [
        ("box", t1),  # right
        ("box", t1 @ _pose(x=0.3)),  # a duplicate of the first
        ("disc", t2),  # the wrong part where the second box lies
        ("disc", near_t3),  # right, 0.5 mm off, but its instance is 30 % visible
    ]
    s = score.match_instances(reported, truth, meshes, samples=400)
    assert [i.found for i in s.instances] == [True, False, True, False]
    assert [i.counted for i in s.instances] == [True, True, False, False]
    assert s.instances[0].report == 0 and s.instances[2].report == 3
    assert s.recall == pytest.approx(0.5)  # 1 of the 2 counted (>= 60 % visible) found
    assert s.precision == pytest.approx(0.5)  # the duplicate and the wrong part are false
    assert s.median_error_mm == pytest.approx(0.25, abs=0.01)
    assert s.report_errors_mm[1] > 2.0 and s.report_errors_mm[2] > 2.0
    assert "not counted" in s.table()
    empty = score.match_instances([], truth, meshes)
    assert empty.recall == 0.0 and np.isnan(empty.precision)


def _surface_points(part: PlacedPart, per_mm2: float = 0.5) -> np.ndarray:
    """Reference sampling: vertices, points along every edge and over every face."""
    v = part.world_vertices
    tri = v[part.triangles]
    rng = np.random.default_rng(0)
    s = np.linspace(0.0, 1.0, 40)[:, None, None, None]
    edges = (tri + s * (np.roll(tri, -1, axis=1) - tri)).reshape(-1, 3)
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    which = rng.choice(len(tri), size=int(area.sum() * per_mm2), p=area / area.sum())
    a, b = np.sort(rng.random((2, len(which))), axis=0)
    t = tri[which]
    faces = t[:, 0] * (1 - b)[:, None] + t[:, 1] * (b - a)[:, None] + t[:, 2] * a[:, None]
    return np.concatenate([v, edges, faces])


def test_layout_parts_do_not_interpenetrate_and_stay_in_the_bin():
    o3d = import_open3d()
    parts = sb.sheet_layout(7, seed=2)
    assert sum(p.world_vertices[:, 2].min() > 1.0 for p in parts) >= 2  # some lie on others
    samples = [_surface_points(p) for p in parts]
    for k, p in enumerate(parts):
        v = p.world_vertices
        assert v[:, :2].min() > 0 and (v[:, :2].max(axis=0) < DEMO_BIN[:2]).all()
        assert v[:, 2].min() > 0
        scene = o3d.t.geometry.RaycastingScene()
        scene.add_triangles(v.astype(np.float32), p.triangles.astype(np.uint32))
        lo, hi = v.min(axis=0), v.max(axis=0)
        others = np.concatenate([q for j, q in enumerate(samples) if j != k])
        near = others[np.all((others >= lo - 1) & (others <= hi + 1), axis=1)]
        query = o3d.core.Tensor(near.astype(np.float32))
        inside = scene.compute_occupancy(query, nsamples=3).numpy()  # 3 rays: majority vote
        assert not inside.any(), f"{p.id}: {int(inside.sum())} points of other parts inside"


def test_layouts_and_scans_are_deterministic_per_seed():
    a, b = sb.sheet_layout(4, seed=5), sb.sheet_layout(4, seed=5)
    assert [p.id for p in a] == [p.id for p in b]
    for p, q in zip(a, b, strict=True):
        np.testing.assert_array_equal(p.world_from_object, q.world_from_object)
    c = sb.sheet_layout(4, seed=6)
    assert any(
        p.id != q.id or not np.array_equal(p.world_from_object, q.world_from_object)
        for p, q in zip(a, c, strict=True)
    )
    one, two = (sb.pinhole_scan(a, spacing_mm=3.0, seed=1) for _ in range(2))
    np.testing.assert_array_equal(one, two)
    other = sb.pinhole_scan(a, spacing_mm=3.0, seed=2)
    assert not np.array_equal(np.sort(one, axis=0), np.sort(other, axis=0))


def test_write_locate_scene_is_byte_identical_and_scores_itself_perfectly(tmp_path):
    parts = sb.sheet_layout(3, seed=2, names=["washer", "l_bracket", "z_bracket"])
    scan = sb.pinhole_scan(parts, spacing_mm=3.0)
    sensor = sb.default_sensor()
    first = sb.write_locate_scene(tmp_path / "a", parts, scan, sensor_mm=sensor)
    second = sb.write_locate_scene(tmp_path / "b", parts, scan, sensor_mm=sensor)
    assert sorted(first) == sorted(second)
    for key in first:
        assert first[key].read_bytes() == second[key].read_bytes(), key
    assert np.load(first["scan"]).dtype == np.float32
    assert {p.name for p in parts} == {"washer", "l_bracket", "z_bracket"}
    sample = ROOT / "samples" / "parts" / "l_bracket.stl"
    assert first["l_bracket"].read_bytes() == sample.read_bytes()  # a sample part: copied
    data = json.loads(first["truth"].read_text())
    assert data["bin"] == [0.0, 0.0, 0.0, *DEMO_BIN] and data["sensor_mm"] == sensor.tolist()
    assert [i["id"] for i in data["instances"]] == [p.id for p in parts]
    truth, meshes, header = score.load_truth(first["truth"])
    assert header["units"] == "mm"
    for (name, pose, visible), p in zip(truth, parts, strict=True):
        assert name == f"{p.name}.stl"
        np.testing.assert_allclose(pose, p.world_from_object, atol=1e-6)
        assert 0.0 <= visible <= 1.0
        assert len(load_part(first["truth"].parent / name).triangles) == len(p.triangles)
    s = score.match_instances([(n, pose) for n, pose, _ in truth], truth, meshes, samples=300)
    assert s.precision == 1.0 and all(i.found for i in s.instances)
    assert s.median_error_mm < 0.01
