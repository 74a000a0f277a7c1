"""Orthographic projections: pixel-exact masks, heights, normals, frames and the view rule."""

from __future__ import annotations

import numpy as np
import pytest

from o3dgrasp.part import make_part
from o3dgrasp.projection import project_part
from o3dgrasp.testing import shapes


def _views(v, t, **kwargs):
    return {view.name: view for view in project_part(make_part(v, t), **kwargs)}


@pytest.mark.parametrize("pixel", [1.0, 0.5, 0.25])
def test_face_area_in_pixels(pixel):
    views = _views(*shapes.box((15.0, 10.0, 2.0)), pixel_size_mm=pixel, view_axes="world")
    assert views["+z"].valid_pixels == round(150 / pixel**2)
    assert views["+z"].shape == (round(10 / pixel), round(15 / pixel))


def test_rectangular_hole_is_pixel_exact_and_heights_are_exact():
    outer = shapes.rectangle((50, 30), (100, 60))
    hole = shapes.rectangle((30.25, 20.75), (17.5, 12.5))
    v, t = shapes.extrude_polygon(outer, [hole], thickness_mm=3.0, z0_mm=-7.0)
    views = _views(v, t, pixel_size_mm=0.5, view_axes="world")
    top = views["+z"]
    assert top.valid_pixels == round((100 * 60 - 17.5 * 12.5) / 0.25)
    # The same count, pixel by pixel, from the pixel centres: row -> y, col -> x.
    rows, cols = np.indices(top.shape)
    x, y = (cols + 0.5) * 0.5, (rows + 0.5) * 0.5
    in_hole = (np.abs(x - 30.25) < 8.75) & (np.abs(y - 20.75) < 6.25)
    np.testing.assert_array_equal(top.mask, ~in_hole)
    np.testing.assert_allclose(top.height_mm[top.mask], 3.0, atol=1e-5)
    assert np.isnan(top.height_mm[~top.mask]).all()
    np.testing.assert_allclose(top.normals[top.mask], [[0, 0, 1]] * top.valid_pixels, atol=1e-6)
    bottom = views["-z"]
    np.testing.assert_allclose(bottom.normals[bottom.mask][0], [0, 0, -1], atol=1e-6)
    # object_from_pixel maps each hit back onto the surface.
    r, c = np.nonzero(top.mask)
    p = top.pixel_to_object(r, c)
    np.testing.assert_allclose(p[:, 2], -4.0, atol=1e-5)
    np.testing.assert_allclose(p[:, 0], x[r, c], atol=1e-9)
    pb = bottom.pixel_to_object(*np.nonzero(bottom.mask))
    np.testing.assert_allclose(pb[:, 2], -7.0, atol=1e-5)
    assert abs(np.linalg.det(top.object_from_pixel[:3, :3]) - 1) < 1e-12
    assert abs(np.linalg.det(bottom.object_from_pixel[:3, :3]) - 1) < 1e-12


def test_view_directions_and_normals_face_the_viewer():
    views = _views(*shapes.box((20, 20, 20)), view_axes="world")
    for name, view in views.items():
        axis = np.zeros(3)
        axis["xyz".index(name[1])] = 1 if name[0] == "+" else -1
        np.testing.assert_allclose(view.direction, -axis, atol=1e-12)
        np.testing.assert_allclose(view.normals[view.mask] @ axis, 1.0, atol=1e-6)
        assert view.kept


@pytest.mark.parametrize(("height", "kept"), [(13.0, True), (12.0, True), (11.0, False)])
def test_sixty_percent_view_rule(height, kept):
    # Top 20 x 20 = 400 px; the sides have 20 x height px against the 60 % limit of 240
    # (exactly 240 is kept).
    views = _views(*shapes.box((20, 20, height)), view_axes="world")
    assert views["+z"].kept and views["-z"].kept
    for side in ("+x", "-x", "+y", "-y"):
        assert views[side].valid_pixels == round(20 * height)
        assert views[side].kept is kept
        assert (views[side].reason != "") is not kept


def test_view_rule_threshold_is_configurable():
    views = _views(*shapes.box((20, 20, 11)), view_axes="world", min_view_fraction=0.5)
    assert all(v.kept for v in views.values())


def test_principal_views_of_a_rotated_plate_match_the_unrotated_ones():
    v, t = shapes.plate_with_holes()
    base = _views(v, t)
    move = shapes.random_rigid_transform(3)
    moved = _views(shapes.transform_vertices(v, move), t)
    for name in ("+z", "-z"):
        a, b = base[name], moved[name]
        assert a.shape == b.shape
        differ = np.count_nonzero(a.mask != b.mask)
        assert differ <= 2, f"{differ} pixels differ"  # only exact-tie pixels on hole edges
        # The pixel frame moves with the part.
        np.testing.assert_allclose(b.object_from_pixel, move @ a.object_from_pixel, atol=1e-6)


def _rib_columns(view):
    """Image columns whose pixels show the rib's top (heights above 5 mm), row by row
    (rows on the part)."""
    h = np.nan_to_num(view.height_mm)
    return [set(np.flatnonzero(row > 5.0).tolist()) for row in h[view.mask.any(axis=1)]]


@pytest.mark.parametrize("edge", [6.5, 6.3, 6.2, 6.0, 5.77, 6.71])
def test_a_step_takes_a_pixel_whose_quarter_points_see_it(edge):
    # A 5 mm rib from x = edge to edge + 5 on a 2 mm sheet, 1 mm pixels from x = 0: a pixel
    # column shows the rib when a quarter point (x = col + 1/4 or col + 3/4) lies on it,
    # and that holds when the part changes by a fraction of a micrometre.
    v, t = shapes.ribbed_plate(
        size_xy=(30.0, 10.0), rib_width_mm=5.0, rib_positions_mm=(edge + 2.5,)
    )
    quarters = np.arange(30)[:, None] + np.array([0.25, 0.75])
    expected = {j for j in range(30) if ((quarters[j] > edge) & (quarters[j] < edge + 5)).any()}
    for scale in (1.0, 1 + 1e-6, 1 - 1e-6):
        top = _views(v * scale, t, view_axes="world")["+z"]
        assert all(cols == expected for cols in _rib_columns(top)), (scale, _rib_columns(top)[0])
        # the rib's pixels are at the rib's height, the sheet's at the sheet's
        h = top.height_mm[top.mask]
        assert np.all((np.abs(h - 8.0 * scale) < 1e-4) | (np.abs(h - 2.0 * scale) < 1e-4))


def test_slopes_keep_the_pixel_centre_height():
    # A wedge: its top is a plane, not a step, so every pixel has the plane's height at
    # its centre even where neighbouring pixels differ by more than the step threshold.
    outline = shapes.rectangle((10.0, 5.0), (20.0, 10.0))
    v, t = shapes.extrude_polygon(outline, [], thickness_mm=1.0)
    v = v.copy()
    v[:, 2] += np.where(v[:, 2] > 0.5, 0.8 * v[:, 0], 0.0)  # top face z = 1 + 0.8 x
    top = _views(v, t, view_axes="world")["+z"]
    cols = np.indices(top.shape)[1]
    np.testing.assert_allclose(top.height_mm, 1.0 + 0.8 * (cols + 0.5), atol=1e-4)


def _plate_with_blocks(rng):
    """A 40 x 30 x 2 plate with four blocks on it, turned anywhere about z: steps at any
    angle and corners."""
    parts = [shapes.box((40.0, 30.0, 2.0), center=(20.0, 15.0, 1.0))]
    for _ in range(4):
        size = (*rng.uniform(2.0, 9.0, size=2), rng.uniform(0.6, 6.0))
        v, t = shapes.box(size, center=(*rng.uniform(6.0, 24.0, size=2), 2.0 + size[2] / 2))
        turn = rng.uniform(0.0, np.pi)
        c, s = np.cos(turn), np.sin(turn)
        centre = v.mean(axis=0)
        v = (v - centre) @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) + centre
        parts.append((v, t))
    vertices = np.concatenate([v for v, _ in parts])
    offsets = np.cumsum([0] + [len(v) for v, _ in parts[:-1]])
    triangles = np.concatenate([t + o for (_, t), o in zip(parts, offsets, strict=True)])
    return vertices, triangles


@pytest.mark.parametrize("seed", range(6))
def test_step_pixels_match_casting_every_quarter_point(seed):
    """Quarter points are cast only near a height jump: casting them at every pixel and
    applying the same rule gives the same image."""
    from o3dgrasp._open3d import import_open3d

    rng = np.random.default_rng(seed)
    if seed % 2:
        widths = rng.uniform(2.0, 6.0, size=3)
        centres = 5.0 + np.cumsum(widths + rng.uniform(2.0, 5.0, size=3))
        v, t = shapes.ribbed_plate(
            size_xy=(centres[-1] + 8.0, 12.0),
            rib_width_mm=float(widths.min()),
            rib_height_mm=float(rng.uniform(1.0, 6.0)),
            rib_positions_mm=tuple(centres.tolist()),
        )
    else:
        v, t = _plate_with_blocks(rng)
    v = v + rng.uniform(-0.5, 0.5, size=3)  # anywhere relative to the pixel grid
    part = make_part(v, t)
    top = next(view for view in project_part(part, view_axes="world") if view.name == "+z")
    o3d = import_open3d()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(v.astype(np.float32), t.astype(np.uint32))
    rows, cols = np.nonzero(top.mask)
    centre = top.pixel_to_object(rows, cols)
    x_axis, y_axis = top.object_from_pixel[:3, 0], top.object_from_pixel[:3, 1]
    start = v[:, 2].max() + 1.0
    heights = []
    for dx, dy in [(0, 0), (-1, -1), (1, -1), (-1, 1), (1, 1)]:
        p = centre + 0.25 * (dx * x_axis + dy * y_axis)
        rays = np.zeros((len(p), 6), np.float32)
        rays[:, :2], rays[:, 2], rays[:, 5] = p[:, :2], start, -1.0
        heights.append(start - scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy())
    h0, quarter = heights[0], np.stack(heights[1:], axis=1)
    expected = h0.copy()
    for i in range(len(h0)):  # the rule, one pixel at a time
        q = quarter[i][np.isfinite(quarter[i])]
        if len(q) >= 2 and q.max() - q.min() > 0.5 and np.any(np.abs(q - h0[i]) < 1e-3):
            level = np.sort(q)[-2]
            expected[i] = q[np.abs(q - level) < 0.25].mean()
    np.testing.assert_allclose(centre[:, 2], expected, atol=1e-4)
