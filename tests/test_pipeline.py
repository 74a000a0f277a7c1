"""The whole pipeline on parts built in the test, with known answers."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest

from o3dgrasp import Settings, generate_grasps
from o3dgrasp.document import result_to_dict
from o3dgrasp.part import make_part
from o3dgrasp.testing import shapes

from .conftest import circle_gripper

HOLES = shapes.DEFAULT_PLATE_HOLES


@functools.cache
def _material_lattice(step: float, margin: float):
    """The 300 x 200 benchmark plate sampled once on the points ((k + 1/2) * step) of a
    lattice reaching *margin* beyond its edges: True on material."""
    pad = round(margin / step)
    xs = (np.arange(-pad, round(300 / step) + pad) + 0.5) * step
    ys = (np.arange(-pad, round(200 / step) + pad) + 0.5) * step
    on = ((ys >= 0) & (ys <= 200))[:, None] & ((xs >= 0) & (xs <= 300))[None, :]
    for hx, hy, d in HOLES:  # each hole within its bounding box
        cols = np.flatnonzero(np.abs(xs - hx) <= d / 2 + step)
        rows = np.flatnonzero(np.abs(ys - hy) <= d / 2 + step)
        box = np.ix_(rows, cols)
        on[box] &= (ys[rows, None] - hy) ** 2 + (xs[None, cols] - hx) ** 2 >= (d / 2) ** 2
    return on, pad


@functools.cache
def _disc(radius: float, step: float):
    g = np.arange(-radius + step / 2, radius, step)
    x, y = np.meshgrid(g, g)
    return g, x * x + y * y < radius * radius


def _on_material_fraction(center_xy, radius, step=0.05):
    """Fraction of a disc that lies on the 300 x 200 benchmark plate (fine sampling).

    The disc's samples (a *step* grid centred on it) are points of the plate's lattice
    where its centre and radius are multiples of *step* (every pixel centre here).
    """
    g, inside = _disc(radius, step)
    on, pad = _material_lattice(step, radius + 1.0)
    col, row = ((np.asarray(center_xy[:2], float) + g[0]) / step - 0.5 + pad)
    k = np.round([col, row]).astype(int)
    assert np.allclose([col, row], k, atol=1e-6), center_xy  # on the lattice
    window = on[k[1] : k[1] + len(g), k[0] : k[0] + len(g)]
    assert window.shape == inside.shape, center_xy  # within the lattice's margin
    return np.count_nonzero(window & inside) / np.count_nonzero(inside)


@pytest.mark.parametrize("pixel", [1.0, 0.5])
def test_plate_with_holes_grasps_lie_on_the_faces_with_exact_overlap(holed_plate, pixel):
    result = generate_grasps(holed_plate, circle_gripper(20.0), Settings(pixel_size_mm=pixel))
    grasps = result.selected.grasps
    assert len(grasps) > 100
    assert [v.name for v in result.views if v.kept] == ["+z", "-z"]
    errors = []
    for g in grasps:
        z = g.position_mm[2]
        assert min(abs(z), abs(z - 2.0)) < 1e-4, "on the top or bottom face"
        normal = np.array([0, 0, 1.0]) if z > 1 else np.array([0, 0, -1.0])
        np.testing.assert_allclose(g.approach, -normal, atol=1e-6)
        r = g.object_from_tcp[:3, :3]
        np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-9)
        errors.append(g.overlap_gripper - _on_material_fraction(g.position_mm[:2], 10.0))
    errors = np.abs(errors)
    # Pixel error of a 20 mm disc: at most about perimeter x half a pixel / area.
    assert errors.max() < 0.6 * pixel / 10.0, errors.max()
    assert errors.mean() < 0.1 * pixel / 10.0, errors.mean()
    # Ranked: the grasps that hold first, then by score.
    keys = [(not g.holds, -g.score) for g in grasps]
    assert keys == sorted(keys)
    assert [g.rank for g in grasps] == list(range(1, len(grasps) + 1))


def test_poses_move_with_the_part(holed_plate):
    settings = Settings(max_grasps=30)
    base = generate_grasps(holed_plate, circle_gripper(20.0), settings).selected.grasps
    v, t = holed_plate.vertices_mm, holed_plate.triangles
    for seed in (1, 2):
        move = shapes.random_rigid_transform(seed)
        moved_part = make_part(shapes.transform_vertices(v, move), t)
        moved = generate_grasps(moved_part, circle_gripper(20.0), settings).selected.grasps
        expected = np.array([move @ g.object_from_tcp for g in base])
        got = np.array([g.object_from_tcp for g in moved])
        # Same grasps in the same order (ties between top and bottom aside): compare each
        # moved grasp with the nearest expected one.
        for pose in got:
            d = np.linalg.norm(expected[:, :3, 3] - pose[:3, 3], axis=1)
            k = int(np.argmin(d))
            assert d[k] < 1e-4
            np.testing.assert_allclose(pose[:3, :3], expected[k][:3, :3], atol=1e-6)
        np.testing.assert_allclose([g.score for g in moved], [g.score for g in base], atol=1e-9)


def test_spacing_between_grasps_of_a_view(holed_plate):
    settings = Settings(grid_mm=(12.0, 8.0))
    grasps = generate_grasps(holed_plate, circle_gripper(20.0), settings).selected.grasps
    for view in ("+z", "-z"):
        xy = np.array([g.pixel for g in grasps if g.view == view], float)
        d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) * settings.pixel_size_mm
        assert (d[~np.eye(len(xy), dtype=bool)] >= 6.0).all()


def test_l_bracket_flange_blocks_pads_next_to_it():
    # Base 80 mm (x 0..80, 3 mm thick), flange 3 mm thick standing 50 mm up at x = 0..3.
    part = make_part(*shapes.l_bracket(length_mm=150, base_mm=80, flange_mm=50, thickness_mm=3))
    radius = 10.0

    def base_top_grasps(compliance):
        result = generate_grasps(part, circle_gripper(20.0, compliance_mm=compliance))
        return [
            g
            for g in result.selected.grasps
            if abs(g.position_mm[2] - 3.0) < 1e-4 and g.approach[2] < -0.99
        ]

    safe = base_top_grasps(3.0)
    assert safe, "the base's top face must still get grasps"
    assert min(g.position_mm[0] - radius for g in safe) >= 3.0 - 1.0  # clear of the flange (1 px)
    # The same pad without the collision rule (compliance above the flange) would touch it.
    careless = base_top_grasps(100.0)
    assert min(g.position_mm[0] - radius for g in careless) < 3.0 - 1.0


def test_narrow_strip_selects_the_small_pad_and_a_plain_plate_the_large():
    small, large = circle_gripper(20.0, name="small"), circle_gripper(50.0, name="large")
    strip = make_part(*shapes.narrow_strip(size_xy=(300, 25)))
    result = generate_grasps(strip, [large, small])
    assert result.selected.gripper.name == "small"
    scores = {r.gripper.name: r.selection_score for r in result.grippers}
    assert scores["small"] == pytest.approx(1.8 * 1.0 + 0.01 * 314 / 7500, abs=0.005)
    assert scores["large"] < 1.8 * 0.7
    assert "never fits fully" in next(r.note for r in result.grippers if r.gripper.name == "large")

    plate = make_part(*shapes.box((300, 200, 2), center=(150, 100, 1)))
    result = generate_grasps(plate, [small, large])
    assert [r.gripper.name for r in result.grippers] == ["large", "small"]
    a, b = (r.selection_score for r in result.grippers)
    assert a > b > 1.8  # both fit fully; the large one covers more of the part


def test_oversized_gripper_is_an_honest_result_not_an_error():
    strip = make_part(*shapes.narrow_strip(size_xy=(60, 10)))
    result = generate_grasps(strip, circle_gripper(200.0))
    r = result.selected
    assert r.grasps and max(g.overlap_gripper for g in r.grasps) < 0.05
    assert "never fits fully" in r.note


def test_same_inputs_give_byte_identical_output(holed_plate):
    grippers = [circle_gripper(20.0), circle_gripper(50.0)]
    a = json.dumps(result_to_dict(generate_grasps(holed_plate, grippers)))
    b = json.dumps(result_to_dict(generate_grasps(holed_plate, grippers)))
    assert a == b


def test_one_gripper_object_given_twice_gives_two_equal_results(holed_plate):
    g = circle_gripper(20.0)
    result = generate_grasps(holed_plate, [g, g])
    first, second = (result_to_dict(result)["grippers"][i]["grasps"] for i in (0, 1))
    assert first == second and len(first) > 0


def test_weights_change_the_ranking(holed_plate):
    cog_only = Settings(weights=shapes_weights(og=0, ow=0, cog=1, s=0))
    grasps = generate_grasps(holed_plate, circle_gripper(20.0), cog_only).selected.grasps
    best = max(grasps, key=lambda g: g.score)
    # With only the centre-of-gravity term the best-scoring grasp is the pixel nearest the
    # COG (a rigid cup there, over a hole's edge, does not seal, so it is not ranked first).
    assert np.linalg.norm(best.position_mm[:2] - holed_plate.center_of_gravity_mm[:2]) < 1.0


def test_a_flat_plate_is_grasped_in_the_middle_of_each_cell():
    # Without the centre-of-gravity term a 60 x 60 plate is one plateau of equal H_c
    # wherever the pad fits: each full grid cell (10 mm, centred on the plate) gets its
    # grasp at its centre, not at its first pixel.
    plate = make_part(*shapes.box((60, 60, 2), center=(30, 30, 1)))
    flat = Settings(weights=shapes_weights(og=1, ow=0, cog=0, s=1))
    grasps = generate_grasps(plate, circle_gripper(10.0), flat).selected.grasps
    top = [g for g in grasps if g.approach[2] < -0.9]
    inner = [g for g in top if all(9 <= g.position_mm[i] <= 51 for i in (0, 1))]
    assert len(inner) == 25
    for g in inner:
        offset = g.position_mm[:2] - np.round(g.position_mm[:2] / 10) * 10
        assert np.all(np.abs(offset) <= 0.5 + 1e-9), g.position_mm


def shapes_weights(**kw):
    from o3dgrasp import Weights

    return Weights(**kw)


def test_paper_modes_run(holed_plate):
    settings = Settings(cog_mode="projection", smoothness_mode="paper", max_grasps=5, view_axes="world")
    result = generate_grasps(holed_plate, circle_gripper(20.0), settings)
    assert len(result.selected.grasps) == 5
    assert all(g.smoothness == pytest.approx(1.0) for g in result.selected.grasps)
