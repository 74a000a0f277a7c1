"""The point-cloud source: readers, bad scans, the height-field mesh, one-sided views."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from o3dgrasp import InvalidInputError, Settings, SourceError, generate_grasps, load_part
from o3dgrasp.part import make_part
from o3dgrasp.projection import project_part, view_frame
from o3dgrasp.sources.pointcloud import _levels as lv
from o3dgrasp.sources.pointcloud import point_spacing_mm, points_to_geometry, read_points
from o3dgrasp.testing import shapes
from o3dgrasp.testing.scans import synthetic_scan, write_cloud

from .conftest import circle_gripper

SMALL = str(Path(__file__).resolve().parents[1] / "samples/grippers/pad_small.toml")
PLATE = shapes.plate_with_holes((60.0, 40.0), holes=((20.0, 20.0, 12.0),))


@pytest.fixture(scope="module")
def plate_scan():
    """A 60 x 40 x 2 plate with one 12 mm hole, scanned from +z (about 2 400 points)."""
    return synthetic_scan(*PLATE, seed=7)


@pytest.mark.parametrize("suffix", [".ply", ".pcd", ".xyz", ".xyzn", ".pts", ".npy", ".XYZ"])
def test_formats_round_trip(tmp_path, suffix):
    points = np.random.default_rng(1).uniform(-50, 50, size=(200, 3)).round(4)
    path = tmp_path / f"scan{suffix}"
    if suffix == ".pts":
        body = "\n".join(f"{x} {y} {z} 0 10 20 30" for x, y, z in points)
        path.write_text(f"{len(points)}\n{body}\n")
    elif suffix == ".xyzn":
        path.write_text("\n".join(f"{x} {y} {z} 0 0 1" for x, y, z in points) + "\n")
    elif suffix == ".XYZ":
        path.write_text("# x y z\n" + "\n".join(f"{x},{y},{z}" for x, y, z in points) + "\n")
    else:
        write_cloud(path, points)
    read, normals = read_points(path)
    np.testing.assert_allclose(read, points, atol=1e-4)  # PCD stores float32
    assert (normals is not None) == (suffix == ".xyzn")


def _write(path, content):
    path.write_bytes(content if isinstance(content, bytes) else content.encode())
    return path


def _truncated(tmp_path, suffix):
    path = write_cloud(tmp_path / f"full{suffix}", np.random.default_rng(2).normal(size=(500, 3)))
    data = Path(path).read_bytes()
    return data[: len(data) // 2]


@pytest.mark.parametrize(
    ("name", "content", "error", "words"),
    [
        ("empty.xyz", b"", SourceError, "the file is empty"),
        ("garbage.xyz", "1 2 3\n4 5 6\nfoo bar baz\n", SourceError, "line 3: expected 3 numbers"),
        ("short.xyz", "1 2 3\n4 5\n", SourceError, "line 2: expected 3 numbers"),
        ("nocount.pts", "1 2 3\n4 5 6\n", SourceError, "line 1: a PTS file must start with"),
        ("count.pts", "5\n1 2 3\n4 5 6\n", SourceError, "count line says 5 points, the file has 2"),
        ("nan.xyz", "nan 1 2\n" * 3, InvalidInputError, "all 3 points have NaN coordinates"),
        ("inf.npy", None, InvalidInputError, "NaN or infinite coordinates (first at index 4)"),
        ("flat.npy", None, SourceError, "expected an N x 3 array of points, got shape (10,)"),
        ("few.xyz", "1 2 3\n4 5 6\n7 8 9\n", InvalidInputError, "3 points are too few"),
        ("junk.pcd", "not a pcd", SourceError, "no PCD header"),
        ("cut.pcd", "truncate", SourceError, "truncated PCD file"),
        ("cut.ply", "truncate", SourceError, "cannot read the point cloud (truncated or corrupt"),
        (
            "empty.ply",
            (
                "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\n"
                "property float y\nproperty float z\nend_header\n"
            ),
            SourceError,
            "empty (0 points)",
        ),
    ],
)
def test_bad_scans_raise_one_line_errors_and_print_nothing(
    tmp_path, capfd, name, content, error, words
):
    path = tmp_path / name
    if name == "inf.npy":
        pts = np.zeros((40, 3))
        pts[4, 1] = np.inf
        np.save(path, pts)
    elif name == "flat.npy":
        np.save(path, np.zeros(10))
    elif content == "truncate":
        _write(path, _truncated(tmp_path, path.suffix))
    else:
        _write(path, content)
    with pytest.raises(error) as info:
        load_part(path)
    message = str(info.value)
    assert str(path) in message and words in message, message
    assert "\n" not in message
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def test_a_sparse_scan_says_so_and_suggests_a_pixel_size(plate_scan):
    points, _ = plate_scan  # about 1 point per mm^2: spacing 1 mm
    with pytest.raises(
        InvalidInputError, match=r"far coarser than a pixel; use a pixel size of 1\.\d mm"
    ):
        points_to_geometry(points, path="scan.ply", pixel_size_mm=0.25)
    sparse = points[::16]
    with pytest.raises(
        InvalidInputError, match=r"too few for the 1 mm pixel size.*--pixel-size [45]"
    ):
        points_to_geometry(sparse, path="scan.ply", pixel_size_mm=1.0)


def test_the_sensor_must_face_the_scan(plate_scan):
    points, _ = plate_scan
    with pytest.raises(InvalidInputError, match=r"faces 90 deg away from the sensor direction"):
        points_to_geometry(points, towards_sensor=(1.0, 0.0, 0.0))


def test_point_spacing_of_a_regular_grid():
    g = np.arange(0.0, 40.0, 0.5)
    x, y = np.meshgrid(g, g)
    grid = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    # Eight neighbours of a square grid fill a disc of 8 x the area per point: spacing ~ 0.5.
    assert point_spacing_mm(grid) == pytest.approx(0.5, rel=0.15)


def test_scan_of_a_plate_keeps_the_hole_and_the_outline(plate_scan):
    points, _ = plate_scan
    part = make_scan_part(points)
    top = next(v for v in project_part(part) if v.kept)
    assert [v.name for v in project_part(part) if v.kept] == ["+z"]
    # Compare with the true outline at every pixel centre, in object coordinates.
    rows, cols = np.mgrid[0 : top.shape[0], 0 : top.shape[1]]
    px = top.pixel_size_mm
    local = np.stack([(cols + 0.5) * px, (rows + 0.5) * px, np.zeros(rows.shape)], -1)
    xy = (local @ top.object_from_pixel[:3, :3].T + top.object_from_pixel[:3, 3])[..., :2]
    inside = (xy[..., 0] > 0) & (xy[..., 0] < 60) & (xy[..., 1] > 0) & (xy[..., 1] < 40)
    in_hole = np.hypot(xy[..., 0] - 20, xy[..., 1] - 20) < 6
    truth = inside & ~in_hole
    wrong = top.mask != truth
    # Only pixels within about a point spacing of an edge may disagree.
    edge = (
        (np.abs(xy[..., 0]) < 1.5)
        | (np.abs(xy[..., 0] - 60) < 1.5)
        | (np.abs(xy[..., 1]) < 1.5)
        | (np.abs(xy[..., 1] - 40) < 1.5)
        | (np.abs(np.hypot(xy[..., 0] - 20, xy[..., 1] - 20) - 6) < 1.5)
    )
    assert not (wrong & ~edge).any()
    assert wrong.sum() < 0.25 * edge.sum()
    assert not top.mask[in_hole & (np.hypot(xy[..., 0] - 20, xy[..., 1] - 20) < 4.5)].any()
    heights = top.pixel_to_object(*np.nonzero(top.mask))[:, 2]
    assert np.abs(heights - 2.0).max() < 0.2 and np.sqrt(np.mean((heights - 2) ** 2)) < 0.06
    normals = top.normals[top.mask]
    assert np.degrees(np.arccos(normals[:, 2].min())) < 3.0


def make_scan_part(points, **kwargs):
    g = points_to_geometry(points, **kwargs)
    return make_part(g.vertices, g.triangles, seen_from=g.seen_from)


def test_a_scan_from_below_is_seen_from_below():
    points, _ = synthetic_scan(*PLATE, towards_sensor=(0, 0, -1), seed=2)
    part = make_scan_part(points, towards_sensor=(0.0, 0.0, -1.0))
    np.testing.assert_allclose(part.seen_from, [0, 0, -1], atol=0.01)
    frame = view_frame(part)
    assert frame[:3, 2] @ part.seen_from > 0.99, "the sensor's side is the top view (+z)"
    views = project_part(part)
    assert [v.name for v in views if v.kept] == ["+z"]
    assert "not seen by the one-sided scan" in next(v for v in views if v.name == "-z").reason
    grasp = generate_grasps(
        part, circle_gripper(10.0), Settings(max_grasps=3, mass_kg=0.1)
    ).selected.grasps[0]
    assert grasp.approach[2] > 0.99 and abs(grasp.position_mm[2]) < 0.2


def test_steps_stay_sharp_and_get_walls():
    """A sheet with a rib: the rib's top and the sheet stay flat up to its walls."""
    v, t = shapes.ribbed_plate(size_xy=(60.0, 40.0), rib_positions_mm=(30.0,))
    points, _ = synthetic_scan(v, t, seed=4, noise_mm=0.1, outlier_fraction=0.0)
    part = make_scan_part(points)
    top = next(v for v in project_part(part) if v.kept)
    p = top.pixel_to_object(*np.nonzero(top.mask))
    # Inside the rib's top and beside it, every pixel is at its level; in the pixel
    # columns along the walls a cell without points of its own may take either level.
    on_rib = np.abs(p[:, 0] - 30) < 1.2
    off_rib = np.abs(p[:, 0] - 30) > 3.2
    assert np.abs(p[on_rib, 2] - 8.0).max() < 0.15
    assert np.abs(p[off_rib, 2] - 2.0).max() < 0.15
    rib_edge = (np.abs(p[:, 0] - 30) > 1.2) & (np.abs(p[:, 0] - 30) < 2.0)
    assert np.mean(np.abs(p[rib_edge, 2] - 8.0) < 0.15) > 0.8
    tri = part.vertices_mm[part.triangles]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    walls = np.abs(n[:, 2]) < 0.1 * np.linalg.norm(n, axis=1)
    area = 0.5 * np.linalg.norm(n[walls], axis=1).sum()
    assert area == pytest.approx(2 * 6.0 * 40.0, rel=0.1), "two 6 mm walls along the rib"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_step_through_cell_centres_is_placed_as_the_cad_raster_places_it(seed):
    # The rib's edges lie 28.5 and 32.5 mm from the part's edge: on pixel centres at 1 mm.
    # The CAD raster gives such a pixel to the rib (two of its quarter points are on it);
    # the scan's cells, about one point each, must do the same from the points around,
    # where the cell's own points alone would be a coin toss.
    v, t = shapes.ribbed_plate(size_xy=(60.0, 40.0), rib_positions_mm=(30.5,))
    cad = next(x for x in project_part(make_part(v, t), view_axes="world") if x.name == "+z")
    points, _ = synthetic_scan(v, t, seed=seed)
    scan = next(x for x in project_part(make_scan_part(points)) if x.kept)

    def on_rib(view, x_mm):
        """Row (y, mm) -> whether the pixel at x_mm shows the rib, away from the rib's ends."""
        p = view.pixel_to_object(*np.nonzero(view.mask))
        at = (np.abs(p[:, 0] - x_mm) < 0.4) & (np.abs(p[:, 1] - 20.0) < 17.0)
        return dict(zip(np.round(p[at, 1] - 0.5).astype(int), p[at, 2] > 5.0, strict=True))

    for x_mm in (28.5, 32.5):
        assert all(on_rib(cad, x_mm).values())
        got = on_rib(scan, x_mm)
        assert np.mean(list(got.values())) > 0.85, (x_mm, np.mean(list(got.values())))


def test_place_steps_matches_a_loop(monkeypatch):
    """The vectorised step placement against one cell at a time, on a scan's own cells."""
    seen = {}
    place = lv._place_steps

    def spy(*args):
        seen["args"], seen["out"] = args, place(*args)
        return seen["out"]

    monkeypatch.setattr(lv, "_place_steps", spy)
    v, t = shapes.ribbed_plate(
        size_xy=(40.0, 30.0), rib_width_mm=3.5, rib_positions_mm=(10.3, 27.75)
    )
    points, _ = synthetic_scan(v, t, seed=5)
    points_to_geometry(points)
    levels, points, grid = seen["args"]
    median, labels, step = levels.median, levels.labels, levels.step
    a, b, z = points.a, points.b, points.z
    expected = median.copy()
    s = grid.cell_mm
    xy = np.stack([a, b], axis=1)
    quarters = np.array([(-1, -1), (1, -1), (-1, 1), (1, 1)]) * 0.25 * s
    for r, c in zip(*np.nonzero(labels >= 0), strict=True):
        around = []
        for dr, dc in [(-1, 0), (1, 0), (0, -1), (0, 1)]:
            rr, cc = r + dr, c + dc
            inside = 0 <= rr < labels.shape[0] and 0 <= cc < labels.shape[1]
            if inside and labels[rr, cc] >= 0 and labels[rr, cc] != labels[r, c]:
                around.append((labels[rr, cc], median[rr, cc]))
        if len({lab for lab, _ in around}) != 1:
            continue
        own, near = median[r, c], around[0][1]
        centre = np.array([grid.a0 + (r + 0.5) * s, grid.b0 + (c + 0.5) * s])
        k = np.argsort(np.linalg.norm(xy - centre, axis=1))[: lv._STEP_NEIGHBOURS]
        hi, lo = max(own, near), min(own, near)
        up, low = np.abs(z[k] - hi) < step / 2, np.abs(z[k] - lo) < step / 2
        if up.sum() < 3 or low.sum() < 3:
            continue
        best = None  # (gap, normal, edge) of the first widest direction, in 2 degree steps
        for degrees in np.arange(0.0, 360.0, lv._STEP_ANGLE_DEG):
            normal = np.array([np.cos(np.radians(degrees)), np.sin(np.radians(degrees))])
            proj = xy[k] @ normal
            gap = proj[up].min() - proj[low].max()
            if best is None or gap > best[0]:
                best = (gap, normal, (proj[up].min() + proj[low].max()) / 2)
        gap, normal, edge = best
        if gap <= 0:
            continue
        upper = ((centre + quarters) @ normal >= edge).sum() >= 2
        if upper != (own >= near):
            expected[r, c] = near
    np.testing.assert_array_equal(seen["out"].median, expected)
    assert not np.array_equal(expected, median), "no cell was moved: the test saw no step"


def test_restoring_surface_points_matches_a_loop():
    """Points the outlier filter took come back as a loop over them says, round by round."""
    from o3dgrasp._open3d import import_open3d
    from o3dgrasp.sources import pointcloud as pc

    v, t = shapes.ribbed_plate(size_xy=(40.0, 30.0), rib_positions_mm=(20.0,))
    points, _ = synthetic_scan(v, t, seed=6)  # 1 % outliers in the box around the part
    o3d = import_open3d()
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    kept = np.asarray(cloud.remove_statistical_outlier(20, 2.0)[1], dtype=np.int64)
    axis = np.array([0.0, 0.0, 1.0])
    fast = pc._restore_surface_points(points, kept, axis)

    h = points[:, 2]
    sample = kept[:: max(1, len(kept) // 4096)]
    gaps = []
    for i in sample:
        d = np.linalg.norm(points - points[i], axis=1)
        d[i] = np.inf
        gaps.append(abs(h[i] - h[np.argmin(d)]))
    tolerance = pc._RESTORE_NOISE * np.median(gaps)
    is_kept = np.zeros(len(points), bool)
    is_kept[kept] = True
    for _ in range(pc._RESTORE_ROUNDS):
        back = []
        for i in np.flatnonzero(~is_kept):
            order = np.argsort(np.linalg.norm(points - points[i], axis=1), kind="stable")
            candidates = order[: pc._RESTORE_CANDIDATES]
            nearest_kept = candidates[is_kept[candidates]][: pc._RESTORE_NEIGHBOURS]
            if np.sum(np.abs(h[nearest_kept] - h[i]) <= tolerance) >= 2:
                back.append(i)
        if not back:
            break
        is_kept[back] = True
    np.testing.assert_array_equal(fast, np.flatnonzero(is_kept))
    assert len(fast) > len(kept), "nothing came back: the test saw no corner"
    floating = np.abs(h - np.where(np.abs(points[:, 0] - 20) < 2, 8.0, 2.0)) > 1.5
    assert not np.isin(np.flatnonzero(floating), fast[~np.isin(fast, kept)]).any()


def test_cell_medians_match_a_loop(rng):
    lin = rng.integers(0, 30, size=400)
    z = rng.normal(size=400)
    count = np.bincount(lin, minlength=36).reshape(6, 6)
    fast = lv._cell_medians(lin, z, count).reshape(-1)
    for cell in range(36):
        values = np.sort(z[lin == cell])
        expected = values[(len(values) - 1) // 2] if len(values) else np.nan
        np.testing.assert_equal(fast[cell], expected)


def test_plane_fit_matches_least_squares_per_cell(rng):
    count = rng.integers(0, 4, size=(9, 11)).astype(np.int64)
    z = rng.normal(size=count.shape) + 0.3 * np.arange(11)[None, :]
    total = count * z
    labels = np.where(rng.random(count.shape) < 0.8, 0, 1)
    labels[4, 5] = -1
    size, ridge = 5, 0.7
    height, slope_r, slope_c = lv._plane_fit(count, total, labels, size=size, ridge=ridge)
    for r in range(9):
        for c in range(11):
            if labels[r, c] < 0:
                assert np.isnan(height[r, c])
                continue
            rows, cols = np.mgrid[0:9, 0:11]
            near = (np.abs(rows - r) <= 2) & (np.abs(cols - c) <= 2) & (labels == labels[r, c])
            w = count[near].astype(float)
            if w.sum() == 0:
                continue
            a = np.stack([np.ones(near.sum()), rows[near] - r, cols[near] - c], 1)
            lhs = a.T @ (w[:, None] * a) + np.diag([0.0, ridge, ridge])
            rhs = a.T @ (w * z[near])
            expected = np.linalg.solve(lhs, rhs)
            np.testing.assert_allclose(
                [height[r, c], slope_r[r, c], slope_c[r, c]], expected, rtol=1e-7, atol=1e-9
            )


def test_the_same_scan_gives_byte_identical_grasps(plate_scan, tmp_path):
    from o3dgrasp.cli import main

    path = write_cloud(tmp_path / "scan.ply", plate_scan[0])
    gripper = str(Path(__file__).resolve().parents[1] / "samples/grippers/pad_small.toml")
    outs = [tmp_path / "a.json", tmp_path / "b.json"]
    for out in outs:
        assert main(["-q", "grasp", path, "-g", gripper, "--mass", "0.1", "--out", str(out)]) == 0
    assert outs[0].read_bytes() == outs[1].read_bytes()


@pytest.mark.parametrize(
    ("make", "words"),
    [
        # coordinates near 1e38 (a flipped float), then a span no grid can hold
        (lambda rng: rng.uniform(0, 100, (3000, 3)) * 1e36, "the points span"),
        # every point on one line: no surface
        (
            lambda rng: np.stack([rng.uniform(0, 100, 3000), np.zeros(3000), np.zeros(3000)], 1),
            "",
        ),
    ],
)
def test_degenerate_clouds_are_one_line_errors(tmp_path, capsys, make, words):
    from o3dgrasp.cli import main

    path = tmp_path / "bad.npy"
    np.save(path, make(np.random.default_rng(3)))
    code = main(["-q", "grasp", str(path), "-g", SMALL, "--mass", "1"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith("o3dgrasp: error: ") and err.count("\n") == 1, err
    assert "bad.npy" in err and words in err
