"""Lab tooling: grid points, measurement files, bilinear sampling and Table-1 statistics."""

from __future__ import annotations

import numpy as np
import pytest

from o3dgrasp import Settings, generate_grasps, lab
from o3dgrasp.errors import InvalidInputError, SourceError
from o3dgrasp.part import make_part
from o3dgrasp.projection import project_part
from o3dgrasp.testing import shapes

from .conftest import circle_gripper

HOLES = ((35.0, 30.0, 22.0), (85.0, 52.0, 16.0))
SIZE = (120.0, 80.0)


@pytest.fixture(scope="module")
def plate():
    return make_part(*shapes.plate_with_holes(SIZE, holes=HOLES), path="plate.stl")


@pytest.fixture(scope="module")
def plate_result(plate):
    return generate_grasps(plate, circle_gripper(20.0), Settings())


def _top(part, pixel_size_mm=1.0):
    return next(v for v in project_part(part, pixel_size_mm=pixel_size_mm) if v.name == "+z")


def _on_material(xy, margin=0.0):
    """Analytic: points on the plate (outside the holes) by at least *margin* mm."""
    x, y = xy[:, 0], xy[:, 1]
    on = (x >= margin) & (x <= SIZE[0] - margin) & (y >= margin) & (y <= SIZE[1] - margin)
    for hx, hy, d in HOLES:
        on &= np.hypot(x - hx, y - hy) >= d / 2 + margin
    return on


def _true_overlap(xy, radius, step=0.2):
    """Analytic share of a disc of *radius* on the plate, by fine sampling (no pixel grid)."""
    g = np.arange(-radius + step / 2, radius, step)
    dx, dy = np.meshgrid(g, g)
    inside = dx * dx + dy * dy < radius * radius
    dx, dy = dx[inside], dy[inside]
    out = []
    for x, y in xy:
        pts = np.stack([x + dx, y + dy], axis=1)
        out.append(_on_material(pts).mean())
    return np.array(out)


# --------------------------------------------------------------------------------------------
# grid
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("pixel", "spacing"), [(1.0, 10.0), (0.5, 7.3)])
def test_grid_points_lie_on_material_and_are_exactly_spacing_apart(plate, pixel, spacing):
    view = _top(plate, pixel)
    grid = lab.grid_points(
        view, spacing_mm=spacing, extent_mm=lab.part_extent_mm(view, plate.vertices_mm)
    )
    xy = grid.points_mm[:, :2]
    assert len(grid) > 40
    # On material: the containing pixel is on the mask, and analytically within a pixel.
    cols = np.floor(grid.pixel_xy_mm[:, 0] / pixel).astype(int)
    rows = np.floor(grid.pixel_xy_mm[:, 1] / pixel).astype(int)
    assert view.mask[rows, cols].all()
    assert _on_material(xy, margin=-pixel).all()
    # Every lattice point clearly on material is in the grid (none dropped wrongly).
    i, j = grid.index.T
    start = grid.pixel_xy_mm[0] - grid.index[0] * spacing
    full_i, full_j = np.meshgrid(np.arange(i.max() + 2), np.arange(j.max() + 2))
    lattice_px = start + np.stack([full_i.ravel(), full_j.ravel()], axis=1) * spacing
    r, t = view.object_from_pixel[:3, :3], view.object_from_pixel[:3, 3]
    lattice = (lattice_px @ r[:2, :2].T) + t[:2]  # the image plane is the plate's xy plane
    clearly_on = lattice[_on_material(lattice, margin=pixel)]
    found = {tuple(np.round(p, 6)) for p in xy}
    assert len(clearly_on) > 0.8 * len(grid)
    assert all(tuple(np.round(p, 6)) in found for p in clearly_on)
    # Exactly spacing apart: every grid neighbour, and no pair closer.
    by_index = {(a, b): k for k, (a, b) in enumerate(grid.index)}
    steps = []
    for (a, b), k in by_index.items():
        for n in ((a + 1, b), (a, b + 1)):
            if n in by_index:
                steps.append(np.linalg.norm(grid.points_mm[k] - grid.points_mm[by_index[n]]))
    np.testing.assert_allclose(steps, spacing, rtol=0, atol=1e-9)
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(len(xy)) * 1e9
    assert d.min() == pytest.approx(spacing, abs=1e-9)
    # On the top face, approach straight down into it; centred on the plate.
    np.testing.assert_allclose(grid.points_mm[:, 2], 2.0, atol=1e-4)
    np.testing.assert_allclose(grid.approach, [[0, 0, -1]] * len(grid), atol=1e-6)
    # Centred on the plate: as far from the left edge as from the right one.
    xs = np.unique(np.round(xy[:, 0], 9))
    assert xs.min() == pytest.approx(SIZE[0] - xs.max(), abs=1e-9)


def test_grid_is_visited_row_by_row_in_alternating_directions(plate):
    view = _top(plate)
    grid = lab.grid_points(view, spacing_mm=10.0)
    i, j = grid.index.T
    assert (np.diff(j) >= 0).all()
    for row in np.unique(j):
        steps = np.diff(i[j == row])
        assert (steps > 0).all() if row % 2 == 0 else (steps < 0).all()


def test_grid_moves_with_the_part(plate):
    move = shapes.random_rigid_transform(3)
    v = plate.vertices_mm @ move[:3, :3].T + move[:3, 3]
    moved = make_part(v, plate.triangles, path="moved")
    view, view_moved = _top(plate), _top(moved)
    extent = lab.part_extent_mm(view, plate.vertices_mm)
    a = lab.grid_points(view, spacing_mm=10.0, extent_mm=extent)
    b = lab.grid_points(
        view_moved, spacing_mm=10.0, extent_mm=lab.part_extent_mm(view_moved, moved.vertices_mm)
    )
    expected = a.points_mm @ move[:3, :3].T + move[:3, 3]
    assert len(a) == len(b)
    # Same points up to the order (the principal frame may flip the image axes).
    order_a = np.lexsort(np.round(expected, 4).T)
    order_b = np.lexsort(np.round(b.points_mm, 4).T)
    np.testing.assert_allclose(b.points_mm[order_b], expected[order_a], atol=1e-3)
    np.testing.assert_allclose(b.approach, [move[:3, :3] @ [0, 0, -1.0]] * len(b), atol=1e-6)


def test_grid_exclude_leaves_out_pixels_and_counts_them(plate):
    view = _top(plate)
    exclude = np.zeros(view.shape, bool)
    exclude[:, : view.shape[1] // 2] = True
    full = lab.grid_points(view, spacing_mm=10.0)
    half = lab.grid_points(view, spacing_mm=10.0, exclude=exclude)
    assert 0 < len(half) < len(full) and half.skipped == len(full) - len(half)
    assert (half.pixel_xy_mm[:, 0] >= view.shape[1] // 2).all()


def test_grid_csv_is_in_the_part_units(plate):
    view = _top(plate)
    grid = lab.grid_points(view, spacing_mm=20.0)
    text = lab.grid_csv(grid, mm_per_unit=1000.0)
    header, first = text.splitlines()[:2]
    assert header == "id,x,y,z,approach_x,approach_y,approach_z"
    values = [float(v) for v in first.split(",")]
    assert values[0] == 1
    np.testing.assert_allclose(values[1:4], grid.points_mm[0] / 1000.0, atol=1e-9)
    assert len(text.splitlines()) == len(grid) + 1


@pytest.mark.parametrize("spacing", [0.0, -5.0, float("nan"), True])
def test_grid_rejects_a_bad_spacing(plate, spacing):
    with pytest.raises(InvalidInputError, match="spacing"):
        lab.grid_points(_top(plate), spacing_mm=spacing)


# --------------------------------------------------------------------------------------------
# bilinear sampling
# --------------------------------------------------------------------------------------------


def test_bilinear_matches_scipy_map_coordinates(rng):
    from scipy import ndimage

    image = rng.normal(size=(23, 31))
    px = 0.7
    xy = rng.uniform([0, 0], [31 * px, 23 * px], size=(500, 2))
    ours = lab.bilinear(image, xy, pixel_size_mm=px)
    # map_coordinates indexes (row, col) at integer pixel centres; order 1 is bilinear and
    # "nearest" holds the edge value, as ours does beyond the outermost centres.
    theirs = ndimage.map_coordinates(
        image, [xy[:, 1] / px - 0.5, xy[:, 0] / px - 0.5], order=1, mode="nearest"
    )
    np.testing.assert_allclose(ours, theirs, atol=1e-12)
    centres = (np.stack([[3, 7, 30], [0, 22, 5]], axis=1) + 0.5) * px
    np.testing.assert_allclose(
        lab.bilinear(image, centres, pixel_size_mm=px), image[[0, 22, 5], [3, 7, 30]]
    )


def test_bilinear_leaves_out_nan_neighbours():
    image = np.array([[1.0, np.nan], [3.0, 5.0]])
    # Midway between all four centres: the three finite values, equally weighted.
    assert lab.bilinear(image, [[1.0, 1.0]], pixel_size_mm=1.0)[0] == pytest.approx(3.0)
    assert np.isnan(lab.bilinear(np.full((2, 2), np.nan), [[1.0, 1.0]], pixel_size_mm=1.0)[0])


# --------------------------------------------------------------------------------------------
# measurement files
# --------------------------------------------------------------------------------------------


def _write(path, text):
    path.write_text(text, encoding="utf-8")
    return path


def test_read_measurements_parses_repeats_units_and_comments(tmp_path):
    f = _write(
        tmp_path / "m.csv",
        "# rig run 3\n"
        "id,X,y,z,approach_x,P1 [mbar],p2,pressure_3,note\n"
        "1,10,20,2,0,300,310,,ok\n"
        "\n"
        "2,30,20,2,0,200,220,240,\n",
    )
    m = lab.read_measurements(f, mm_per_unit=10.0)
    assert len(m) == 2 and m.has_z
    assert m.pressure_columns == ("P1 [mbar]", "p2", "pressure_3")
    np.testing.assert_array_equal(m.lines, [3, 5])
    np.testing.assert_allclose(m.xyz_mm[0], [100, 200, 20])
    np.testing.assert_allclose(m.pressure_mean, [305, 220])
    np.testing.assert_allclose(m.pressure_spread, [np.std([300, 310], ddof=1), 20.0])


def test_read_measurements_takes_semicolons_with_decimal_commas(tmp_path):
    f = _write(tmp_path / "m.csv", "x;y;p1;p2\n1,5;2;300,5;301\n")
    m = lab.read_measurements(f)
    assert not m.has_z
    np.testing.assert_allclose(m.xyz[0, :2], [1.5, 2.0])
    np.testing.assert_allclose(m.pressure[0], [300.5, 301.0])


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("", "bad.csv: the file is empty"),
        ("# only a comment\n\n", "bad.csv: the file is empty"),
        ("x,y,p1\n", "bad.csv: no measurement rows after the header on line 1"),
        ("id,y,p1\n1,2,3\n", "bad.csv:1: no column 'x'"),
        ("x,y,id\n1,2,3\n", "bad.csv:1: no pressure column"),
        ("x,y,p1\n1,2,3\n4,abc,6\n", "bad.csv:3: column 2 ('y'): 'abc' is not a finite number"),
        ("x,y,p1,p2\n1,2,3,4\n5,6,7,x7\n", "bad.csv:3: column 4 ('p2'): 'x7' is not a finite"),
        ("x,y,p1\n1,2,nan\n", "bad.csv:2: column 3 ('p1'): 'nan' is not a finite number"),
        ("x,y,p1\n1,,3\n", "bad.csv:2: column 2 ('y') is empty"),
        ("x,y,p1,p2\n1,2,,\n", "bad.csv:2: no pressure value"),
        ("x,y,p1\n1,2\n", "bad.csv:2: expected 3 columns like the header, got 2"),
        ("x,y,X,p1\n1,2,3,4\n", "bad.csv:1: column 3 'X' repeats column 1"),
    ],
)
def test_bad_measurement_files_name_file_line_and_column(tmp_path, text, words):
    f = _write(tmp_path / "bad.csv", text)
    with pytest.raises(InvalidInputError) as info:
        lab.read_measurements(f)
    assert words in str(info.value)
    assert "\n" not in str(info.value)


def test_missing_or_binary_measurement_file_is_a_source_error(tmp_path):
    with pytest.raises(SourceError, match="no such measurement file"):
        lab.read_measurements(tmp_path / "nope.csv")
    (tmp_path / "bin.csv").write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(SourceError, match="not a UTF-8 text file"):
        lab.read_measurements(tmp_path / "bin.csv")


@pytest.mark.parametrize(
    ("row", "words"),
    [
        ("35,30", "bad.csv:3: columns x, y: the point (x=35, y=30) is off the part"),
        ("-5,30", "bad.csv:3: columns x, y: the point (x=-5, y=30) lies outside view +z"),
        ("60,500", "lies outside view +z"),
    ],
)
def test_points_off_the_part_or_outside_the_view_are_errors(plate_result, tmp_path, row, words):
    f = _write(tmp_path / "bad.csv", f"x,y,p1\n60,40,300\n{row},100\n70,40,300\n")
    m = lab.read_measurements(f)
    with pytest.raises(InvalidInputError) as info:
        lab.evaluate(plate_result, m)
    assert words in str(info.value)


def test_a_side_view_needs_z(tmp_path):
    part = make_part(*shapes.l_bracket(), path="bracket")
    result = generate_grasps(part, circle_gripper(10.0), Settings())
    side = next(v.name for v in result.views if v.kept and v.name[1] != "z")
    f = _write(tmp_path / "m.csv", "x,y,p1\n1,2,3\n4,5,6\n7,8,9\n")
    with pytest.raises(InvalidInputError, match="needs a z column|need a z column"):
        lab.evaluate(result, lab.read_measurements(f), view=side)


def test_a_discarded_or_unknown_view_is_an_error(plate_result, tmp_path):
    f = _write(tmp_path / "m.csv", "x,y,p1\n60,40,3\n70,40,6\n80,40,9\n")
    m = lab.read_measurements(f)
    with pytest.raises(InvalidInputError, match=r"view \+x was discarded"):
        lab.evaluate(plate_result, m, view="+x")
    with pytest.raises(InvalidInputError, match="unknown view"):
        lab.evaluate(plate_result, m, view="top")
    with pytest.raises(InvalidInputError, match="`heatmap` must be one of H_o, H_og"):
        lab.evaluate(plate_result, m, heatmap="pressure")
    with pytest.raises(InvalidInputError, match="no gripper named 'big'"):
        lab.evaluate(plate_result, m, gripper="big")


# --------------------------------------------------------------------------------------------
# evaluate
# --------------------------------------------------------------------------------------------


def test_correlation_with_a_known_function_of_the_true_overlap(plate, plate_result, tmp_path):
    """Pressure = a known monotone function of the exact pad overlap plus seeded noise."""
    from scipy import stats

    view = lab.find_view(plate_result, "+z")
    grid = lab.grid_points(
        view, spacing_mm=8.0, extent_mm=lab.part_extent_mm(view, plate.vertices_mm)
    )
    overlap = _true_overlap(grid.points_mm[:, :2], radius=10.0)
    assert overlap.min() < 0.6 and (overlap == 1).mean() > 0.2  # edges, holes and full fits
    rng = np.random.default_rng(42)
    truth = 80.0 + 340.0 * overlap**2 + rng.normal(0.0, 25.0, len(grid))  # per point
    repeats = truth[:, None] + rng.normal(0.0, 10.0, (len(grid), 5))  # per repeat
    lines = lab.grid_csv(grid).splitlines()
    lines[0] += ",p1,p2,p3,p4,p5"
    for k, row in enumerate(repeats, start=1):
        lines[k] += "," + ",".join(f"{v:.6f}" for v in row)
    f = _write(tmp_path / "m.csv", "\n".join(lines) + "\n")

    e = lab.evaluate(plate_result, lab.read_measurements(f))
    mean = repeats.mean(axis=1)
    independent = np.corrcoef(overlap, mean)[0, 1]
    assert 0.8 < independent < 0.99  # the test means something: noisy, but related
    assert e.correlation.n == len(grid)
    assert e.correlation.pearson_r == pytest.approx(independent, abs=0.005)
    assert e.correlation.spearman_rho == pytest.approx(
        stats.spearmanr(overlap, mean).statistic, abs=0.02
    )
    assert e.correlation.p_value < 1e-10
    assert e.max_pressure == pytest.approx(mean.max())
    np.testing.assert_allclose(e.spread, repeats.std(axis=1, ddof=1), atol=1e-5)
    # H_o sampled in mm^2: the true overlap times the pad area, within pixel error.
    np.testing.assert_allclose(e.values, overlap * np.pi * 100.0, atol=0.05 * np.pi * 100.0)
    # Table 1's scale: the pad fits fully somewhere, so 255 x (1.8 + 0.01 x H_ow) > 459.
    h_ow = np.pi * 100.0 / (SIZE[0] * SIZE[1] - sum(np.pi * d * d / 4 for *_, d in HOLES))
    assert e.max_overlap == pytest.approx(255 * (1.8 + 0.01 * h_ow), abs=0.01)
    assert e.max_overlap_measured <= e.max_overlap + 1e-9
    slope, intercept = e.line
    np.testing.assert_allclose([slope, intercept], np.polyfit(e.values, mean, 1))


def test_correlate_handles_constant_and_short_samples():
    c = lab.correlate([1, 2, 3, 4], [5, 5, 5, 5])
    assert c.n == 4 and np.isnan(c.pearson_r) and np.isnan(c.spearman_rho)
    with pytest.raises(InvalidInputError, match="at least 3 points"):
        lab.correlate([1, 2], [3, 4])


def test_table_formats_and_average_row():
    rows = [
        {"part": "W1", "gripper": "small", "n": 10, "pearson_r": 0.53, "p_value": 0.01,
         "spearman_rho": 0.5, "max_pressure": 244.0, "max_overlap": 312.99,
         "max_overlap_measured": 300.0, "mean_spread": 4.0, "repeats": 5, "view": "+z",
         "heatmap": "H_o", "measurements": "w1.csv"},
        {"part": "W2", "gripper": "small", "n": 12, "pearson_r": 0.76, "p_value": 0.001,
         "spearman_rho": float("nan"), "max_pressure": 214.0, "max_overlap": 452.83,
         "max_overlap_measured": 450.0, "mean_spread": 6.0, "repeats": 5, "view": "+z",
         "heatmap": "H_o", "measurements": "w2.csv"},
    ]  # fmt: skip
    average = lab.average_row(rows)
    assert average["pearson_r"] == pytest.approx(0.645) and average["n"] == 22
    assert average["spearman_rho"] == pytest.approx(0.5)  # NaN rows left out
    md = lab.format_table(rows, "md").splitlines()
    assert md[0].startswith("| part | gripper | n | Pearson r")
    assert md[2].startswith("| W1 | small | 10 | 0.530 |") and "n/a" in md[3]
    assert md[4].startswith("| average |  | 22 | 0.645 |  | 0.500 |")
    import csv
    import io
    import json

    table = list(csv.DictReader(io.StringIO(lab.format_table(rows, "csv"))))
    assert [r["part"] for r in table] == ["W1", "W2", "average"] and table[1]["spearman_rho"] == ""
    doc = json.loads(lab.format_table(rows, "json"))
    assert set(doc["rows"][0]) >= {
        "part", "gripper", "n", "pearson_r", "p_value", "spearman_rho", "max_pressure",
        "max_overlap",
    }  # fmt: skip
    assert doc["rows"][1]["spearman_rho"] is None and doc["average"]["pearson_r"] == 0.645
    text = lab.format_table(rows, "text")
    assert "average" in text and "0.645" in text
    with pytest.raises(InvalidInputError, match="`fmt` must be one of text, md, csv, json"):
        lab.format_table(rows, "xlsx")
